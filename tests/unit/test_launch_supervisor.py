"""The supervisor with small dummy processes: stop order, grace, exit codes, no survivors.

Each dummy (``python -c DUMMY NAME DIR ACTION...``) installs its SIGINT handler, then says
so with ``DIR/NAME.ready``; on SIGINT it appends its name to ``DIR/stopped`` and exits. The
dummy simulator waits for every other dummy to be ready before it ends the run, so every test
waits on conditions (files, process exits), never on time.
"""

from __future__ import annotations

import io
import signal
import sys
import time
from pathlib import Path

import pytest

from formation_ctrl.launch.groups import group_alive
from formation_ctrl.launch.spec import ProcessSpec
from formation_ctrl.launch.supervisor import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    RunResult,
    StopPolicy,
    Supervisor,
)

DUMMY = r"""
import os, signal, subprocess, sys, time
name, folder, *actions = sys.argv[1:]
options = dict(a.partition('=')[::2] for a in actions)

def stop(signum, frame):
    with open(os.path.join(folder, 'stopped'), 'a') as f:
        f.write(name + '\n')
    sys.exit(int(options.get('on_int', '0')))

signal.signal(signal.SIGINT, signal.SIG_IGN if 'ignore_int' in options else stop)
if 'grandchild' in options:
    child = subprocess.Popen([sys.executable, '-c',
        'import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); time.sleep(600)'])
    with open(os.path.join(folder, 'grandchild'), 'w') as f:
        f.write(str(child.pid))
if 'say' in options:
    print(options['say'], flush=True)
open(os.path.join(folder, name + '.ready'), 'w').close()
if 'after' in options:
    others = [n for n in options['after'].split(',') if n]
    while not all(os.path.exists(os.path.join(folder, n + '.ready')) for n in others):
        time.sleep(0.005)
    if 'kill_parent' in options:
        os.kill(os.getppid(), getattr(signal, options['kill_parent']))
    else:
        sys.exit(int(options.get('exit', '0')))
while True:
    time.sleep(1)
"""

NAMES = ('recorder', 'virtual_center', 'controller1', 'controller2', 'sim')
FAST = StopPolicy(grace=5.0, recorder_grace=5.0)


def dummies(tmp_path: Path, **actions: str) -> list[ProcessSpec]:
    """The five dummies; ``actions[name]`` is a space-separated list of its actions; the
    simulator ends the run (exit 0) once the others are ready unless told otherwise."""
    others = ','.join(n for n in NAMES if n != 'sim')
    actions.setdefault('sim', f'after={others}')
    out = []
    for name in NAMES:
        role = name.rstrip('0123456789')
        argv = (sys.executable, '-c', DUMMY, name, str(tmp_path), *actions.get(name, '').split())
        out.append(
            ProcessSpec(name, role, argv, log=tmp_path / f'{name}.log', terminal=name == 'sim')
        )
    return out


def run(tmp_path: Path, policy: StopPolicy = FAST, **actions: str) -> tuple[RunResult, str]:
    terminal = io.BytesIO()
    supervisor = Supervisor(dummies(tmp_path, **actions), policy=policy, terminal=terminal)
    result = supervisor.run()
    for child in supervisor.children.values():
        assert not group_alive(child.proc.pid), f'{child.spec.name} survived'
    return result, terminal.getvalue().decode()


def stopped(tmp_path: Path) -> list[str]:
    path = tmp_path / 'stopped'
    return path.read_text().split() if path.exists() else []


def test_the_rest_is_stopped_when_the_simulator_ends_and_the_recorder_last(tmp_path):
    result, out = run(tmp_path)
    assert result.code == EXIT_OK and result.ended_by == 'sim', out
    order = stopped(tmp_path)
    assert sorted(order) == ['controller1', 'controller2', 'recorder', 'virtual_center']
    assert order[-1] == 'recorder'
    assert result.exits['sim'].code == 0 and result.failed == ()


def test_the_rest_is_stopped_at_once_not_after_the_grace_period(tmp_path):
    start = time.monotonic()
    result, _ = run(tmp_path, StopPolicy(grace=30.0, recorder_grace=30.0))
    assert result.code == EXIT_OK
    assert time.monotonic() - start < 15.0


def test_a_node_that_ignores_sigint_is_killed_after_the_grace_period(tmp_path):
    policy = StopPolicy(grace=0.5, recorder_grace=5.0)
    start = time.monotonic()
    result, out = run(tmp_path, policy, controller2='ignore_int')
    assert time.monotonic() - start >= 0.5
    assert result.exits['controller2'].killed
    assert result.exits['controller2'].code == -signal.SIGKILL
    assert 'node controller2 did not exit within 0.5 s of SIGINT; killed it' in out
    # Killed after the run's end: reported, not a failure (the run's data is complete).
    assert result.code == EXIT_OK
    assert stopped(tmp_path)[-1] == 'recorder'


def test_a_recorder_that_has_to_be_killed_fails_the_run(tmp_path):
    result, out = run(tmp_path, StopPolicy(grace=5.0, recorder_grace=0.5), recorder='ignore_int')
    assert result.code == EXIT_FAILED and result.failed == ('recorder',)
    assert 'the recorder failed: it was killed' in out


@pytest.mark.parametrize(('code', 'meaning'), [(2, 'bad input'), (3, 'a participant is missing')])
def test_a_failing_simulator_gives_its_own_exit_code(tmp_path, code, meaning):
    others = ','.join(n for n in NAMES if n != 'sim')
    result, out = run(tmp_path, sim=f'after={others} exit={code}')
    assert result.code == code
    assert f'the simulator failed (exit {code} ({meaning}))' in out


def test_a_node_that_dies_before_the_end_fails_the_run_naming_it(tmp_path):
    others = ','.join(n for n in NAMES if n != 'controller2')
    result, out = run(
        tmp_path, sim='after=never', controller2=f'say=last-words after={others} exit=4'
    )
    assert result.code == EXIT_FAILED and result.ended_by == 'controller2'
    assert 'node controller2 died (exit 4) before the run ended; last lines of its log:' in out
    assert 'last-words' in out
    assert 'sim' in stopped(tmp_path) and stopped(tmp_path)[-1] == 'recorder'


def test_a_node_that_fails_while_stopping_fails_the_run(tmp_path):
    # scripts/run.sh read `code=$?` inside `if ! wait ...`, which is always 0: never reported.
    result, out = run(tmp_path, controller1='on_int=5')
    assert result.code == EXIT_FAILED
    assert result.failed == ('controller1',)
    assert 'node controller1 failed while stopping (exit 5)' in out


def test_nothing_a_node_started_survives_it(tmp_path):
    result, _ = run(tmp_path, virtual_center='grandchild')
    assert result.code == EXIT_OK
    grandchild = int((tmp_path / 'grandchild').read_text())
    assert not Path(f'/proc/{grandchild}').exists() or _is_zombie(grandchild)


def _is_zombie(pid: int) -> bool:
    return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0] == 'Z'


@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM'])
def test_an_interrupted_launcher_stops_everything_and_exits_130(tmp_path, sig):
    others = ','.join(n for n in NAMES if n != 'controller1')
    result, out = run(tmp_path, sim='after=never', controller1=f'after={others} kill_parent={sig}')
    assert result.code == EXIT_INTERRUPTED and result.interrupted
    assert 'interrupted, stopping every node' in out
    assert sorted(stopped(tmp_path)) == sorted(NAMES)
    assert stopped(tmp_path)[-1] == 'recorder'


def test_the_simulators_output_goes_to_its_log_and_to_the_terminal(tmp_path):
    others = ','.join(n for n in NAMES if n != 'sim')
    result, out = run(tmp_path, sim=f'say=progress:42 after={others}', controller1='say=quiet')
    assert result.code == EXIT_OK
    assert 'progress:42' in out and 'progress:42' in (tmp_path / 'sim.log').read_text()
    assert 'quiet' not in out and 'quiet' in (tmp_path / 'controller1.log').read_text()


def test_a_process_that_cannot_start_fails_the_run_and_stops_the_started_ones(tmp_path):
    specs = dummies(tmp_path, sim='after=never')
    specs[2] = ProcessSpec('controller1', 'controller', (str(tmp_path / 'missing'),))
    terminal = io.BytesIO()
    supervisor = Supervisor(specs, policy=FAST, terminal=terminal)
    result = supervisor.run()
    assert result.code == EXIT_FAILED and 'controller1' in result.failed
    assert 'cannot start controller1' in terminal.getvalue().decode()
    assert list(supervisor.children) == ['recorder', 'virtual_center']
    assert not any(group_alive(c.proc.pid) for c in supervisor.children.values())


def test_signal_handlers_are_restored_after_a_run(tmp_path):
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGCHLD)
    run(tmp_path)
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGCHLD)) == before
