"""Shared fixtures of the unit tests: the paper's scenario files as mutable mappings."""

from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

CONFIG = Path(__file__).resolve().parents[2] / 'config'
PAPER_CASES = (
    'paper_tracking_connected',
    'paper_tracking_disconnected',
    'paper_coordination_connected',
    'paper_coordination_disconnected',
)
_CACHE: dict[str, dict[str, Any]] = {}


def paper_mapping(name: str) -> dict[str, Any]:
    """A fresh (deep-copied) mapping of config/<name>.yaml."""
    if name not in _CACHE:
        _CACHE[name] = yaml.safe_load((CONFIG / f'{name}.yaml').read_text(encoding='utf-8'))
    return copy.deepcopy(_CACHE[name])


@pytest.fixture
def tracking_mapping() -> dict[str, Any]:
    """Section IV-A connected, shortened to 26 s (still covers the perturbation at 25 s)."""
    data = paper_mapping('paper_tracking_connected')
    data['duration'] = 26.0
    return data


@pytest.fixture
def mapping_of() -> Callable[[str], dict[str, Any]]:
    return paper_mapping
