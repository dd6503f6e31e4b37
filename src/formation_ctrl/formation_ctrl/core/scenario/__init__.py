"""Scenario files (YAML, ``format_version: 1``): loading, validation and the sampled-data bound.

A scenario is validated when it is loaded; every problem is a
:class:`~formation_ctrl.core.errors.ScenarioError` whose message names the file, the key path
(for example ``robots[1].gains.c_theta``) and the offending value, shortened by
:func:`~formation_ctrl.core.errors.shorten` (never the whole value). Nothing else escapes: no
traceback, no hang, bounded memory. Checked:

* the file: a regular file (not a device or a pipe) of at most :data:`MAX_FILE_BYTES`, UTF-8;
* the YAML, before anything is built: at most :data:`MAX_YAML_DEPTH` levels of nesting and
  :data:`MAX_YAML_NODES` nodes counted with every alias expanded (an alias bomb is refused in
  time linear in the text), no alias of a node that contains it;
* structure: ``format_version`` (must be 1), unknown or missing keys, types (a bool is not a
  number);
* numbers: finite and within the limits below; gains c_xe, c_ye, c_x, c_y >= 0, c_theta > 0,
  all <= :data:`MAX_GAIN`;
* robots: at most :data:`MAX_ROBOTS`, unique integer ids in [1, :data:`MAX_ROBOT_ID`]; edges:
  known robots, no self-loops, symmetric gains (a pair listed twice, e.g. [1, 2] and [2, 1],
  must carry the same gains; an identical repetition is merged); perturbations: known robots,
  times in [0, duration];
* expressions: whitelist, size, depth and smoothness (see :mod:`formation_ctrl.core.expressions`);
* desired trajectories at every control step t_k of [0, duration] (the times a lockstep
  controller and the sampled reference evaluate): finite values within the limits, the desired
  speed v_i^d away from zero (see :func:`_speed_floor` for the check between steps), and a
  desired heading that turns by less than :data:`MAX_TURN_PER_STEP` per control step (so that
  the :class:`~formation_ctrl.core.trajectory.HeadingTrack` continues it without jumps);
* the control period against the gains: ``period <= max_stable_period(scenario)``
  (see :func:`fastest_mode`, :func:`max_stable_period` and :data:`HEADING_STEP`);
* robot limits (``limits``, fleet-wide, and ``robots[k].limits``, key by key over it; see
  :mod:`formation_ctrl.core.limits`): positive numbers or constant expressions; at every
  control step the desired inputs alone must be feasible (|v^d| <= v_max, |omega^d| <=
  omega_max, |v^d| + (b/2)|omega^d| <= r w_max), whatever the law; the error names the robot,
  the time and the value;
* the control law (``control_law: paper`` or ``{type: bounded, a: ...}``, per-robot
  ``robots[k].gains.a``; :mod:`formation_ctrl.core.laws`): the bounded law needs isotropic gains
  (c_xe = c_ye, c_x = c_y) and a > 0, and its a-priori bounds
  (:func:`~formation_ctrl.core.bounded_law.a_priori_bounds`) must fit inside the robot's
  limits; the error says which bound exceeds which limit by how much;
* the safety filter (``safety``; :mod:`formation_ctrl.core.scenario.safety`): positive
  settings, a sensing radius that covers the barrier, gamma * period <= 1;
* formation changes (``changes``; :mod:`formation_ctrl.core.scenario.changes` and
  :mod:`formation_ctrl.core.scenario.schedule`): each entry's structure, and every configuration
  the changes make checked like a whole scenario from its step to the end of the run (the
  hypotheses' warnings, the trajectories, the limits, the bounded law's bounds, the period).

Gains outside the hypotheses of Theorems 3.1 and 3.2 load, with a warning in
:attr:`Scenario.warnings` that says which hypothesis is lost and what the paper's proof still
guarantees (:func:`hypothesis_warnings`); the loader never prints.

Validated once: :func:`scenario_digest` hashes a file's text; ``load_scenario(path,
trusted_digest=d)`` with the digest of the same text (computed by whoever validated it in full,
e.g. the launcher) still parses and type-checks everything (so a changed file is never
trusted) but skips the per-step trajectory checks and the period bound. Heading tracks are then
built on first use, for the robots that use them.

The package: :mod:`~formation_ctrl.core.scenario.files` (the file and its YAML, the digest),
:mod:`~formation_ctrl.core.scenario.bounds` (numeric bounds),
:mod:`~formation_ctrl.core.scenario.schema` (the keys; :mod:`~formation_ctrl.core.scenario.checker`
builds the messages), :mod:`~formation_ctrl.core.scenario.model` (:class:`Scenario` and its
parts), :mod:`~formation_ctrl.core.scenario.checks` (the per-step trajectory checks),
:mod:`~formation_ctrl.core.scenario.period` (the sampled-data bound),
:mod:`~formation_ctrl.core.scenario.hypotheses`, :mod:`~formation_ctrl.core.scenario.safety`,
:mod:`~formation_ctrl.core.scenario.changes` and :mod:`~formation_ctrl.core.scenario.schedule`.
Everything public is importable from ``formation_ctrl.core.scenario``.
"""

from __future__ import annotations

import hmac
from pathlib import Path

from formation_ctrl.core.scenario.bounds import (
    FORMAT_VERSION,
    HEADING_STEP,
    MAX_ANGLE,
    MAX_CHANGES,
    MAX_CONTROL_RATE,
    MAX_COORDINATE,
    MAX_GAIN,
    MAX_ROBOT_ID,
    MAX_ROBOT_STEPS,
    MAX_ROBOTS,
    MAX_TURN_PER_STEP,
    MIN_CONTROL_RATE,
    MIN_DESIRED_SPEED,
    VALIDATOR_VERSION,
    ZERO_MODE_TOLERANCE,
)
from formation_ctrl.core.scenario.changes import FormationChange, GainUpdate, OffsetUpdate
from formation_ctrl.core.scenario.files import (
    MAX_FILE_BYTES,
    MAX_YAML_DEPTH,
    MAX_YAML_NODES,
    load_yaml,
    read_scenario_text,
    scenario_digest,
)
from formation_ctrl.core.scenario.hypotheses import hypothesis_warnings
from formation_ctrl.core.scenario.model import (
    Edge,
    PeriodAnalysis,
    Perturbation,
    RobotSpec,
    Scenario,
)
from formation_ctrl.core.scenario.period import _check_period as _check_period
from formation_ctrl.core.scenario.period import (
    check_period,
    fastest_mode,
    max_stable_period,
    period_analysis,
)
from formation_ctrl.core.scenario.schedule import (
    AcceptedChange,
    FormationSchedule,
    RobotConfiguration,
    request_change,
    schedule_of,
)
from formation_ctrl.core.scenario.schema import parse_scenario

__all__ = [
    'FORMAT_VERSION',
    'HEADING_STEP',
    'MAX_ANGLE',
    'MAX_CHANGES',
    'MAX_CONTROL_RATE',
    'MAX_COORDINATE',
    'MAX_FILE_BYTES',
    'MAX_GAIN',
    'MAX_ROBOTS',
    'MAX_ROBOT_ID',
    'MAX_ROBOT_STEPS',
    'MAX_TURN_PER_STEP',
    'MAX_YAML_DEPTH',
    'MAX_YAML_NODES',
    'MIN_CONTROL_RATE',
    'MIN_DESIRED_SPEED',
    'VALIDATOR_VERSION',
    'ZERO_MODE_TOLERANCE',
    'AcceptedChange',
    'Edge',
    'FormationChange',
    'FormationSchedule',
    'GainUpdate',
    'OffsetUpdate',
    'PeriodAnalysis',
    'Perturbation',
    'RobotConfiguration',
    'RobotSpec',
    'Scenario',
    'check_period',
    'fastest_mode',
    'hypothesis_warnings',
    'load_scenario',
    'max_stable_period',
    'parse_scenario',
    'period_analysis',
    'read_scenario_text',
    'request_change',
    'scenario_digest',
    'schedule_of',
]


def load_scenario(
    path: str | Path, *, check_period: bool = True, trusted_digest: str | None = None
) -> Scenario:
    """Read, parse and validate a scenario YAML file (the safe YAML loader).

    ``check_period=False`` skips only the control-period check (for experiments that want to
    run with a too-long period on purpose). ``trusted_digest``: if it equals
    :func:`scenario_digest` of the file's text, the per-step trajectory checks and the period
    check are skipped (everything is still parsed and type-checked); any other value means a
    full validation.
    """
    source = str(path)
    text = read_scenario_text(path)
    data = load_yaml(text, source)
    digest = scenario_digest(text)
    trusted = trusted_digest is not None and hmac.compare_digest(str(trusted_digest), digest)
    return parse_scenario(
        data, source, text=text, check_period=check_period, trusted=trusted, digest=digest
    )
