"""The launcher's command line, without starting processes: option errors (exit 2 before
anything starts), the single-node starts, and the end-of-run report."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from formation_ctrl.launch import cli
from formation_ctrl.launch.domain import DomainCheck
from formation_ctrl.launch.spec import ProcessSpec, StackSpec, processes
from formation_ctrl.launch.summary import SUMMARY_KEYS
from formation_ctrl.launch.supervisor import ExitStatus, RunResult

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / 'config' / 'paper_tracking_connected.yaml'


class FakeSupervisor:
    """Stands in for the supervisor: records what it was given, returns a canned result."""

    result = RunResult(0, False, 'sim', {})
    started: list[ProcessSpec] = []

    def __init__(self, procs: list[ProcessSpec], **kwargs: object) -> None:
        FakeSupervisor.started = list(procs)

    def run(self) -> RunResult:
        return self.result


@pytest.fixture
def fake(monkeypatch) -> type[FakeSupervisor]:
    monkeypatch.setattr(cli, 'Supervisor', FakeSupervisor)
    monkeypatch.setattr(cli, 'check_domain', lambda spec: DomainCheck())
    FakeSupervisor.result = RunResult(0, False, 'sim', {})
    FakeSupervisor.started = []
    return FakeSupervisor


@pytest.mark.parametrize(
    ('args', 'message'),
    [
        (['--link-loss', '1'], 'run.sh: --link-loss 1.0: must be in [0, 1)'),
        (['--duration', '1e400'], 'run.sh: --duration inf: must be a finite number > 0 s'),
        (['--duration', '61'], 'run.sh: --duration 61.0: longer than the scenario'),
        (['--rate', '-1'], 'run.sh: --rate -1.0: must be a finite number >= 0'),
        (['--param', 'controller:name:=a b'], "unknown parameter 'name' of the controllers"),
        (['--param', 'sim:wait_for_nodes:=[a]'], "node name 'a' must be a full name"),
        (['no_such_case'], "run.sh: scenario 'no_such_case': no such file"),
        (['--run-id', '0'], 'run.sh: --run-id 0: must be a whole number in 1..4294967295'),
        (['--run-id', '4294967296'], 'run.sh: --run-id 4294967296: must be a whole number in'),
    ],
)
def test_a_bad_option_exits_2_naming_it_before_anything_starts(
    fake, tmp_path, capsys, args, message
):
    logs = tmp_path / 'logs'
    assert cli.main(['run', *args, '--no-record', '--logs', str(logs)]) == 2
    assert message in capsys.readouterr().err
    assert fake.started == [] and not logs.exists()


@pytest.mark.parametrize(
    ('args', 'message'),
    [
        (['--link-delay', '1.5'], "argument --link-delay: invalid int value: '1.5'"),
        (['--duration', 'soon'], "argument --duration: invalid float value: 'soon'"),
        (['--executor', 'fast'], "argument --executor: invalid choice: 'fast'"),
        (['a', 'b'], 'unrecognized arguments: b'),
        (
            ['--run-id', '0x10'],
            "argument --run-id: '0x10' is not a whole number (give 1..4294967295)",
        ),
    ],
)
def test_an_option_that_does_not_parse_exits_2_naming_it(fake, capsys, args, message):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(['run', *args])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_an_existing_bag_directory_is_refused(fake, tmp_path, capsys):
    (tmp_path / 'bag').mkdir()
    assert cli.main(['run', '--bag', str(tmp_path / 'bag')]) == 2
    assert 'the bag directory already exists' in capsys.readouterr().err


def test_an_invalid_scenario_exits_2_naming_the_key(fake, tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(SCENARIO.read_text().replace('c_theta: 0.5', 'c_theta: -0.5', 1))
    assert cli.main(['run', str(bad), '--no-record']) == 2
    assert 'robots[0].gains.c_theta' in capsys.readouterr().err


def test_a_run_passes_the_summary_path_and_reports_it(fake, tmp_path, capsys):
    logs = tmp_path / 'logs'
    logs.mkdir()
    (logs / 'summary.json').write_text(json.dumps(dict.fromkeys(SUMMARY_KEYS)))
    assert cli.main(['run', '--no-record', '--lockstep', '--logs', str(logs)]) == 0
    sim = next(p for p in fake.started if p.name == 'sim')
    at = sim.argv.index(f'summary:={logs / "summary.json"}')
    assert sim.argv[at - 1] == '-p'
    assert f'run.sh: summary in {logs / "summary.json"}' in capsys.readouterr().err


def test_a_missing_summary_is_reported_not_fatal(fake, tmp_path, capsys):
    assert cli.main(['run', '--no-record', '--logs', str(tmp_path)]) == 0
    assert f'run.sh: no summary: the simulator did not write {tmp_path / "summary.json"}' in (
        capsys.readouterr().err
    )


def test_a_recorder_failure_suggests_repairing_the_bag(fake, tmp_path, capsys):
    failed = ExitStatus('recorder', 'recorder', -9, 0.0, True, True)
    fake.result = RunResult(1, False, 'sim', {'recorder': failed})
    bag = tmp_path / 'bag'
    assert cli.main(['run', '--bag', str(bag), '--logs', str(tmp_path / 'logs')]) == 1
    err = capsys.readouterr().err
    assert f'the bag may be incomplete; repair it: scripts/bag_repair.sh {bag}' in err
    assert f'run.sh: recorded to {bag}' in err


@pytest.mark.parametrize(
    ('role', 'args', 'message'),
    [
        ('virtual_center', ['--lockstep'], 'virtual_center.sh: --lockstep does not apply to the '
         'virtual centre: it has no mode'),
        ('controller', ['7'], "controller.sh: ROBOT 7: not a robot of 'paper_tracking_connected' "
         '(robots 1, 2, 3)'),
        ('controller', ['1', '--duration', '5'], 'controller.sh: --duration does not apply to a '
         'controller: it is an option of the simulator only'),
        ('sim', ['--v-max', '1'], 'sim.sh: --v-max does not apply to the simulator'),
        ('sim', ['--param', 'nope:=1'], "sim.sh: --param 'sim:nope:=1': unknown parameter 'nope'"),
        ('sim', ['--param', 'sim:rate:=1'], "unknown parameter 'sim:rate'"),
    ],
)  # fmt: skip
def test_a_node_start_refuses_what_does_not_apply_to_the_node(capsys, role, args, message):
    assert cli.main(['node', role, str(SCENARIO), *args]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    ('role', 'args', 'name', 'options'),
    [
        ('sim', ['--lockstep', '--duration', '5'], 'sim', {'lockstep': True, 'duration': 5.0}),
        ('controller', ['2', '--lockstep', '--v-max', '2'], 'controller2',
         {'lockstep': True, 'v_max': 2.0}),
        ('virtual_center', ['--param', 'lead_time:=0.2'], 'virtual_center',
         {'params': ['virtual_center:lead_time:=0.2']}),
        ('virtual_center', ['--run-id', '9'], 'virtual_center', {'run_id': 9}),
        ('controller', ['3', '--run-id', '9'], 'controller3', {'run_id': 9}),
        ('sim', ['--run-id', '9'], 'sim', {'run_id': 9}),
    ],
)  # fmt: skip
def test_a_node_start_runs_exactly_the_process_run_would(monkeypatch, role, args, name, options):
    ran: list[tuple[str, tuple[str, ...], str | None]] = []
    monkeypatch.setattr(
        cli.os,
        'execve',
        lambda path, argv, env: ran.append((path, argv, env.get('FORMATION_EXECUTOR'))),
    )
    cli.main(['node', role, str(SCENARIO), *args, '--executor', 'events'])
    spec = StackSpec.create(SCENARIO, record=False, executor='events', **options)
    expected = next(p for p in processes(spec) if p.name == name)
    assert ran == [(expected.argv[0], expected.argv, 'events')]


def test_a_run_prints_its_run_id_passes_it_and_records_it_in_run_json(fake, tmp_path, capsys):
    logs = tmp_path / 'logs'
    assert cli.main(['run', '--no-record', '--run-id', '4242', '--logs', str(logs)]) == 0
    assert 'run id 4242; logs in' in capsys.readouterr().err
    centre = next(p for p in fake.started if p.name == 'virtual_center')
    assert 'run_id:=4242' in centre.argv
    record = json.loads((logs / 'run.json').read_text())
    assert record['run_id'] == 4242 and record['exit_code'] == 0
    assert record['scenario'] == 'paper_tracking_connected'


def test_each_run_draws_its_own_run_id(fake, tmp_path):
    drawn = []
    for n in range(3):
        logs = tmp_path / str(n)
        assert cli.main(['run', '--no-record', '--logs', str(logs)]) == 0
        drawn.append(json.loads((logs / 'run.json').read_text())['run_id'])
    assert len(set(drawn)) == 3 and all(1 <= i < 2**32 for i in drawn)


def test_the_run_json_keeps_a_failed_runs_exit_code(fake, tmp_path):
    fake.result = RunResult(3, False, 'sim', {})
    assert cli.main(['run', '--no-record', '--logs', str(tmp_path)]) == 3
    assert json.loads((tmp_path / 'run.json').read_text())['exit_code'] == 3


@pytest.fixture
def recorded(fake, monkeypatch, tmp_path):
    """A recorded run: the fake supervisor makes the bag folder; the verdict is a stand-in
    that records its arguments (``fake_verdict(code, out, err)`` sets what it does)."""
    bag = tmp_path / 'bag'
    calls = tmp_path / 'verdict-args'

    class Recording(FakeSupervisor):
        def run(self) -> RunResult:
            if any(p.role == 'recorder' for p in FakeSupervisor.started):
                bag.mkdir()
            return self.result

    monkeypatch.setattr(cli, 'Supervisor', Recording)

    def fake_verdict(code: int, out: str = '', err: str = '') -> None:
        script = (
            'import sys; from pathlib import Path; '
            f'Path({str(calls)!r}).write_text(chr(10).join(sys.argv[1:])); '
            f'print({out!r}); print({err!r}, file=sys.stderr); sys.exit({code})'
        )
        monkeypatch.setattr(cli, 'VERDICT', (sys.executable, '-c', script))

    return bag, calls, fake_verdict


@pytest.mark.parametrize('run_code', [0, 3])
def test_a_recorded_run_prints_the_verdict_of_its_bag_and_keeps_its_exit_code(
    recorded, fake, tmp_path, capsys, run_code
):
    bag, calls, fake_verdict = recorded
    fake_verdict(0, 'verdict x: converged\n  V monotone')
    fake.result = RunResult(run_code, False, 'sim', {})
    logs = tmp_path / 'logs'
    assert cli.main(['run', '--bag', str(bag), '--logs', str(logs)]) == run_code
    err = capsys.readouterr().err
    assert 'verdict x: converged\n  V monotone\n' in err
    assert f'run.sh: verdict in {bag / "verdict.json"} and verdict.md' in err
    assert calls.read_text().split('\n') == [
        str(bag), '--scenario', str(SCENARIO), '--out', str(bag)
    ]  # fmt: skip


@pytest.mark.parametrize('run_code', [0, 1])
def test_a_verdict_that_cannot_be_computed_is_reported_and_changes_no_exit_code(
    recorded, fake, tmp_path, capsys, run_code
):
    bag, _, fake_verdict = recorded
    fake_verdict(1, '', 'verdict: the bag has no odometry')
    fake.result = RunResult(run_code, False, 'sim', {})
    assert cli.main(['run', '--bag', str(bag), '--logs', str(tmp_path / 'l')]) == run_code
    assert 'run.sh: no verdict: verdict: the bag has no odometry (retry: python -m ' in (
        capsys.readouterr().err
    )


def test_no_verdict_without_a_recording_or_after_an_interrupt(recorded, fake, tmp_path, capsys):
    bag, calls, fake_verdict = recorded
    fake_verdict(0, 'verdict x: converged')
    assert cli.main(['run', '--no-record', '--logs', str(tmp_path / 'a')]) == 0
    fake.result = RunResult(130, True, None, {})
    assert cli.main(['run', '--bag', str(bag), '--logs', str(tmp_path / 'b')]) == 130
    err = capsys.readouterr().err
    assert not calls.exists() and 'run.sh: verdict' not in err and 'no verdict' not in err
