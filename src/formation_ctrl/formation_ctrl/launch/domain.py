"""The launcher's domain check: refuse to start a stack beside another one on its ROS domain.

Two stacks on one ROS_DOMAIN_ID cross-talk. The run-id-stamped stack messages of another run
are ignored (and counted) by the nodes, but the standard-typed topics (odometry, cmd_vel,
/clock, /tf) carry no run id: the simulators would both publish every robot's odometry and
/clock, and both runs could end with exit 0 and bags metres off their references. So before it
starts anything, ``run`` watches the domain for a discovery period through a short helper
process (:mod:`formation_ctrl.ros.domain_check`, run with the environment the nodes get) and
refuses (exit 2) if it shows another stack's simulator, virtual centre, controllers or
services, naming them. ``--allow-shared-domain`` skips the check (for a second stack that is
meant to share the domain, e.g. in its own namespace). With ``--discovery server[:PORT]`` the
launcher starts its own Discovery Server, which sees no other stack (a second one on the same
port fails to listen), so there is nothing to check.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Mapping
from dataclasses import dataclass

from .spec import StackSpec

__all__ = ['HELPER', 'PERIOD', 'DomainCheck', 'check_domain', 'refusal']

#: The helper, run under the launcher's interpreter.
HELPER = (sys.executable, '-m', 'formation_ctrl.ros.domain_check')
#: How long it watches the graph [s] (passed as its --period): on a loaded 2-core host a
#: running stack's nodes showed 1.0 to 2.5 s after the helper's node was created.
PERIOD = 3.0
#: Its exit codes: nothing found, a stack found.
_CLEAR, _FOUND = 0, 1
#: Longest the helper may take, on top of its watch period (rclpy's start on a busy host) [s].
_HELPER_SLACK = 30.0


@dataclass(frozen=True)
class DomainCheck:
    """What the check saw: the members of another stack (``node /x``, ``service /y`` lines),
    or why it could not look (``error``); ``skipped`` when there was nothing to check."""

    found: tuple[str, ...] = ()
    error: str = ''
    skipped: str = ''


def check_domain(spec: StackSpec, environ: Mapping[str, str] | None = None) -> DomainCheck:
    """Run the helper on the domain the stack of ``spec`` would use."""
    if spec.discovery.start:
        return DomainCheck(skipped='the run starts its own Discovery Server')
    env = {**(os.environ if environ is None else environ), **dict(spec.discovery.env('sim'))}
    try:
        done = subprocess.run(
            (*HELPER, '--period', str(PERIOD)),
            env=env,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=PERIOD + _HELPER_SLACK,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired) as err:
        return DomainCheck(error=str(err))
    if done.returncode == _CLEAR:
        return DomainCheck()
    if done.returncode == _FOUND:
        return DomainCheck(found=tuple(line for line in done.stdout.splitlines() if line))
    tail = (done.stderr.strip().splitlines() or [f'exit {done.returncode}'])[-1]
    return DomainCheck(error=tail)


def refusal(found: tuple[str, ...], environ: Mapping[str, str] | None = None) -> str:
    """The message that names another stack's members and how to get out of its way."""
    env = os.environ if environ is None else environ
    domain = env.get('ROS_DOMAIN_ID', '0') or '0'
    other = (int(domain) + 1) % 233 if domain.isdigit() else 1
    return (
        f'ROS_DOMAIN_ID {domain} already holds another stack ({", ".join(found)}): two stacks '
        'on one domain cross-talk (odometry, commands and /clock carry no run id). Run this one '
        f'on another domain (e.g. ROS_DOMAIN_ID={other} scripts/run.sh ...), stop the other, or '
        'give --allow-shared-domain to start anyway'
    )
