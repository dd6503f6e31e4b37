# Section IV-A of Sadowska et al., "Distributed Formation Control of Unicycle Robots":
# tracking and coordination (Theorem 3.1), connected communication topology (path 1-2-3).
# Typos fixed as in docs/paper.md (appendix): l_2^d = (0.3, -0.3/sqrt(3)) (equilateral
# triangle of side 0.6 m, centroid at the origin); gains read per robot and per edge.
# Virtual centre: the counter-clockwise variant y = 0.5 - 3 cos(th), whose tangent direction
# is th_vc = 0.13 t - pi/2 (the printed y = 3 cos(th) + 0.5 runs clockwise).
format_version: 1           # [-] scenario file format
name: paper_tracking_connected
description: >-
  Section IV-A, connected topology (path 1-2-3, C_13 = 0), triangle formation on a circle of
  radius 3 m; robot 1 is displaced by (1, -0.5) m at t = 25 s.
duration: 60.0              # [s] convergence plus recovery from the perturbation at 25 s
control_rate: 200.0         # [Hz] period 5 ms (10 ms diverges with these gains)
heading_error: unwrapped    # theta_e is a continuous real number (as in the theory)
virtual_centre:
  variant: counter-clockwise (y = 0.5 - 3 cos(th_vc)), tangent direction equals th_vc
  x: '3*sin(0.13*t - pi/2) + 3.5'     # [m]
  y: '0.5 - 3*cos(0.13*t - pi/2)'     # [m]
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
# Path graph 1-2-3; the pair 1-3 has zero gains, so it is not listed (no communication).
edges:
  - {between: [1, 2], c_x: 50.0, c_y: 120.0}   # C_12 = C_21 [1/s, 1/s]
  - {between: [2, 3], c_x: 45.0, c_y: 110.0}   # C_23 = C_32 [1/s, 1/s]
perturbations:
  - {time: 25.0, robot: 1, dx: 1.0, dy: -0.5, dtheta: 0.0}   # [s, -, m, m, rad]
