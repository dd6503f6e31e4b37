"""Helpers of the recording tests: start the recorder and the synthetic stack, wait on them.

Reuses the `stack`, `probe` and per-test ROS_DOMAIN_ID fixtures of tests/process/conftest.py.
Every wait is on a topic (/recorder/ready, /recorder/counts) or a file, never a fixed sleep.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from std_msgs.msg import String

from formation_ctrl.ros.qos import LATCHED_QOS

from ..conftest import ROOT, SCRIPTS, Probe, Stack

HERE = Path(__file__).resolve().parent
PEERS = HERE / 'peers'
SYNTHETIC = PEERS / 'synthetic_stack.py'
ROBOTS = (1, 2, 3)
#: The paper's IV-A connected case: robots 1, 2, 3 (the recorder derives the topics from it).
SCENARIO = ROOT / 'config' / 'paper_tracking_connected.yaml'


class RecorderHandle:
    """The recorder process of a test and what it publishes about itself."""

    def __init__(self, stack: Stack, probe: Probe, bag: Path) -> None:
        self.stack = stack
        self.probe = probe
        self.bag = bag
        self.ready: list[String] = []
        self.counts: list[String] = []
        probe.node.create_subscription(String, '/recorder/ready', self.ready.append, LATCHED_QOS)
        probe.node.create_subscription(String, '/recorder/counts', self.counts.append, LATCHED_QOS)

    def start(self, *args: str, name: str = 'recorder') -> None:
        """Start scripts/record.sh with ``--output bag`` and wait for /recorder/ready."""
        self.stack.start(name, [str(SCRIPTS / 'record.sh'), '--output', str(self.bag), *args])
        self.probe.wait_for(
            lambda: any(m.data == str(self.bag) for m in self.ready),
            60,
            f'/recorder/ready naming {self.bag}\n{self.stack.logs()}',
        )

    def latest_counts(self) -> dict[str, Any]:
        return json.loads(self.counts[-1].data) if self.counts else {'topics': {}, 'total': 0}

    def wait_counts(self, predicate: Callable[[dict[str, int]], bool], timeout: float) -> None:
        """Spin until the recorder's published per-topic counts satisfy ``predicate``."""
        self.probe.wait_for(
            lambda: predicate(self.latest_counts()['topics']),
            timeout,
            f'recorder counts (last: {self.latest_counts()})\n{self.stack.logs()}',
        )


@pytest.fixture
def recorder(stack: Stack, probe: Probe, tmp_path: Path) -> RecorderHandle:
    return RecorderHandle(stack, probe, tmp_path / 'bag')


def start_synthetic(stack: Stack, *args: str, name: str = 'synthetic') -> None:
    """Start the synthetic stack peer (see peers/synthetic_stack.py for the arguments)."""
    stack.python(name, SYNTHETIC, '--robots', ','.join(str(i) for i in ROBOTS), *args)


def wait_for_file(probe: Probe, path: Path, timeout: float, stack: Stack) -> dict[str, Any]:
    """Spin until ``path`` exists; return its JSON content."""
    probe.wait_for(path.exists, timeout, f'{path}\n{stack.logs()}')
    return json.loads(path.read_text())
