# Twin of kobuki_coordination_connected_bounded.yaml with the paper's law (13)-(14): same
# gains, rate and limits, the commands saturated into the limits ("the clipped paper law",
# core/limits.py). The setup is explained in kobuki_coordination_connected_bounded.yaml.
format_version: 1           # [-] scenario file format
name: kobuki_coordination_connected_clipped
description: >-
  Section IV-B, connected topology (path 1-2-3), every C_i^e = 0, Kobuki-class limits
  (0.7 m/s, pi rad/s), 20 Hz, the paper's law clipped to the limits.
duration: 60.0              # [s]
control_rate: 20.0          # [Hz] period 50 ms
heading_error: unwrapped    # theta_e continuous (robot 1 starts at pi against a desired ~0)
control_law: paper                      # the paper's law, saturated into the limits
limits: {v_max: 0.7, omega_max: pi}     # [m/s, rad/s] every robot (Kobuki class)
virtual_centre:
  variant: straight line along +x at 0.4 m/s (as printed)
  x: '0.5 + 0.4*t'     # [m]
  y: 0.5               # [m]
  theta: 0             # [rad]
robots:
  - id: 1
    initial_pose: [-4.5, -1.0, 3.141592653589793]   # [m, m, rad] heading pi
    gains: {c_xe: 0.0, c_ye: 0.0, c_theta: 0.5}      # [1/s]
    offset: {x: 0, y: '-0.5 - 0.2*sin(0.25*t)'}      # l_1^d(t) [m; VC frame]
  - id: 2
    initial_pose: [2.62, -4.45, -0.7853981633974483] # [m, m, rad] heading -pi/4
    gains: {c_xe: 0.0, c_ye: 0.0, c_theta: 0.5}
    offset: {x: 0, y: 0}
  - id: 3
    initial_pose: [2.47, 0.98, 1.0471975511965976]   # [m, m, rad] heading pi/3
    gains: {c_xe: 0.0, c_ye: 0.0, c_theta: 0.5}
    offset: {x: 0, y: '0.5 + 0.2*sin(0.25*t)'}
edges:                                         # path 1-2-3, k_ij = c_x = c_y [1/s]
  - {between: [1, 2], c_x: 2.0, c_y: 2.0}
  - {between: [2, 3], c_x: 2.0, c_y: 2.0}
perturbations: []
