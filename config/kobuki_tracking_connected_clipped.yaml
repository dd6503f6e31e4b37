# Twin of kobuki_tracking_connected_bounded.yaml with the paper's law (7)-(8): same gains,
# rate and limits, the commands saturated into the limits ("the clipped paper law",
# core/limits.py). The setup is explained in kobuki_tracking_connected_bounded.yaml.
format_version: 1           # [-] scenario file format
name: kobuki_tracking_connected_clipped
description: >-
  Section IV-A, connected topology (path 1-2-3), Kobuki-class limits (0.7 m/s, pi rad/s),
  50 Hz, the paper's law clipped to the limits; robot 1 is displaced by (1, -0.5) m at t = 45 s.
duration: 90.0              # [s]
control_rate: 50.0          # [Hz] period 20 ms
heading_error: unwrapped    # theta_e is a continuous real number (as in the theory)
control_law: paper                      # the paper's law, saturated into the limits
limits: {v_max: 0.7, omega_max: pi}     # [m/s, rad/s] every robot (Kobuki class)
virtual_centre:
  variant: counter-clockwise (y = 0.5 - 3 cos(th_vc)), tangent direction equals th_vc
  x: '3*sin(0.13*t - pi/2) + 3.5'     # [m]
  y: '0.5 - 3*cos(0.13*t - pi/2)'     # [m]
  theta: '0.13*t - pi/2'              # [rad]
robots:
  - id: 1
    initial_pose: [4.65, -1.28, 0.43]            # [m, m, rad]
    gains: {c_xe: 2.0, c_ye: 2.0, c_theta: 0.5}   # k_1 = c_xe = c_ye, c_theta [1/s]
    offset: {x: '-0.3', y: '-0.3/sqrt(3)'}        # l_1^d [m; virtual-centre frame]
  - id: 2
    initial_pose: [-2.24, -3.73, 0.62]
    gains: {c_xe: 2.0, c_ye: 2.0, c_theta: 0.5}
    offset: {x: '0.3', y: '-0.3/sqrt(3)'}
  - id: 3
    initial_pose: [-2.43, 0.97, 0.52]
    gains: {c_xe: 2.0, c_ye: 2.0, c_theta: 0.5}
    offset: {x: '0', y: '0.6/sqrt(3)'}
edges:                                         # path 1-2-3, k_ij = c_x = c_y [1/s]
  - {between: [1, 2], c_x: 1.5, c_y: 1.5}
  - {between: [2, 3], c_x: 1.5, c_y: 1.5}
perturbations:
  - {time: 45.0, robot: 1, dx: 1.0, dy: -0.5, dtheta: 0.0}   # [s, -, m, m, rad]
