# Twin of turtlebot_hexagon_bounded.yaml with the paper's law (7)-(8), same gains and limits:
# "the clipped paper law" (its commands are saturated into the limits, core/limits.py).
# The platform, the scaled trajectory and the gains are explained in turtlebot_hexagon_bounded.yaml.
format_version: 1           # [-] scenario file format
name: turtlebot_hexagon_clipped
description: >-
  Six robots (TurtleBot3 Burger limits incl. wheel speeds) keep a hexagon of side 0.4 m around
  a virtual centre on a circle of radius 1.5 m at 0.05 rad/s, ring communication graph,
  the paper's law clipped to the limits; robot 1 is pushed by (0.3, -0.2) m at t = 90 s.
duration: 160.0             # [s] slow robots: 1 cm in about a minute, then the push
control_rate: 20.0          # [Hz] period 50 ms
heading_error: unwrapped    # theta_e is a continuous real number
control_law: paper                      # the paper's law, saturated into the limits
limits:                                 # every robot (TurtleBot3 Burger class)
  v_max: 0.22                           # [m/s]
  omega_max: 2.84                       # [rad/s]
  wheels: {radius: 0.033, track_width: 0.160, max_speed: 6.67}   # [m, m, rad/s]
virtual_centre:
  variant: counter-clockwise circle of radius 1.5 m around the origin, heading = tangent
  x: '1.5*cos(0.05*t)'                  # [m]
  y: '1.5*sin(0.05*t)'                  # [m]
  theta: '0.05*t + pi/2'                # [rad]
robots:     # offsets: the hexagon's corners 0.4 m from the centre [m; VC frame]
  - id: 1
    initial_pose: [1.35, 0.75, 1.2]                  # [m, m, rad]
    gains: {c_xe: 4.0, c_ye: 4.0, c_theta: 0.3}      # k_1 = c_xe = c_ye, c_theta [1/s]
    offset: {x: '0.4', y: '0'}
  - id: 2
    initial_pose: [0.80, 0.35, 2.0]
    gains: {c_xe: 4.0, c_ye: 4.0, c_theta: 0.3}
    offset: {x: '0.2', y: '0.2*sqrt(3)'}
  - id: 3
    initial_pose: [0.95, -0.45, 1.9]
    gains: {c_xe: 4.0, c_ye: 4.0, c_theta: 0.3}
    offset: {x: '-0.2', y: '0.2*sqrt(3)'}
  - id: 4
    initial_pose: [1.70, -0.70, 1.3]
    gains: {c_xe: 4.0, c_ye: 4.0, c_theta: 0.3}
    offset: {x: '-0.4', y: '0'}
  - id: 5
    initial_pose: [2.15, -0.05, 1.6]
    gains: {c_xe: 4.0, c_ye: 4.0, c_theta: 0.3}
    offset: {x: '-0.2', y: '-0.2*sqrt(3)'}
  - id: 6
    initial_pose: [2.05, 0.55, 1.9]
    gains: {c_xe: 4.0, c_ye: 4.0, c_theta: 0.3}
    offset: {x: '0.2', y: '-0.2*sqrt(3)'}
edges:      # ring 1-2-3-4-5-6-1, k_ij = c_x = c_y [1/s]
  - {between: [1, 2], c_x: 1.0, c_y: 1.0}
  - {between: [2, 3], c_x: 1.0, c_y: 1.0}
  - {between: [3, 4], c_x: 1.0, c_y: 1.0}
  - {between: [4, 5], c_x: 1.0, c_y: 1.0}
  - {between: [5, 6], c_x: 1.0, c_y: 1.0}
  - {between: [6, 1], c_x: 1.0, c_y: 1.0}
perturbations:
  - {time: 90.0, robot: 1, dx: 0.3, dy: -0.2, dtheta: 0.0}   # [s, -, m, m, rad]
