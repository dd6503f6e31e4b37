# Four Kobuki-class robots whose paths all cross at one point: each starts on one arm of a
# cross around the virtual centre and its formation slot is on the opposite arm, so without
# collision avoidance they meet in the middle (closest approach about 2 cm). The safety filter
# (src/formation_ctrl/formation_ctrl/core/safety.py, docs/beyond-the-paper.md) keeps every pair
# at least 0.3 m apart; the robots then pass one after the other and the formation still
# converges. The run without the filter is this file without the safety key
# (tests/closed_loop/test_safety.py).
format_version: 1           # [-] scenario file format
name: crossing_paths
description: >-
  Four robots cross through the centre of a moving cross to the opposite arm; bounded law,
  Kobuki-class limits (0.7 m/s, pi rad/s), 20 Hz, safety filter min_distance 0.3 m.
duration: 60.0              # [s]
control_rate: 20.0          # [Hz] period 50 ms
control_law: {type: bounded, a: 0.25}   # [m/s] speed margin: v in v^d +- a
limits: {v_max: 0.7, omega_max: pi}     # [m/s, rad/s] every robot (Kobuki class)
safety:
  min_distance: 0.3         # [m] between robot positions
  sensing_radius: 3.5       # [m] a robot senses the robots within it (above the 3.34 m at
                            #   which a constraint can bind with these limits and gamma)
  look_ahead: 0.1           # [m] the look-ahead point's distance ahead of the axle
  gamma: 1.0                # [1/s] the barrier's decay rate (gamma * period = 0.05)
virtual_centre:
  variant: straight line along x at 0.3 m/s
  x: '0.3*t'                # [m]
  y: '0'                    # [m]
  theta: '0'                # [rad]
robots:
  - id: 1
    initial_pose: [-1.0, 0.05, 0.0]               # [m, m, rad] the left arm
    gains: {c_xe: 2.0, c_ye: 2.0, c_theta: 0.5}   # k_1 = c_xe = c_ye, c_theta [1/s]
    offset: {x: '1.0', y: '0'}                     # l_1^d [m; VC frame]: the right arm
  - id: 2
    initial_pose: [0.05, 1.0, -1.5]               # the upper arm
    gains: {c_xe: 2.0, c_ye: 2.0, c_theta: 0.5}
    offset: {x: '0', y: '-1.0'}                    # the lower arm
  - id: 3
    initial_pose: [1.0, -0.05, 0.0]               # the right arm
    gains: {c_xe: 2.0, c_ye: 2.0, c_theta: 0.5}
    offset: {x: '-1.0', y: '0'}                    # the left arm
  - id: 4
    initial_pose: [-0.05, -1.0, 1.5]              # the lower arm
    gains: {c_xe: 2.0, c_ye: 2.0, c_theta: 0.5}
    offset: {x: '0', y: '1.0'}                     # the upper arm
edges:                                         # path 1-2-3-4, k_ij = c_x = c_y [1/s]
  - {between: [1, 2], c_x: 1.0, c_y: 1.0}
  - {between: [2, 3], c_x: 1.0, c_y: 1.0}
  - {between: [3, 4], c_x: 1.0, c_y: 1.0}
