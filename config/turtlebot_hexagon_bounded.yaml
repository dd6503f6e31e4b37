# Six TurtleBot3-Burger-class robots in a hexagon, with the bounded law (docs/beyond-the-paper.md).
# Limits of the platform: |v| <= 0.22 m/s, |omega| <= 2.84 rad/s and the differential drive
# (wheel radius 0.033 m, wheel separation 0.160 m, 0.22 / 0.033 = 6.67 rad/s per wheel), so
# |v| + 0.08 m |omega| <= 0.22 m/s. The paper's IV-A circle (radius 3 m at 0.13 rad/s: v^d of
# 0.35-0.44 m/s) is scaled down to radius 1.5 m at 0.05 rad/s: v^d = 0.055-0.095 m/s, under
# half the speed limit, so the law keeps a margin to correct errors. The a-priori bounds of the
# bounded law (loader-checked; robots 5 and 6, the outermost) are |v| <= 0.143 m/s,
# |omega| <= 0.91 rad/s and |v| + 0.08 |omega| <= 0.215 m/s: the wheel limit binds, and fixes
# a = 0.05 m/s. Slow robots correct sideways errors slowly (the lateral mode of the law scales
# with k (v^d)^2 / c_theta), hence k = 4 and a small c_theta = 0.3.
# Twin: turtlebot_hexagon_clipped.yaml (the paper's law with the same gains, clipped).
format_version: 1           # [-] scenario file format
name: turtlebot_hexagon_bounded
description: >-
  Six robots (TurtleBot3 Burger limits incl. wheel speeds) keep a hexagon of side 0.4 m around
  a virtual centre on a circle of radius 1.5 m at 0.05 rad/s, ring communication graph,
  bounded law; robot 1 is pushed by (0.3, -0.2) m at t = 90 s.
duration: 160.0             # [s] slow robots: 1 cm in about a minute, then the push
control_rate: 20.0          # [Hz] period 50 ms
heading_error: unwrapped    # theta_e is a continuous real number
control_law: {type: bounded, a: 0.05}   # [m/s] speed margin a: v in v^d +- a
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
