"""Closed-loop runs shared by the tests (computed once per session)."""

from __future__ import annotations

import copy
import functools
from pathlib import Path
from typing import Any

import yaml

from formation_ctrl.core.reference import RunResult, simulate_continuous, simulate_sampled
from formation_ctrl.core.scenario import Scenario, load_scenario, parse_scenario

CONFIG = Path(__file__).resolve().parents[2] / 'config'


def paper_mapping(name: str) -> dict[str, Any]:
    """A fresh mapping of config/<name>.yaml."""
    return copy.deepcopy(_mapping(name))


@functools.cache
def _mapping(name: str) -> dict[str, Any]:
    return yaml.safe_load((CONFIG / f'{name}.yaml').read_text(encoding='utf-8'))


@functools.cache
def paper(name: str) -> Scenario:
    return load_scenario(CONFIG / f'{name}.yaml')


@functools.cache
def continuous(name: str) -> RunResult:
    """Continuous-time run of a paper case over its whole duration (output every 10 ms)."""
    return simulate_continuous(paper(name), output_period_ns=10_000_000)


@functools.cache
def sampled(name: str, period_ns: int = 5_000_000, t_end: float | None = None) -> RunResult:
    """Sampled-data run of a paper case (the period check is bypassed on purpose)."""
    sc = load_scenario(CONFIG / f'{name}.yaml', check_period=False)
    return simulate_sampled(sc, period_ns, t_end, check_period=False)


@functools.cache
def without_perturbations(name: str) -> Scenario:
    data = paper_mapping(name)
    data['perturbations'] = []
    return parse_scenario(data, f'{name} without perturbations')
