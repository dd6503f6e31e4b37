# Ten robots in a ring formation (radius 1 m) around a virtual centre on a circle of radius
# 6 m; ring communication graph. Not from the paper: a larger case for benchmarks
# (scripts/bench.sh) and for seeing coordination in a bigger group.
format_version: 1           # [-] scenario file format
name: ten_robots_ring
description: >-
  Ten unicycles keep a regular decagon of radius 1 m around a virtual centre that drives a
  circle of radius 6 m at 0.5 m/s; each robot talks to its two ring neighbours.
duration: 40.0              # [s]
control_rate: 200.0         # [Hz] period 5 ms
heading_error: unwrapped    # theta_e is a continuous real number (as in the theory)
virtual_centre:
  variant: counter-clockwise circle, tangent direction equals theta
  x: '6*sin(t/12)'          # [m]
  y: '6 - 6*cos(t/12)'      # [m]
  theta: 't/12'             # [rad]
robots:
  - id: 1
    initial_pose: [1.100, 0.318, 0.276]   # [m, m, rad]
    gains: {c_xe: 2.0, c_ye: 8.0, c_theta: 1.0}     # [1/s, 1/s, 1/s]
    offset: {x: '1.000000', y: '0.000000'}            # l_1^d [m; virtual-centre frame]
  - id: 2
    initial_pose: [0.589, 0.428, 0.374]   # [m, m, rad]
    gains: {c_xe: 2.0, c_ye: 8.0, c_theta: 1.0}     # [1/s, 1/s, 1/s]
    offset: {x: '0.809017', y: '0.587785'}            # l_2^d [m; virtual-centre frame]
  - id: 3
    initial_pose: [-0.087, 1.208, 0.297]   # [m, m, rad]
    gains: {c_xe: 2.0, c_ye: 8.0, c_theta: 1.0}     # [1/s, 1/s, 1/s]
    offset: {x: '0.309017', y: '0.951057'}            # l_3^d [m; virtual-centre frame]
  - id: 4
    initial_pose: [-0.335, 0.793, -0.222]   # [m, m, rad]
    gains: {c_xe: 2.0, c_ye: 8.0, c_theta: 1.0}     # [1/s, 1/s, 1/s]
    offset: {x: '-0.309017', y: '0.951057'}            # l_4^d [m; virtual-centre frame]
  - id: 5
    initial_pose: [-1.005, 0.544, 0.005]   # [m, m, rad]
    gains: {c_xe: 2.0, c_ye: 8.0, c_theta: 1.0}     # [1/s, 1/s, 1/s]
    offset: {x: '-0.809017', y: '0.587785'}            # l_5^d [m; virtual-centre frame]
  - id: 6
    initial_pose: [-0.957, 0.396, 0.293]   # [m, m, rad]
    gains: {c_xe: 2.0, c_ye: 8.0, c_theta: 1.0}     # [1/s, 1/s, 1/s]
    offset: {x: '-1.000000', y: '0.000000'}            # l_6^d [m; virtual-centre frame]
  - id: 7
    initial_pose: [-0.711, -0.197, -0.285]   # [m, m, rad]
    gains: {c_xe: 2.0, c_ye: 8.0, c_theta: 1.0}     # [1/s, 1/s, 1/s]
    offset: {x: '-0.809017', y: '-0.587785'}            # l_7^d [m; virtual-centre frame]
  - id: 8
    initial_pose: [-0.581, -0.861, -0.456]   # [m, m, rad]
    gains: {c_xe: 2.0, c_ye: 8.0, c_theta: 1.0}     # [1/s, 1/s, 1/s]
    offset: {x: '-0.309017', y: '-0.951057'}            # l_8^d [m; virtual-centre frame]
  - id: 9
    initial_pose: [-0.062, -0.939, -0.034]   # [m, m, rad]
    gains: {c_xe: 2.0, c_ye: 8.0, c_theta: 1.0}     # [1/s, 1/s, 1/s]
    offset: {x: '0.309017', y: '-0.951057'}            # l_9^d [m; virtual-centre frame]
  - id: 10
    initial_pose: [1.143, -0.484, 0.014]   # [m, m, rad]
    gains: {c_xe: 2.0, c_ye: 8.0, c_theta: 1.0}     # [1/s, 1/s, 1/s]
    offset: {x: '0.809017', y: '-0.587785'}            # l_10^d [m; virtual-centre frame]
# Ring graph 1-2-...-10-1.
edges:
  - {between: [1, 2], c_x: 4.0, c_y: 10.0}   # [1/s, 1/s]
  - {between: [2, 3], c_x: 4.0, c_y: 10.0}   # [1/s, 1/s]
  - {between: [3, 4], c_x: 4.0, c_y: 10.0}   # [1/s, 1/s]
  - {between: [4, 5], c_x: 4.0, c_y: 10.0}   # [1/s, 1/s]
  - {between: [5, 6], c_x: 4.0, c_y: 10.0}   # [1/s, 1/s]
  - {between: [6, 7], c_x: 4.0, c_y: 10.0}   # [1/s, 1/s]
  - {between: [7, 8], c_x: 4.0, c_y: 10.0}   # [1/s, 1/s]
  - {between: [8, 9], c_x: 4.0, c_y: 10.0}   # [1/s, 1/s]
  - {between: [9, 10], c_x: 4.0, c_y: 10.0}   # [1/s, 1/s]
  - {between: [10, 1], c_x: 4.0, c_y: 10.0}   # [1/s, 1/s]
perturbations:
  - {time: 20.0, robot: 1, dx: 0.5, dy: -0.5, dtheta: 0.0}   # [s, -, m, m, rad]
