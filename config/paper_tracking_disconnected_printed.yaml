# Section IV-A of Sadowska et al., "Distributed Formation Control of Unicycle Robots", with the
# virtual centre exactly as printed: x = 3 sin(th) + 3.5, y = 3 cos(th) + 0.5, th = 0.13 t - pi/2.
# Tracking (Theorem 3.1), disconnected communication topology: every coupling gain zero,
# written as no edges at all (the law is identical, and no robot needs its neighbours' errors).
# This centre runs clockwise around (3.5, 0.5) (its tangent direction is pi/2 - 0.13 t, not th),
# so the formation frame turns left at 0.13 rad/s while the path turns right: the triangle
# rotates relative to its path at 0.26 rad/s and at t = 0 every robot's desired velocity points
# backwards in the centre's frame. The desired heading is the angle of the desired velocity
# continued along time (docs/paper.md), so this case is as valid as the counter-clockwise
# variant of paper_tracking_disconnected.yaml. At t = 0 the desired heading is taken on the branch
# nearest th_vc(0) (as for every scenario), so robot 1 starts with th_e = -5.04 rad unwrapped
# (robots 2 and 3: +0.85, +1.05 rad); heading_error: wrapped would turn it the short way.
# Typo fixed as in docs/paper.md (appendix):
# l_2^d = (0.3, -0.3/sqrt(3)) (equilateral triangle of side 0.6 m, centroid at the origin).
format_version: 1           # [-] scenario file format
name: paper_tracking_disconnected_printed
description: >-
  Section IV-A as printed (clockwise virtual centre, formation frame turning the other way),
  disconnected topology (no coupling); robot 1 is displaced by (1, -0.5) m at t = 25 s and
  robots 2 and 3 do not react.
duration: 60.0              # [s] convergence plus recovery from the perturbation at 25 s
control_rate: 200.0         # [Hz] period 5 ms (same rate as the connected case)
heading_error: unwrapped    # theta_e is a continuous real number (as in the theory)
virtual_centre:
  variant: as printed (y = 3 cos(th_vc) + 0.5, clockwise; th_vc is not the path's tangent)
  x: '3*sin(0.13*t - pi/2) + 3.5'     # [m]
  y: '3*cos(0.13*t - pi/2) + 0.5'     # [m]
  theta: '0.13*t - pi/2'              # [rad]
robots:
  - id: 1
    initial_pose: [4.65, -1.28, 0.43]            # [m, m, rad]
    gains: {c_xe: 5.0, c_ye: 30.0, c_theta: 0.5}  # [1/s, 1/s, 1/s]
    offset: {x: '-0.3', y: '-0.3/sqrt(3)'}        # l_1^d [m; virtual-centre frame]
  - id: 2
    initial_pose: [-2.24, -3.73, 0.62]           # [m, m, rad]
    gains: {c_xe: 3.0, c_ye: 30.0, c_theta: 0.5}  # [1/s, 1/s, 1/s]
    offset: {x: '0.3', y: '-0.3/sqrt(3)'}         # l_2^d [m; VC frame] (sign typo fixed)
  - id: 3
    initial_pose: [-2.43, 0.97, 0.52]            # [m, m, rad]
    gains: {c_xe: 4.0, c_ye: 29.0, c_theta: 0.5}  # [1/s, 1/s, 1/s]
    offset: {x: '0', y: '0.6/sqrt(3)'}            # l_3^d [m; VC frame]
edges: []   # disconnected: all C_ij = 0
perturbations:
  - {time: 25.0, robot: 1, dx: 1.0, dy: -0.5, dtheta: 0.0}   # [s, -, m, m, rad]
