"""The sampled-data bound: the longest control period for which the linearised loop is stable.

See :func:`period_analysis`; a changed configuration of a schedule is analysed over its own
steps (first_step..K) with its own gains and edges.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
from collections.abc import Callable, Iterator

import numpy as np
from numpy.typing import NDArray

from formation_ctrl.core.control_law import error_jacobian
from formation_ctrl.core.errors import ScenarioError
from formation_ctrl.core.scenario.bounds import (
    HEADING_STEP,
    MAX_SPECTRUM_WORK,
    REFINE,
    ZERO_MODE_TOLERANCE,
)
from formation_ctrl.core.scenario.checks import sample_robots
from formation_ctrl.core.scenario.grid import chunks
from formation_ctrl.core.scenario.model import PeriodAnalysis, Scenario

__all__ = ['check_period', 'fastest_mode', 'max_stable_period', 'period_analysis']


def _isotropic(scenario: Scenario) -> bool:
    """True when every gain matrix is a multiple of the identity (rotation-invariant loop)."""
    return all(r.gains.c_xe == r.gains.c_ye for r in scenario.robots) and all(
        e.c_x == e.c_y for e in scenario.edges
    )


def _heading_distance(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """max over robots of the distance modulo pi between heading configurations [rad]."""
    d = np.remainder(a - b + 0.5 * math.pi, math.pi) - 0.5 * math.pi
    return np.asarray(np.max(np.abs(d), axis=-1), dtype=np.float64)


def _checkpoints(
    scenario: Scenario,
    step: float,
    limit: int,
    near: NDArray[np.float64] | None = None,
) -> NDArray[np.float64] | None:
    """Heading configurations ``(M, N)`` that cover, within ``step`` [rad], the configuration of
    every control step (only of those within 2 ``step`` of ``near``, if given); None if more
    than ``limit`` would be needed."""
    known = scenario._cache.get('v_max', {})
    missing = [k for k, r in enumerate(scenario.robots) if r.id not in known]
    if missing:
        sample_robots(scenario, missing)
    tracks = [scenario.heading_track(i) for i in scenario.robot_ids]
    relative = _isotropic(scenario)
    chosen = np.empty((min(limit, 64), len(tracks)))
    count = 0
    current: NDArray[np.float64] | None = None
    for first, last in chunks(scenario.step_count, scenario.first_step):
        block = np.stack([t.headings[first : last + 1] for t in tracks], axis=1)
        if relative:
            block = block - block[:, :1]
        if near is not None:
            block = block[_heading_distance(block, near) <= 2.0 * step * REFINE]
        row = 0
        while row < block.shape[0]:
            if current is not None:
                window = block[row : row + 512]
                far = np.flatnonzero(_heading_distance(window, current) >= step)
                if far.size == 0:
                    row += window.shape[0]
                    continue
                row += int(far[0])
                distances = _heading_distance(chosen[:count], block[row])
                best = int(np.argmin(distances))
                if distances[best] < step:
                    current = chosen[best]
                    row += 1
                    continue
            if count == limit:
                return None
            if count == chosen.shape[0]:
                chosen = np.concatenate([chosen, np.empty_like(chosen)])
            chosen[count] = block[row]
            current = chosen[count]
            count += 1
            row += 1
    return chosen[:count].copy()


def _blas_thread_setter() -> Callable[[int], int] | None:
    """OpenBLAS's ``openblas_set_num_threads_local`` (per calling thread, returns the previous
    count) from the library numpy loaded, or None where there is none (not Linux, another
    BLAS, an older OpenBLAS)."""
    if 'blas_setter' in _BLAS:
        return _BLAS['blas_setter']
    setter: Callable[[int], int] | None = None
    try:
        with open('/proc/self/maps', encoding='utf-8') as maps:
            paths = {line.split()[-1] for line in maps if 'openblas' in line and '.so' in line}
        for path in sorted(paths):
            function = getattr(ctypes.CDLL(path), 'openblas_set_num_threads_local', None)
            if function is not None:
                function.argtypes = [ctypes.c_int]
                function.restype = ctypes.c_int
                setter = function
                break
    except OSError:
        setter = None
    _BLAS['blas_setter'] = setter
    return setter


_BLAS: dict[str, Callable[[int], int] | None] = {}


@contextlib.contextmanager
def _one_blas_thread() -> Iterator[None]:
    """Run the block with one OpenBLAS thread in this thread (if the library allows it).

    The spectra of the period bound are many small dense eigenvalue problems; OpenBLAS's
    threads gain nothing there and, on a busy machine, make them up to ten times slower
    (100 robots: 2-26 s with two threads, 2.4-2.9 s with one, benchmarks/validation_bench.py).
    """
    setter = _blas_thread_setter()
    previous = setter(1) if setter is not None else 0
    try:
        yield
    finally:
        if setter is not None and previous > 0:
            setter(previous)


def _spectrum_bounds(
    scenario: Scenario, configs: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(rho (M,), limit (M,))`` of the error Jacobian at heading configurations ``(M, N)``."""
    speeds = scenario._cache['v_max']
    worst = np.array([speeds[i] for i in scenario.robot_ids])
    rho = np.zeros(configs.shape[0])
    limit = np.full(configs.shape[0], math.inf)
    batch = max(1, 2_000_000 // (9 * len(scenario.robots) ** 2))
    with _one_blas_thread():
        _spectra_into(scenario, configs, worst, batch, rho, limit)
    return rho, limit


def _spectra_into(
    scenario: Scenario,
    configs: NDArray[np.float64],
    worst: NDArray[np.float64],
    batch: int,
    rho: NDArray[np.float64],
    limit: NDArray[np.float64],
) -> None:
    """Fill ``rho`` and ``limit`` (M,) with the bounds at ``configs`` (M, N), batch by batch."""
    for start in range(0, configs.shape[0], batch):
        headings = configs[start : start + batch]
        jac = error_jacobian(
            headings,
            np.broadcast_to(worst, headings.shape),
            scenario.gains,
            scenario.edges,
            robot_ids=scenario.robot_ids,
        )
        with np.errstate(all='ignore'):
            finite = bool(np.all(np.isfinite(jac)))
            eigenvalues = np.linalg.eigvals(jac) if finite else jac[..., 0]
        if not (finite and np.all(np.isfinite(eigenvalues))):
            raise ScenarioError(
                f'{scenario.source}: gains: the linearised closed loop is not finite '
                '(gains or speeds too large)'
            )
        for m, values in enumerate(np.asarray(eigenvalues, dtype=np.complex128)):
            rho[start + m], limit[start + m] = _bounds(values)


def period_analysis(scenario: Scenario) -> PeriodAnalysis:
    """The sampled-data bound of a scenario (computed once, then cached).

    The closed-loop error dynamics (4), (7), (8) are linearised about zero error along the
    desired trajectory (:func:`~formation_ctrl.core.control_law.error_jacobian`, with each
    robot's worst-case (largest) v^d over the run). Under a zero-order hold a mode lambda
    becomes, to first order in the period T, the discrete mode 1 + T lambda, stable iff
    T < 2 |Re lambda| / |lambda|^2 (= 2 / |lambda| for a real mode); zero modes are neutral for
    any T and ignored (:data:`ZERO_MODE_TOLERANCE`).

    Where it is evaluated (instead of at each of the K control steps, which for 100 robots
    would be K eigenvalue problems of size 300): the Jacobian depends on time only through the
    desired headings, and on each heading only modulo pi (turning one robot's heading by pi is
    a similarity: the signs of its heading-error row and column); with isotropic gains
    (c_xe = c_ye, c_x = c_y) only on the headings relative to one robot. The spectrum is
    evaluated at heading configurations chosen so that the configuration of *every* control
    step lies within :data:`HEADING_STEP` (max over robots, modulo pi) of an evaluated one, then
    again with the spacing HEADING_STEP / :data:`REFINE` around the worst of them. Why that is
    enough: the bound varies slowly with the headings. The fast, along-heading modes are the
    eigenvalues a of A = U^T L U (U the unit heading vectors, L the gain Laplacian); moving
    every heading by at most d moves a by at most 2 d sqrt(a ||L||) to first order, i.e. the
    bound 2/a by a relative 2 d at most; A is a trigonometric polynomial of degree 2 in the
    headings, so at a smooth worst case (where the first-order change vanishes) the miss is at
    most about 4 d^2. Hence the computed bound exceeds the true one by at most about 1e-4 at a
    smooth worst case (d = HEADING_STEP / REFINE), and by at most 2 HEADING_STEP = 10% if the
    worst case were a narrow crossing of two modes away from every evaluated configuration.
    Measured on the paper cases: equal to evaluating every control step within 1e-4
    (tests/unit/test_scenario.py). The work is capped at about :data:`MAX_SPECTRUM_WORK` /
    (3N)^3 spectra per pass; a scenario whose headings visit more distinct configurations gets
    a coarser spacing (reported as :attr:`PeriodAnalysis.step`).
    """
    cached = scenario._cache.get('period')
    if isinstance(cached, PeriodAnalysis):
        return cached
    limit = max(64, int(MAX_SPECTRUM_WORK / (3 * len(scenario.robots)) ** 3))
    step = HEADING_STEP
    configs = _checkpoints(scenario, step, limit)
    while configs is None:  # too many distinct configurations: coarser, within the budget
        step *= 2.0
        configs = _checkpoints(scenario, step, limit)
    rho, bound = _spectrum_bounds(scenario, configs)
    count = configs.shape[0]
    worst = int(np.argmin(bound))
    fine = step / REFINE
    finer = _checkpoints(scenario, fine, limit, near=configs[worst])
    while finer is None:
        fine *= 2.0
        finer = _checkpoints(scenario, fine, limit, near=configs[worst])
    fine_rho, fine_bound = _spectrum_bounds(scenario, finer)
    rho = np.append(rho, fine_rho)
    bound = np.append(bound, fine_bound)
    count += finer.shape[0]
    result = PeriodAnalysis(float(np.max(rho)), float(np.min(bound)), count, step)
    if not (math.isfinite(result.rho) and result.limit > 0.0):
        raise ScenarioError(
            f'{scenario.source}: gains: the period bound is not a positive number '
            f'(rho = {result.rho!r} 1/s, max stable period = {result.limit!r} s)'
        )
    scenario._cache['period'] = result
    return result


def _bounds(eigenvalues: NDArray[np.complex128]) -> tuple[float, float]:
    """``(fastest mode [1/s], max stable period [s])`` from eigenvalues of the Jacobian."""
    with np.errstate(all='ignore'):
        size = np.abs(eigenvalues)
        rho = float(np.max(size)) if size.size else 0.0
        # Exactly-zero modes (consensus directions of C_i^e = 0, lost tracking axes) are
        # neutral for any period; drop them with a relative tolerance.
        keep = size > ZERO_MODE_TOLERANCE * max(rho, 1.0)
        if not np.any(keep):
            return rho, math.inf
        lam = eigenvalues[keep]
        periods = 2.0 * np.maximum(-lam.real, 0.0) / np.abs(lam) ** 2
    return rho, float(np.min(periods))


def fastest_mode(scenario: Scenario) -> float:
    """Fastest closed-loop mode rho [1/s]: the largest |eigenvalue| of the error Jacobian over
    the run (see :func:`period_analysis`)."""
    return period_analysis(scenario).rho


def max_stable_period(scenario: Scenario) -> float:
    """Longest control period [s] for which the sampled linearised loop stays stable.

    The smallest 2 |Re lambda| / |lambda|^2 over the modes of the error Jacobian and the run
    (see :func:`period_analysis`). A period T is accepted iff T * rho_s <= 1 with
    rho_s = 1 / max_stable_period (the sampled-data rate; rho_s = rho / 2 for a real mode).
    """
    return period_analysis(scenario).limit


def _check_period(
    scenario: Scenario, period_ns: int, analysis: PeriodAnalysis, where: str
) -> None:
    period = period_ns * 1e-9
    if not period <= analysis.limit:
        raise ScenarioError(
            f'{scenario.source}: {where}: control period {period * 1e3:.4g} ms is too long for '
            f'the gains: max stable period {analysis.limit * 1e3:.4g} ms (period * rho_s = '
            f'{period / analysis.limit:.3g} > 1; fastest closed-loop mode rho = '
            f'{analysis.rho:.4g} 1/s)'
        )


def check_period(scenario: Scenario, period_ns: int | None = None) -> None:
    """Raise ScenarioError if ``period_ns`` (default: the scenario's) exceeds the bound.

    The bound is :func:`max_stable_period` (computed once per scenario).
    """
    pns = scenario.period_ns if period_ns is None else int(period_ns)
    _check_period(scenario, pns, period_analysis(scenario), 'period')
