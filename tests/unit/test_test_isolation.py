"""The pytest process of the test suite keeps LOCALHOST discovery for all its participants.

A participant created with ROS_DISCOVERY_SERVER set changes discovery for every later
participant of its process (Fast DDS keeps the setting: in CI, every test after test_scale's
super-client probe timed out waiting for discovery). Discovery-server clients are processes of
their own (tests/process/peers/graph_peer.py, crowd_peer.py), given the setting in their
environment only.
"""

from __future__ import annotations

import re
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
#: Setting a discovery-server variable in this process's environment.
SETS_SERVER = re.compile(
    r"(setenv|environ\[|environ\.update|putenv)\W*\(?\W*'?(ROS_DISCOVERY_SERVER|ROS_SUPER_CLIENT)"
)


def test_no_test_sets_a_discovery_server_in_the_pytest_process() -> None:
    offenders = [
        str(path.relative_to(TESTS))
        for path in TESTS.rglob('*.py')
        if path != Path(__file__).resolve() and SETS_SERVER.search(path.read_text())
    ]
    assert not offenders, offenders


def test_the_isolation_pattern_recognises_the_ways_of_setting_the_variable() -> None:
    for text in (
        "monkeypatch.setenv('ROS_DISCOVERY_SERVER', '127.0.0.1:11811')",
        "os.environ['ROS_SUPER_CLIENT'] = 'TRUE'",
        "os.putenv('ROS_DISCOVERY_SERVER', x)",
    ):
        assert SETS_SERVER.search(text), text
    assert not SETS_SERVER.search("env=dict(ROS_DISCOVERY_SERVER='127.0.0.1:1')")
