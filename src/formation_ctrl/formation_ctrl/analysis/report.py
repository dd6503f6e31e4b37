"""Reproduce Section IV of the paper: four runs, their figures, and the claims checked.

Usage (scripts/reproduce_paper.sh)::

    python -m formation_ctrl.analysis.report [--reference] [--cases NAME ...] [--duration S]
        [--figures DIR] [--results FILE] [--beyond FILE] [--work DIR] [--no-crosscheck]
        [--retries N] [--from-bags DIR] [--extras-only | --no-extras]

For each case (config/paper_<case>.yaml: tracking_connected, tracking_disconnected,
coordination_connected, coordination_disconnected) it runs the distributed ROS 2 stack with
``scripts/run.sh CONFIG --lockstep --bag DIR`` (DIR under ``--work``, default
``bags/reproduce-<timestamp>/``), or with ``--reference`` the sampled-data reference simulator
instead; writes the figures and metrics to ``docs/figures/<case>/`` (plotting.write_report);
then writes ``docs/paper-results.md``: every claim of Section IV with the measured numbers that
support or contradict it, and (unless ``--no-crosscheck`` or ``--reference``) a table comparing
the ROS runs with the reference simulator sample by sample. ``--from-bags DIR`` rebuilds the
figures and the report from the bags ``DIR/<case>`` of an earlier reproduction instead of
running the stack again. Progress goes to stderr.

Then (unless ``--no-extras``) the reference-only sections of :mod:`formation_ctrl.analysis.beyond`:
in ``docs/paper-results.md`` the printed IV-A centre against the counter-clockwise one, the
claims in continuous time beside the sampled ones and the coupling sweep; in
``docs/beyond-the-paper.md`` (``--beyond``) the clipped paper law against the bounded law under
the same robot limits. ``--extras-only`` regenerates only those (the stack sections of
``--results`` stay as they are).
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from formation_ctrl.analysis.metrics import compute_metrics, coordination_signal
from formation_ctrl.analysis.plotting import write_report
from formation_ctrl.analysis.run_data import RunData, from_bag, from_run_result, stderr_progress
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.paths import repository_root
from formation_ctrl.core.progress import Progress
from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import Scenario, load_scenario
from formation_ctrl.recording.provenance import code_version
from formation_ctrl.recording.reader import open_bag

ROOT = repository_root()
CASES = (
    'tracking_connected',
    'tracking_disconnected',
    'coordination_connected',
    'coordination_disconnected',
)
CM = 0.01
MM = 0.001
#: A robot whose errors differ by less than this from the run without the perturbation did
#: not react [m]: 1e-15 in sampled runs, a few 1e-9 from the ODE solver's tolerance in
#: continuous time.
NO_REACTION = 1e-6


@dataclass
class CaseResult:
    """One case: its scenario, the run the figures show, its metrics, and the reference."""

    name: str
    scenario: Scenario
    run: RunData
    metrics: dict[str, Any]
    reference: RunData | None
    source: str
    unperturbed: RunData | None = None
    code_version: str = ''


@dataclass(frozen=True)
class Claim:
    """A claim of Section IV, the verdict of the measurements and the numbers behind it."""

    section: str
    quote: str
    verdict: str
    evidence: str
    figures: tuple[str, ...]


# --- running the cases ---------------------------------------------------------------------


def _reference_run(scenario: Scenario, duration: float | None, path: str) -> RunData:
    end = scenario.duration if duration is None else min(duration, scenario.duration)
    progress = Progress(f'reproduce: reference {scenario.name}', end, 's')
    progress.update(0.0)
    result = simulate_sampled(scenario, t_end=duration, progress=progress.update)
    progress.finish()
    return from_run_result(result, scenario, path)


def _stack_run(config: Path, bag: Path, duration: float | None, retries: int) -> RunData:
    """Run the stack once (again, into a fresh bag, up to ``retries`` times if it fails)."""
    for attempt in range(retries + 1):
        target = bag if attempt == 0 else bag.with_name(f'{bag.name}-retry{attempt}')
        command = [
            str(ROOT / 'scripts' / 'run.sh'),
            str(config),
            '--lockstep',
            '--bag',
            str(target),
        ]
        if duration is not None:
            command += ['--duration', str(duration)]
        stderr_progress(f'reproduce: {" ".join(command)}')
        done = subprocess.run(command, check=False)
        if done.returncode == 0:
            return from_bag(target, progress=stderr_progress)
        stderr_progress(
            f'reproduce: run.sh failed with exit status {done.returncode} '
            f'(attempt {attempt + 1} of {retries + 1})'
        )
    raise FormationError(f'scripts/run.sh {config} failed {retries + 1} times')


def run_case(
    name: str,
    *,
    reference_only: bool,
    crosscheck: bool,
    duration: float | None,
    work: Path,
    figures: Path,
    retries: int = 1,
    from_bags: Path | None = None,
) -> CaseResult:
    config = ROOT / 'config' / f'paper_{name}.yaml'
    scenario = load_scenario(config)
    reference = None
    if reference_only or crosscheck:
        reference = _reference_run(scenario, duration, f'reference simulator ({config.name})')
    if reference_only:
        assert reference is not None
        run, source = reference, 'reference simulator (sampled data, exact arcs)'
    elif from_bags is not None:
        run = from_bag(from_bags / name, progress=stderr_progress)
        source = f'ROS 2 stack, bag {run.source}'
    else:
        bag = work / name
        run = _stack_run(config, bag, duration, retries)
        source = f'ROS 2 stack, bag {run.source}'
    write_report(run, figures / name)
    stderr_progress(f'reproduce: {name}: figures and metrics in {figures / name}')
    version = code_version(ROOT)
    if not reference_only:
        version = open_bag(run.source).custom_data.get('code_version', 'unknown')
    unperturbed = None
    if scenario.perturbations:
        calm = dataclasses.replace(scenario, perturbations=())
        unperturbed = _reference_run(calm, duration, 'reference simulator, no perturbation')
    return CaseResult(
        name, scenario, run, compute_metrics(run), reference, source, unperturbed, version
    )


def reaction(case: CaseResult, start: float) -> dict[int, float]:
    """max over t >= start of |e_i(t) - e_i^0(t)| per robot [m], where e^0 is the reference
    run of the same scenario without its perturbations: how much robot i reacted."""
    calm = case.unperturbed
    if calm is None:
        return {}
    run = case.run
    common, a, b = np.intersect1d(
        np.round(run.t * 1e9).astype(np.int64),
        np.round(calm.t * 1e9).astype(np.int64),
        return_indices=True,
    )
    after = common >= round(start * 1e9)
    out = {}
    for col, i in enumerate(run.robot_ids):
        d = run.errors[a[after], :, col] - calm.errors[b[after], :, col]
        out[i] = float(np.hypot(d[:, 0], d[:, 1]).max()) if d.size else float('nan')
    return out


# --- claims ----------------------------------------------------------------------------------


def _fmt(value: float | None, unit: str = '') -> str:
    if value is None:
        return 'never'
    text = f'{value:.3g}' if abs(value) < 1e4 else f'{value:.3e}'
    return f'{text} {unit}'.strip()


def _t(value: float | None) -> str:
    return 'not reached' if value is None else f'{value:.2f} s'


def _segment(metrics: Mapping[str, Any], signal: str, label: str, index: int) -> Any:
    return metrics['convergence'][signal][label]['segments'][index]['time']


def _perturbation(metrics: Mapping[str, Any]) -> Mapping[str, Any]:
    return dict(metrics['perturbations'][0]) if metrics['perturbations'] else {}


def _verdict(ok: bool, partly: bool = False) -> str:
    return 'supported' if ok else ('partly supported' if partly else 'contradicted')


def _drift(run: RunData, seconds: float) -> float:
    """max_i |e_i(end) - e_i(end - seconds)| [m]: how much the errors still move at the end."""
    k = int(np.searchsorted(run.t, run.t[-1] - seconds))
    return float(np.hypot(*(run.errors[-1] - run.errors[k])).max())


def tracking_claims(connected: CaseResult, disconnected: CaseResult) -> list[Claim]:
    """The claims of Section IV-A (Fig. 1 to 3)."""
    mc, md = connected.metrics, disconnected.metrics
    pc, pd = _perturbation(mc), _perturbation(md)
    figs_paths = (f'{connected.name}/paths.png', f'{disconnected.name}/paths.png')
    figs_errors = tuple(
        f'{case}/tracking_error_{axis}.png'
        for case in (connected.name, disconnected.name)
        for axis in 'xy'
    )
    claims = []
    sig_c = _segment(mc, 'coordination', '1cm', 0)
    sig_d = _segment(md, 'coordination', '1cm', 0)
    start_c = float(coordination_signal(connected.run)[0])
    start_d = float(coordination_signal(disconnected.run)[0])
    before_c = pc.get('max_sigma_before', mc['final']['max_sigma'])
    before_d = pd.get('max_sigma_before', md['final']['max_sigma'])
    both = sig_c is not None and sig_d is not None
    shrank = before_c < 0.1 * start_c and before_d < 0.1 * start_d
    claims.append(
        Claim(
            'IV-A',
            'robots initially converge to the desired formation geometry',
            _verdict(both, shrank),
            f'max |sigma_ij| falls from {_fmt(start_c, "m")} at t = 0 to '
            f'{_fmt(before_c, "m")} just before the perturbation at 25 s (connected; below '
            f'1 cm from t = {_t(sig_c)}) and from {_fmt(start_d, "m")} to '
            f'{_fmt(before_d, "m")} (disconnected; below 1 cm {_t(sig_d)} before 25 s). '
            f'max_i |e_i| is below 1 cm from {_t(_segment(mc, "tracking", "1cm", 0))} '
            f'(connected) and {_t(_segment(md, "tracking", "1cm", 0))} (disconnected) before '
            '25 s: without coupling the formation converges more slowly.',
            figs_paths,
        )
    )
    if pc and pd:
        perturbed = str(pd['robot'])
        others = [r for r in pd['robots'] if r != perturbed]
        rows_d = pd['robots']
        rows_c = pc['robots']
        tp = float(pd['time'])
        react_d = reaction(disconnected, tp)
        react_c = reaction(connected, tp)
        own_d = _fmt(react_d.get(int(perturbed)), 'm')
        still = bool(react_d) and all(react_d[int(r)] < NO_REACTION for r in others)
        claims.append(
            Claim(
                'IV-A',
                'disconnected topology: none of the unperturbed robots (Robots 2 and 3) reacts '
                'to the perturbation',
                _verdict(still),
                'disconnected: compared with the same run without the perturbation, the '
                'tracking errors of robots '
                + ' and '.join(
                    f'{r} differ by at most {_fmt(react_d.get(int(r)), "m")}' for r in others
                )
                + f' after t = {tp:g} s (robot {perturbed}: {own_d}; no reaction: below '
                f'{NO_REACTION:g} m); '
                'their errors just keep decaying ('
                + ', '.join(
                    f'|e_{r}| {_fmt(rows_d[r]["error_before"], "m")} before, at most '
                    f'{_fmt(rows_d[r]["peak_error"], "m")} after'
                    for r in others
                )
                + ').',
                (f'{disconnected.name}/paths.png', *figs_errors[2:]),
            )
        )
        moved = bool(react_c) and all(react_c[int(r)] > CM for r in others)
        claims.append(
            Claim(
                'IV-A',
                'connected topology: both unperturbed robots also diverge from their desired '
                'trajectories in favor of formation keeping',
                _verdict(moved),
                'connected: the errors of robots '
                + ' and '.join(
                    f'{r} grow from {_fmt(rows_c[r]["error_before"], "m")} to '
                    f'{_fmt(rows_c[r]["peak_error"], "m")} (at t = {rows_c[r]["t_peak"]:.2f} s; '
                    f'{_fmt(react_c.get(int(r)), "m")} away from the run without the '
                    'perturbation)'
                    for r in others
                )
                + f'; the perturbed robot {perturbed} peaks at '
                f'{_fmt(rows_c[perturbed]["peak_error"], "m")} (disconnected: '
                f'{_fmt(rows_d[perturbed]["peak_error"], "m")}).',
                figs_paths,
            )
        )
        seg_c = mc['integrals']['segments']
        seg_d = md['integrals']['segments']
        e1_c, e1_d = seg_c[-1]['robots'][perturbed], seg_d[-1]['robots'][perturbed]
        sum0_c, sum0_d = seg_c[0]['sum_error'], seg_d[0]['sum_error']
        sum1_c, sum1_d = seg_c[-1]['sum_error'], seg_d[-1]['sum_error']
        smaller = [e1_c < e1_d, sum0_c < sum0_d, sum1_c < sum1_d]
        claims.append(
            Claim(
                'IV-A',
                'with the connected topology the errors are smaller',
                'supported'
                if all(smaller)
                else ('contradicted' if not any(smaller) else 'partly supported'),
                f'integral of |e_{perturbed}| after the perturbation: {_fmt(e1_c, "m s")} '
                f'connected vs {_fmt(e1_d, "m s")} disconnected; integral of sum_i |e_i|: '
                f'{_fmt(sum0_c, "m s")} vs {_fmt(sum0_d, "m s")} before 25 s and '
                f'{_fmt(sum1_c, "m s")} vs {_fmt(sum1_d, "m s")} after (connected vs '
                'disconnected).'
                + (
                    ' After the perturbation the unperturbed robots pay for the smaller error '
                    'of the perturbed one.'
                    if e1_c < e1_d and sum1_c > sum1_d
                    else ''
                ),
                figs_errors,
            )
        )
        sig0_c, sig0_d = seg_c[0]['max_sigma'], seg_d[0]['max_sigma']
        sig1_c, sig1_d = seg_c[-1]['max_sigma'], seg_d[-1]['max_sigma']
        claims.append(
            Claim(
                'IV-A',
                'connected: close matching of e_1, e_2 and e_3 (robots aim at coordination '
                'as well as tracking)',
                _verdict(sig0_c < sig0_d and sig1_c < sig1_d, sig1_c < sig1_d or sig0_c < sig0_d),
                f'integral of max |sigma_ij|: {_fmt(sig0_c, "m s")} connected vs '
                f'{_fmt(sig0_d, "m s")} disconnected before 25 s, {_fmt(sig1_c, "m s")} vs '
                f'{_fmt(sig1_d, "m s")} after; max |sigma_ij| back below 1 cm '
                f'{_t(pc["sigma_recovery_1cm"])} after the perturbation (connected) vs '
                f'{_t(pd["sigma_recovery_1cm"])} (disconnected).',
                (
                    f'{connected.name}/coordination_errors.png',
                    f'{disconnected.name}/coordination_errors.png',
                ),
            )
        )
        first = pc['sigma_recovery_1cm']
        then = pc['tracking_recovery_1cm']
        claims.append(
            Claim(
                'IV-A',
                'connected: robots first restore the formation geometry before they return to '
                'their desired individual trajectories',
                _verdict(first is not None and then is not None and first < then),
                f'after the perturbation max |sigma_ij| is below 1 cm after {_t(first)}, '
                f'max_i |e_i| only after {_t(then)}; below 1 mm: '
                f'{_t(pc["sigma_recovery_1mm"])} vs {_t(pc["tracking_recovery_1mm"])}.',
                (f'{connected.name}/coordination_errors.png', *figs_errors[:2]),
            )
        )
    end_c = mc['final']['max_error']
    end_d = md['final']['max_error']
    claims.append(
        Claim(
            'IV-A',
            'tracking errors converge to zero (Theorem 3.1, with either topology)',
            _verdict(end_c < MM and end_d < MM),
            f'max_i |e_i| at the end ({mc["final"]["t"]:g} s): {_fmt(end_c, "m")} connected, '
            f'{_fmt(end_d, "m")} disconnected; below 1 mm for good from '
            f'{_t(mc["convergence"]["tracking"]["1mm"]["whole_run"])} and '
            f'{_t(md["convergence"]["tracking"]["1mm"]["whole_run"])}.',
            figs_errors,
        )
    )
    return claims


def coordination_claims(connected: CaseResult, disconnected: CaseResult) -> list[Claim]:
    """The claims of Section IV-B (Fig. 4 to 6)."""
    mc, md = connected.metrics, disconnected.metrics
    fc, fd = mc['final'], md['final']
    figs_c = tuple(f'{connected.name}/{n}' for n in ('paths.png', 'tracking_error_x.png'))
    figs_d = tuple(f'{disconnected.name}/{n}' for n in ('paths.png', 'tracking_error_x.png'))
    norms_c = [row['norm'] for row in fc['robots'].values()]
    norms_d = [row['norm'] for row in fd['robots'].values()]
    drift = _drift(connected.run, 5.0)
    pairs_d = ', '.join(f'{k}: {_fmt(v, "m")}' for k, v in fd['pairs'].items())
    return [
        Claim(
            'IV-B',
            'connected: robots create the desired formation shape (the coordination errors go '
            'to zero)',
            _verdict(fc['max_sigma'] < MM),
            f'max |sigma_ij| is {_fmt(fc["max_sigma"], "m")} at t = {fc["t"]:g} s, below 1 cm '
            f'from {_t(mc["convergence"]["coordination"]["1cm"]["whole_run"])} and below 1 mm '
            f'from {_t(mc["convergence"]["coordination"]["1mm"]["whole_run"])}.',
            (f'{connected.name}/coordination_errors.png', *figs_c),
        ),
        Claim(
            'IV-B',
            'connected: as expected, they do not follow the desired trajectory; they follow it '
            'in a translated sense (the tracking errors are in consensus, not zero)',
            _verdict(min(norms_c) > CM and fc['spread'] < MM and drift < MM),
            f'final |e_i| = {", ".join(_fmt(n, "m") for n in norms_c)}; common offset '
            f'({_fmt(fc["mean_error"][0])}, {_fmt(fc["mean_error"][1])}) m with a spread of '
            f'{_fmt(fc["spread"], "m")} around it; the errors moved by at most '
            f'{_fmt(drift, "m")} over the last 5 s.',
            figs_c,
        ),
        Claim(
            'IV-B',
            "disconnected: the robots' heading angles converge to their desired values",
            _verdict(fd['max_heading_error'] < 1e-3),
            f'max_i |theta_i^e| is {_fmt(fd["max_heading_error"], "rad")} at the end, below '
            f'0.01 rad from {_t(md["convergence"]["heading"]["0.01rad"]["whole_run"])}.',
            figs_d,
        ),
        Claim(
            'IV-B',
            'disconnected: the robots neither track their individual trajectories nor are '
            'coordinated with each other (the tracking errors differ)',
            _verdict(min(norms_d) > CM and fd['max_sigma'] > CM),
            f'final |e_i| = {", ".join(_fmt(n, "m") for n in norms_d)}; final max '
            f'|sigma_ij| = {_fmt(fd["max_sigma"], "m")} ({pairs_d}).',
            (f'{disconnected.name}/coordination_errors.png', *figs_d),
        ),
    ]


def lyapunov_claim(cases: Sequence[CaseResult]) -> Claim:
    rows = []
    for c in cases:
        lyap = c.metrics['lyapunov']
        rows.append(
            f'{c.name}: V from {_fmt(lyap["V0"])} to {_fmt(lyap["V_final"])}, '
            f'{lyap["increases_above_floor"]} rises while V > 1e-6 of its largest value '
            f'(largest {_fmt(lyap["max_relative_increase_above_floor"])} relative), '
            f'{lyap["increases"]} rises in all (largest {_fmt(lyap["max_increase"])} absolute)'
        )
    ok_above = all(c.metrics['lyapunov']['increases_above_floor'] == 0 for c in cases)
    return Claim(
        'III',
        'V of eq. (9) never increases along the closed loop (eq. (10)), except where a '
        'perturbation displaces a robot',
        _verdict(ok_above),
        '; '.join(rows)
        + '. The sampled (zero-order hold) loop is not the continuous-time loop of the '
        'theorem; rises where V is at rounding level do not contradict it.',
        tuple(f'{c.name}/lyapunov.png' for c in cases),
    )


# --- cross-check -----------------------------------------------------------------------------


def crosscheck_row(case: CaseResult) -> dict[str, Any] | None:
    """Largest differences between the shown run and the reference on common samples."""
    ref = case.reference
    if ref is None or ref is case.run:
        return None
    run = case.run
    common, a, b = np.intersect1d(
        np.round(run.t * 1e9).astype(np.int64),
        np.round(ref.t * 1e9).astype(np.int64),
        return_indices=True,
    )
    if common.size == 0:
        return {'samples': 0}
    dtheta = run.poses[a, 2] - ref.poses[b, 2]
    dtheta = (dtheta + np.pi) % (2 * np.pi) - np.pi
    conv_run = case.metrics['convergence']['tracking']['1cm']['whole_run']
    conv_ref = compute_metrics(ref)['convergence']['tracking']['1cm']['whole_run']
    return {
        'samples': int(common.size),
        'of': int(ref.t.size),
        'position': float(np.abs(run.poses[a, :2] - ref.poses[b, :2]).max()),
        'heading': float(np.abs(dtheta).max()),
        'errors': float(np.abs(run.errors[a] - ref.errors[b]).max()),
        'heading_errors': float(np.abs(run.heading_errors[a] - ref.heading_errors[b]).max()),
        'inputs': float(np.nanmax(np.abs(run.inputs[a] - ref.inputs[b]))),
        'V': float(np.abs(run.V[a] - ref.V[b]).max() / max(np.abs(ref.V).max(), 1e-300)),
        'settle': (conv_run, conv_ref),
    }


# --- report ----------------------------------------------------------------------------------


def _summary_table(cases: Sequence[CaseResult]) -> list[str]:
    lines = [
        r'| case | max_i \|e_i\| < 1 cm from | < 1 mm from | max \|sigma_ij\| < 1 cm from | '
        r'final max_i \|e_i\| | final max \|sigma_ij\| | final max \|theta^e\| | '
        r'peak \|v\| | peak \|omega\| |',
        '|---|---|---|---|---|---|---|---|---|',
    ]
    for c in cases:
        m = c.metrics
        conv = m['convergence']
        lines.append(
            f'| {c.name} | {_t(conv["tracking"]["1cm"]["whole_run"])} | '
            f'{_t(conv["tracking"]["1mm"]["whole_run"])} | '
            f'{_t(conv["coordination"]["1cm"]["whole_run"])} | '
            f'{_fmt(m["final"]["max_error"], "m")} | {_fmt(m["final"]["max_sigma"], "m")} | '
            f'{_fmt(m["final"]["max_heading_error"], "rad")} | '
            f'{_fmt(m["peaks"]["v"], "m/s")} | {_fmt(m["peaks"]["omega"], "rad/s")} |'
        )
    return lines


def _claims_section(claims: Sequence[Claim]) -> list[str]:
    lines: list[str] = []
    for n, claim in enumerate(claims, start=1):
        links = ', '.join(f'[{f}](figures/{f})' for f in claim.figures)
        lines += [
            f'{n}. *"{claim.quote}"* (Section {claim.section}) -- **{claim.verdict}**.  ',
            f'   {claim.evidence}  ',
            f'   Figures: {links}',
            '',
        ]
    return lines


def write_results(
    cases: Sequence[CaseResult], claims: Sequence[Claim], path: Path, reference_only: bool
) -> None:
    now = datetime.now().astimezone().strftime('%Y-%m-%d %H:%M %Z')
    versions = ', '.join(f'`{v}`' for v in sorted({c.code_version for c in cases}))
    source = (
        'the sampled-data reference simulator (`--reference`: the ROS stack was not run)'
        if reference_only
        else 'the distributed ROS 2 stack in deterministic lockstep (`scripts/run.sh CONFIG '
        '--lockstep --bag DIR`), read back from its bags'
    )
    lines = [
        '# Section IV of the paper, reproduced',
        '',
        f'Generated by `scripts/reproduce_paper.sh{" --reference" if reference_only else ""}` '
        f'on {now} (code version `{code_version(ROOT)}`); the runs were made with code '
        f'version {versions}. The numbers come from {source}. '
        'Scenario files: ' + ', '.join(f'`config/paper_{c.name}.yaml`' for c in cases) + '; '
        'the typos of the printed setup are fixed as in the scenario files (see their comments '
        'and docs/paper.md). Every case runs at '
        + ', '.join(sorted({f'{c.scenario.control_rate:g} Hz' for c in cases}))
        + ' (the paper is continuous-time; 10 ms periods diverge with its gains). '
        'Figures and the full metrics of each case are in `docs/figures/<case>/` '
        '(`metrics.md`, `metrics.json`).',
        '',
        'Conventions: "below 1 cm from t" = the first sample time after which the signal '
        'stays below 1 cm; sigma_ij = e_i - e_j over all pairs; the perturbation of IV-A '
        'displaces robot 1 by (1, -0.5) m at t = 25 s.',
        '',
        '## Summary',
        '',
        *_summary_table(cases),
        '',
        'The peak inputs are those of the unsaturated law at t = 0: the paper does not limit '
        'them (its future work names actuator limits).',
        '',
        '## Claims',
        '',
        *_claims_section(claims),
    ]
    rows = [(c.name, row) for c in cases if (row := crosscheck_row(c)) is not None]
    lines += ['## Cross-check: ROS stack vs reference simulator', '']
    if not rows:
        lines.append(
            'Not run (' + ('`--reference`' if reference_only else '`--no-crosscheck`') + ').'
        )
    else:
        lines += [
            'Largest absolute differences over the samples both runs have (the reference '
            'computes each step with exactly the calls a controller node makes):',
            '',
            '| case | samples | position [m] | heading [rad] | e [m] | theta^e [rad] | '
            'v, omega | V (relative) | max_i \\|e_i\\| < 1 cm from (stack / reference) |',
            '|---|---|---|---|---|---|---|---|---|',
        ]
        for name, r in rows:
            if r['samples'] == 0:
                lines.append(f'| {name} | 0 | | | | | | | |')
                continue
            lines.append(
                f'| {name} | {r["samples"]} of {r["of"]} | {r["position"]:.2e} | '
                f'{r["heading"]:.2e} | {r["errors"]:.2e} | {r["heading_errors"]:.2e} | '
                f'{r["inputs"]:.2e} | {r["V"]:.2e} | {_t(r["settle"][0])} / '
                f'{_t(r["settle"][1])} |'
            )
    lines += [
        '',
        '## Regenerate',
        '',
        '```bash',
        'scripts/reproduce_paper.sh              # the ROS stack, with the cross-check',
        'scripts/reproduce_paper.sh --reference  # the reference simulator only (no ROS)',
        'scripts/reproduce_paper.sh --extras-only  # only the reference-only sections below',
        '```',
        '',
    ]
    path.write_text('\n'.join(lines))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='reproduce_paper.sh', description='Reproduce Section IV of the paper.'
    )
    parser.add_argument('--reference', action='store_true', help='reference simulator only')
    parser.add_argument('--cases', nargs='+', choices=CASES, default=list(CASES))
    parser.add_argument('--duration', type=float, help='shorten every run to S seconds')
    parser.add_argument('--figures', default=str(ROOT / 'docs' / 'figures'))
    parser.add_argument('--results', default=str(ROOT / 'docs' / 'paper-results.md'))
    parser.add_argument('--work', help='where the bags go (default bags/reproduce-<timestamp>)')
    parser.add_argument('--no-crosscheck', action='store_true', help='skip the reference runs')
    parser.add_argument(
        '--retries', type=int, default=1, help='run a failed stack run again (default once)'
    )
    parser.add_argument(
        '--from-bags',
        metavar='DIR',
        help='do not run the stack: use the bags DIR/<case> of an earlier reproduction',
    )
    parser.add_argument('--beyond', default=str(ROOT / 'docs' / 'beyond-the-paper.md'))
    extras = parser.add_mutually_exclusive_group()
    extras.add_argument(
        '--extras-only',
        action='store_true',
        help='only the reference-only sections (printed centre, continuous time, coupling '
        'sweep, limits); keep the stack sections of --results',
    )
    extras.add_argument('--no-extras', action='store_true', help='skip those sections')
    args = parser.parse_args(argv)
    if args.extras_only:
        return _extras(args)
    stamp = datetime.now().strftime('%Y%m%d-%H%M%S')
    work = Path(args.work) if args.work else ROOT / 'bags' / f'reproduce-{stamp}'
    figures = Path(args.figures)
    try:
        cases = [
            run_case(
                name,
                reference_only=args.reference,
                crosscheck=not args.no_crosscheck,
                duration=args.duration,
                work=work,
                figures=figures,
                retries=args.retries,
                from_bags=Path(args.from_bags) if args.from_bags else None,
            )
            for name in args.cases
        ]
    except FormationError as exc:
        print(f'reproduce_paper: {exc}', file=sys.stderr)
        return 1
    by_name = {c.name: c for c in cases}
    claims: list[Claim] = []
    if 'tracking_connected' in by_name and 'tracking_disconnected' in by_name:
        claims += tracking_claims(by_name['tracking_connected'], by_name['tracking_disconnected'])
    if 'coordination_connected' in by_name and 'coordination_disconnected' in by_name:
        claims += coordination_claims(
            by_name['coordination_connected'], by_name['coordination_disconnected']
        )
    claims.append(lyapunov_claim(cases))
    write_results(cases, claims, Path(args.results), args.reference)
    for claim in claims:
        stderr_progress(f'reproduce: [{claim.verdict}] {claim.quote}')
    if not args.no_extras:
        return _extras(args)
    print(args.results)
    return 0


def _extras(args: argparse.Namespace) -> int:
    """The reference-only sections (analysis.beyond) into --results and --beyond."""
    from formation_ctrl.analysis.beyond import write_extras  # noqa: PLC0415 (imports this)

    try:
        write_extras(Path(args.results), Path(args.beyond), Path(args.figures), args.duration)
    except FormationError as exc:
        print(f'reproduce_paper: {exc}', file=sys.stderr)
        return 1
    print(args.results)
    print(args.beyond)
    return 0


if __name__ == '__main__':
    sys.exit(main())
