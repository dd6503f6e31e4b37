"""The numeric bounds of a scenario and of its validation (the file's own are in
:mod:`formation_ctrl.core.scenario.files`)."""

from __future__ import annotations

import math

FORMAT_VERSION = 1
#: Changes whenever the checks change, so a digest from an older validator is not trusted.
VALIDATOR_VERSION = 'formation_ctrl-scenario-3'
#: Default of the scenario key ``min_desired_speed`` [m/s]: the smallest desired speed v_i^d
#: accepted anywhere in the run. The theorems need v^d bounded away from zero; any positive
#: floor satisfies them, so the default only refuses trajectories that (nearly) stop, where
#: the heading is undefined and omega^d = |p' x p''| / |p'|^2 grows without bound. 1 cm/s
#: accepts the slow cases (a 3 cm/s line, a formation spinning in place) and is well below
#: every paper case (0.35-0.44 m/s).
MIN_DESIRED_SPEED = 0.01
#: Eigenvalues with |lambda| below this fraction of the fastest mode count as zero modes.
ZERO_MODE_TOLERANCE = 1e-6
#: Largest turn of the desired heading within one control step [rad] (pi/4, half of what the
#: heading track tolerates).
MAX_TURN_PER_STEP = math.pi / 4
#: Spacing of the heading configurations at which the period bound is evaluated [rad]
#: (see :func:`period_analysis`).
HEADING_STEP = 0.05
#: Around the worst of those configurations the spacing is HEADING_STEP / REFINE.
REFINE = 10
#: Budget of the period bound: at most about MAX_SPECTRUM_WORK / (3N)^3 spectra (at least 64)
#: per pass (about 2 s); a scenario whose headings need more gets a coarser spacing.
MAX_SPECTRUM_WORK = 3e9
#: Most robots (the period bound costs one (3N)^3 eigenvalue problem per heading checkpoint).
MAX_ROBOTS = 250
#: Largest robot id.
MAX_ROBOT_ID = 1_000_000
#: Control rates accepted [Hz] (periods from 1 us to 1000 s).
MIN_CONTROL_RATE = 1e-3
MAX_CONTROL_RATE = 1e6
#: Most robots x control steps (the validation samples each robot at each step, and every
#: robot's heading track keeps one float per step).
MAX_ROBOT_STEPS = 20_000_000
#: Largest gain [1/s].
MAX_GAIN = 1e6
#: Largest actuator limit and bounded-law speed margin [m/s, rad/s, m].
MAX_LIMIT = 1e6
#: Largest |position| and |offset| [m] (initial poses, the VC, offsets, perturbations).
MAX_COORDINATE = 1e6
#: Largest |angle| [rad] (initial headings, theta_vc^d, perturbation turns).
MAX_ANGLE = 1e6
#: Largest |first derivative| [m/s, rad/s] and |second derivative| [m/s^2, rad/s^2] of any
#: trajectory expression.
MAX_DERIVATIVE = 1e6
#: Longest text value (name, description, variant) [characters].
MAX_STRING = 10_000
#: Time steps sampled at once by the validation (bounds its memory).
CHUNK_STEPS = 65_536
#: Most entries of ``changes`` (each changed configuration is validated like a whole scenario).
MAX_CHANGES = 64
