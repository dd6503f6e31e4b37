# Formation changes while running (src/formation_ctrl/formation_ctrl/core/scenario/changes.py,
# docs/beyond-the-paper.md): three Kobuki-class robots on a straight line at 0.3 m/s start in
# a triangle on the path graph 1-2-3; at t = 20 s they switch to a line abreast and the graph
# becomes a ring (edge 1-3 added); at t = 40 s robot 2 tracks more stiffly and the edge 1-2 is
# cut (the graph becomes the path 2-3-1). Every change takes effect at the first control step
# at or after its time, in every controller and in the reference simulator alike, and each
# configuration was checked at load like a whole scenario from its step on.
format_version: 1           # [-] scenario file format
name: formation_change
description: >-
  Three robots, triangle to line abreast at t = 20 s (graph path to ring), stiffer robot 2 and
  edge 1-2 cut at t = 40 s; bounded law, Kobuki-class limits, 20 Hz.
duration: 60.0              # [s]
control_rate: 20.0          # [Hz] period 50 ms
control_law: {type: bounded, a: 0.25}   # [m/s] speed margin: v in v^d +- a
limits: {v_max: 0.7, omega_max: pi}     # [m/s, rad/s] every robot (Kobuki class)
virtual_centre:
  variant: straight line along x at 0.3 m/s
  x: '0.3*t'                # [m]
  y: '0'                    # [m]
  theta: '0'                # [rad]
robots:
  - id: 1
    initial_pose: [-0.6, -0.5, 0.3]               # [m, m, rad]
    gains: {c_xe: 2.0, c_ye: 2.0, c_theta: 0.5}   # k_1 = c_xe = c_ye, c_theta [1/s]
    offset: {x: '-0.3', y: '-0.3/sqrt(3)'}        # l_1^d [m; VC frame]
  - id: 2
    initial_pose: [0.5, -0.6, -0.2]
    gains: {c_xe: 2.0, c_ye: 2.0, c_theta: 0.5}
    offset: {x: '0.3', y: '-0.3/sqrt(3)'}
  - id: 3
    initial_pose: [-0.2, 0.6, 0.0]
    gains: {c_xe: 2.0, c_ye: 2.0, c_theta: 0.5}
    offset: {x: '0', y: '0.6/sqrt(3)'}
edges:                                         # path 1-2-3, k_ij = c_x = c_y [1/s]
  - {between: [1, 2], c_x: 1.0, c_y: 1.0}
  - {between: [2, 3], c_x: 1.0, c_y: 1.0}
changes:
  - time: 20.0                                 # [s] a line abreast, and a ring
    offsets:
      1: {x: '0', y: '-0.8'}                   # [m; VC frame]
      2: {x: '0', y: '0'}
      3: {x: '0', y: '0.8'}
    edges:
      add: [{between: [1, 3], c_x: 1.0, c_y: 1.0}]
  - time: 40.0                                 # [s] robot 2 stiffer, edge 1-2 cut
    gains: {2: {c_xe: 3.0, c_ye: 3.0}}
    edges:
      cut: [[1, 2]]
