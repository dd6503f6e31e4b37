"""The pure core must be importable without ROS."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PURE_MODULES = (
    'formation_ctrl',
    'formation_ctrl.errors',
    'formation_ctrl.expressions',
    'formation_ctrl.trajectory',
    'formation_ctrl.control_law',
    'formation_ctrl.scenario',
    'formation_ctrl.reference',
    'formation_ctrl.reference_cli',
    'formation_ctrl.controller_core',
    'unicycle_sim',
    'unicycle_sim.kinematics',
    'unicycle_sim.fleet',
    'unicycle_sim.errors',
    'unicycle_sim.collisions',
    'formation_ctrl.bag_errors',
    'formation_ctrl.bag_io',
    'formation_ctrl.bag_tool',
    'formation_ctrl.run_data',
    'formation_ctrl.metrics',
    'formation_ctrl.plotting',
    'formation_ctrl.plot_cli',
    'formation_ctrl.reproduce_paper',
)


def test_importing_the_pure_modules_never_loads_rclpy() -> None:
    code = (
        f'import {", ".join(PURE_MODULES)}; import sys; '
        'assert "rclpy" not in sys.modules, "rclpy was loaded"'
    )
    paths = [str(ROOT / 'src' / 'formation_ctrl'), str(ROOT / 'src' / 'unicycle_sim')]
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([*paths, env.get('PYTHONPATH', '')])
    done = subprocess.run(
        [sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
