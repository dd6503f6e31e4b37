"""How many deadline misses the paper's IV-A loop tolerates: a pure sampled-data model.

The sampled-data loop of config/paper_tracking_connected.yaml (5 ms, zero-order hold, exact
arcs) where, at each step, a robot's new command is lost with a two-state Markov model (a
miss starts with probability p_enter and goes on with probability p_stay) and the robot holds
its previous command, as the simulator's real-time mode does on a deadline miss. `shared`
misses hit every robot at once (a stalled machine), `independent` ones each robot on its own.
Prints one line per setting: the miss rate and the final error (or when it diverged).

usage: python benchmarks/miss_model.py [--duration S] [--seed N]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from formation_ctrl.core.control_law import control, mu, tracking_error
from formation_ctrl.core.kinematics import arc_step
from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.core.timebase import step_time
from formation_ctrl.core.trajectory import desired_state

SCENARIO = Path(__file__).resolve().parents[1] / 'config' / 'paper_tracking_connected.yaml'
SETTINGS = ((0.05, 0.5), (0.1, 0.5), (0.1, 0.7), (0.2, 0.7), (0.3, 0.8))


def run(p_enter: float, p_stay: float, shared: bool, duration: float, seed: int) -> str:
    scenario = load_scenario(SCENARIO)
    ids = scenario.robot_ids
    n = len(ids)
    rng = np.random.default_rng(seed)
    q = np.stack([np.array(r.initial_pose, dtype=float) for r in scenario.robots], axis=1)
    held = None
    missing = np.zeros(n, dtype=bool)
    misses = 0
    steps = round(duration * 1e9 / scenario.period_ns)
    for k in range(steps):
        t = step_time(k, scenario.period_ns)
        ref = scenario.virtual_centre.reference(t)
        desired = [desired_state(ref, *r.offset.evaluate(t)) for r in scenario.robots]
        own = [tracking_error(q[:, c], desired[c], False) for c in range(n)]
        errors = {i: own[c][0] for c, i in enumerate(ids)}
        if max(float(np.max(np.abs(e))) for e in errors.values()) > 1e3:
            return f'diverged at t = {t:.2f} s, misses {100 * misses / max(n * k, 1):.0f} %'
        u = np.zeros((2, n))
        for c, i in enumerate(ids):
            gains = scenario.robots[c].gains
            m = mu(errors[i], errors, gains, scenario.couplings(i))
            u[:, c] = control(q[:, c], desired[c], own[c][1], m, gains)
        draw = rng.random(1 if shared else n) * np.ones(n)
        missing = np.where(missing, draw < p_stay, draw < p_enter)
        held = u if held is None else np.where(missing, held, u)
        misses += int(missing.sum())
        q = arc_step(q, held[0], held[1], scenario.period_ns * 1e-9)
    final = max(float(np.linalg.norm(e)) for e in errors.values())
    return f'final max |e_i| {final:.4f} m, misses {100 * misses / (n * steps):.0f} %'


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=30.0)
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args()
    for p_enter, p_stay in SETTINGS:
        for shared in (True, False):
            result = run(p_enter, p_stay, shared, args.duration, args.seed)
            kind = 'shared' if shared else 'independent'
            print(f'p_enter {p_enter:.2f} p_stay {p_stay:.2f} {kind:11s}: {result}')


if __name__ == '__main__':
    main()
