"""scripts/run.sh and the per-node scripts, through the launcher (formation_ctrl.launch).

The launcher starts every node in a process group of its own, so "no process survived" is
checked by looking for any process on the test's private ROS domain (ROS_DOMAIN_ID in its
environment) once the launcher has exited.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

from nav_msgs.msg import Odometry

from formation_ctrl.launch.spec import StackSpec, processes

from .conftest import CONFIG, ROOT, SCRIPTS


def on_domain(domain_id: int) -> list[int]:
    """Live (non-zombie) processes with ROS_DOMAIN_ID=domain_id in their environment."""
    marker = f'ROS_DOMAIN_ID={domain_id}'.encode()
    found = []
    for entry in os.scandir('/proc'):
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            environ = Path(f'/proc/{entry.name}/environ').read_bytes().split(b'\0')
            state = Path(f'/proc/{entry.name}/stat').read_text().rsplit(')', 1)[1].split()[0]
        except OSError:
            continue
        if marker in environ and state != 'Z':
            found.append(int(entry.name))
    return found


def cmdline(pid: int) -> list[str]:
    try:
        return Path(f'/proc/{pid}/cmdline').read_bytes().decode().split('\0')[:-1]
    except OSError:
        return []


def launch(stack, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [str(SCRIPTS / 'run.sh'), *args],
        env=stack.env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True,
    )  # fmt: skip


def wait_for_run(probe) -> None:
    odom = probe.collect(Odometry, '/robot1/odom', raw=True)
    probe.wait_for(lambda: len(odom) > 20, 90, 'the run to be under way')


def test_run_sh_runs_a_short_lockstep_case_writes_its_summary_and_leaves_no_process(
    stack, tmp_path
):
    # Paths with spaces: every node gets the scenario, the simulator the summary, intact.
    scenario = tmp_path / 'my case.yaml'
    shutil.copy(CONFIG / 'paper_coordination_connected.yaml', scenario)
    logs = tmp_path / 'the logs'
    proc = launch(
        stack, str(scenario), '--lockstep', '--no-record', '--duration', '1', '--logs', str(logs)
    )
    out, _ = proc.communicate(timeout=180)
    assert proc.returncode == 0, out
    assert 'run complete' in out
    assert f'run.sh: summary in {logs / "summary.json"}' in out
    summary = json.loads((logs / 'summary.json').read_text())
    assert summary['exit_code'] == 0 and summary['mode'] == 'lockstep'
    assert summary['steps'] == 200 and summary['robots'] == [1, 2, 3]
    names = {'sim', 'virtual_center', 'controller1', 'controller2', 'controller3'}
    assert {p.stem for p in logs.glob('*.log')} == names
    assert 'run complete' in (logs / 'sim.log').read_text()
    assert on_domain(stack.domain_id) == []


def test_a_recorded_run_prints_its_verdict_and_stores_it_in_the_bag_folder(stack, tmp_path):
    bag, logs = tmp_path / 'bag', tmp_path / 'logs'
    proc = launch(
        stack, 'paper_coordination_connected', '--lockstep', '--duration', '1', '--bag', str(bag),
        '--logs', str(logs), '--run-id', '31337',
    )  # fmt: skip
    out, _ = proc.communicate(timeout=240)
    assert proc.returncode == 0, out
    assert 'run id 31337' in out
    verdict = json.loads((bag / 'verdict.json').read_text())
    assert verdict['name'] == 'paper_coordination_connected' and verdict['samples'] > 0
    assert verdict['timing']['mode'] == 'lockstep' and verdict['timing']['exit_code'] == 0
    assert (bag / 'verdict.md').read_text().startswith('# Verdict: paper_coordination_connected')
    headline = next(line for line in out.splitlines() if line.startswith('verdict '))
    assert headline.startswith('verdict paper_coordination_connected: ')
    assert '  timing: lockstep, 0 deadline miss(es)' in out
    assert f'run.sh: verdict in {bag / "verdict.json"} and verdict.md' in out
    for record in (logs / 'run.json', bag / 'run.json'):
        assert json.loads(record.read_text())['run_id'] == 31337
    assert on_domain(stack.domain_id) == []


def test_run_sh_rejects_a_bad_scenario_naming_the_key_before_starting_anything(stack, tmp_path):
    bad = tmp_path / 'bad.yaml'
    text = (CONFIG / 'paper_tracking_connected.yaml').read_text()
    bad.write_text(text.replace('c_theta: 0.5', 'c_theta: -0.5', 1))
    logs = tmp_path / 'logs'
    result = subprocess.run(
        [str(SCRIPTS / 'run.sh'), str(bad), '--no-record', '--logs', str(logs)],
        env=stack.env, cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 2
    assert 'robots[0].gains.c_theta' in result.stderr, result.stderr
    assert not logs.exists()


def test_run_sh_stops_everything_on_ctrl_c(stack, probe, tmp_path):
    proc = launch(
        stack, 'paper_tracking_connected', '--lockstep', '--rate', '1', '--no-record',
        '--logs', str(tmp_path / 'logs'),
    )  # fmt: skip
    wait_for_run(probe)
    os.kill(proc.pid, signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    assert 'interrupted, stopping every node' in out
    assert on_domain(stack.domain_id) == [], 'a node survived Ctrl-C'


def test_run_sh_fails_promptly_naming_a_node_that_dies(stack, probe, tmp_path):
    proc = launch(
        stack, 'paper_tracking_connected', '--lockstep', '--rate', '1', '--no-record',
        '--logs', str(tmp_path / 'logs'),
    )  # fmt: skip
    wait_for_run(probe)
    victims = [p for p in on_domain(stack.domain_id) if 'robot_id:=3' in cmdline(p)]
    assert len(victims) == 1, 'no single controller 3 process found'
    os.kill(victims[0], signal.SIGKILL)
    killed = time.monotonic()
    out, _ = proc.communicate(timeout=60)
    stopped_after = time.monotonic() - killed
    assert proc.returncode == 1, out
    assert 'node controller3 died (killed by SIGKILL) before the run ended' in out
    # Every other node stopped on SIGINT; none needed the 10 s grace period.
    assert 'killed it' not in out and stopped_after < 10.0, (stopped_after, out)
    assert on_domain(stack.domain_id) == []


def test_run_sh_exits_with_the_simulators_code_when_it_fails(stack, tmp_path):
    result = subprocess.run(
        [str(SCRIPTS / 'run.sh'), 'paper_coordination_connected', '--lockstep', '--no-record',
         '--param', 'sim:wait_for_nodes:=[/nobody, /no one]',
         '--param', 'sim:startup_timeout:=1.0', '--logs', str(tmp_path / 'logs')],
        env=stack.env, cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 3, result.stderr
    assert 'the simulator failed (exit 3 (a participant is missing))' in result.stderr
    assert '/no one' in (tmp_path / 'logs' / 'sim.log').read_text()
    assert 'run.sh: no summary' not in result.stderr
    assert on_domain(stack.domain_id) == []


def test_a_node_started_by_hand_gets_exactly_the_arguments_of_run_sh(stack, tmp_path):
    path = CONFIG / 'paper_tracking_connected.yaml'
    options = {'lockstep': True, 'duration': 5.0, 'v_max': 2.0, 'record': False}
    expected = {p.name: p.argv for p in processes(StackSpec.create(path, **options))}
    stack.start('sim', [str(SCRIPTS / 'sim.sh'), str(path), '--lockstep', '--duration', '5'])
    stack.start(
        'controller2',
        [str(SCRIPTS / 'controller.sh'), str(path), '2', '--lockstep', '--v-max', '2'],
    )
    stack.start('virtual_center', [str(SCRIPTS / 'virtual_center.sh'), str(path)])
    for name, proc in stack.procs.items():
        end = time.monotonic() + 60
        while '--ros-args' not in cmdline(proc.pid):
            assert proc.poll() is None, stack.log(name)
            assert time.monotonic() < end, f'{name} never started its node'
            time.sleep(0.01)
        # The console script runs under the interpreter its first line names.
        assert tuple(cmdline(proc.pid)[1:]) == expected[name], name


def test_a_killed_launcher_leaves_no_node_behind(stack, probe, tmp_path):
    proc = launch(
        stack, 'paper_tracking_connected', '--lockstep', '--rate', '1', '--no-record',
        '--logs', str(tmp_path / 'logs'),
    )  # fmt: skip
    wait_for_run(probe)
    os.kill(proc.pid, signal.SIGKILL)  # run.sh execs the launcher: this is the launcher
    proc.communicate(timeout=30)
    probe.wait_for(
        lambda: not on_domain(stack.domain_id), 30, 'every node to exit with its launcher'
    )


def test_run_sh_with_a_discovery_server_and_grouped_robots_starts_it_first_and_stops_it_last(
    stack, tmp_path
):
    logs = tmp_path / 'logs'
    port = str(11811 + stack.domain_id)
    proc = launch(
        stack, 'paper_coordination_connected', '--lockstep', '--no-record', '--duration', '1',
        '--robots-per-process', '2', '--discovery', f'server:{port}', '--logs', str(logs),
    )  # fmt: skip
    out, _ = proc.communicate(timeout=180)
    assert proc.returncode == 0, out
    assert f'robots: 1 2 3 (2 per process); discovery server 127.0.0.1:{port}' in out
    summary = json.loads((logs / 'summary.json').read_text())
    assert summary['exit_code'] == 0 and summary['steps'] == 200
    names = {'discovery_server', 'sim', 'virtual_center', 'controllers1-2', 'controller3'}
    assert {p.stem for p in logs.glob('*.log')} == names
    server = (logs / 'discovery_server.log').read_text()
    assert 'Server is running' in server and 'Server shut down' in server
    # The server was the last to stop: every node had logged its end before it went.
    assert (logs / 'discovery_server.log').stat().st_mtime >= max(
        (logs / f'{n}.log').stat().st_mtime for n in names - {'discovery_server'}
    )
    assert on_domain(stack.domain_id) == []


def test_run_sh_fails_at_once_when_the_discovery_server_cannot_listen(stack, tmp_path):
    port = 11811 + stack.domain_id
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(('127.0.0.1', port))
    try:
        result = subprocess.run(
            [str(SCRIPTS / 'run.sh'), 'paper_coordination_connected', '--lockstep', '--no-record',
             '--discovery', f'server:{port}', '--logs', str(tmp_path / 'logs')],
            env=stack.env, cwd=ROOT, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    finally:
        blocker.close()
    assert result.returncode == 1, result.stderr
    assert 'discovery_server did not start (exit' in result.stderr, result.stderr
    assert {p.stem for p in (tmp_path / 'logs').glob('*.log')} == {'discovery_server'}
    assert on_domain(stack.domain_id) == []
