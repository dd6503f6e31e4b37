# Section IV-B of Sadowska et al., "Distributed Formation Control of Unicycle Robots":
# coordination law (13)-(14) (Theorem 3.2): every C_i^e = 0, connected topology (path 1-2-3).
# Gains read per edge as in docs/paper.md (appendix); c_theta = 0.5 for every robot.
# Time-varying formation: robots 1 and 3 breathe around robot 2 on the VC's y axis.
format_version: 1           # [-] scenario file format
name: paper_coordination_connected
description: >-
  Section IV-B, connected topology (path 1-2-3, C_13 = 0), C_i^e = 0, straight-line virtual
  centre at 0.4 m/s and a time-varying line formation; the robots reach the formation shape
  at a common offset from the desired trajectory.
duration: 40.0              # [s] the coordination errors settle well before
control_rate: 200.0         # [Hz] period 5 ms (10 ms diverges with these gains)
heading_error: unwrapped    # theta_e continuous (robot 1 starts at pi against a desired ~0)
virtual_centre:
  variant: straight line along +x at 0.4 m/s (as printed)
  x: '0.5 + 0.4*t'     # [m]
  y: 0.5               # [m]
  theta: 0             # [rad]
robots:
  - id: 1
    initial_pose: [-4.5, -1.0, 3.141592653589793]   # [m, m, rad] heading pi
    gains: {c_xe: 0.0, c_ye: 0.0, c_theta: 0.5}      # [1/s, 1/s, 1/s]
    offset: {x: 0, y: '-0.5 - 0.2*sin(0.25*t)'}      # l_1^d(t) [m; VC frame]
  - id: 2
    initial_pose: [2.62, -4.45, -0.7853981633974483] # [m, m, rad] heading -pi/4
    gains: {c_xe: 0.0, c_ye: 0.0, c_theta: 0.5}      # [1/s, 1/s, 1/s]
    offset: {x: 0, y: 0}                             # l_2^d [m; VC frame]
  - id: 3
    initial_pose: [2.47, 0.98, 1.0471975511965976]   # [m, m, rad] heading pi/3
    gains: {c_xe: 0.0, c_ye: 0.0, c_theta: 0.5}      # [1/s, 1/s, 1/s]
    offset: {x: 0, y: '0.5 + 0.2*sin(0.25*t)'}       # l_3^d(t) [m; VC frame]
# Path graph 1-2-3; the pair 1-3 has zero gains, so it is not listed (no communication).
edges:
  - {between: [1, 2], c_x: 50.0, c_y: 120.0}   # C_12 = C_21 [1/s, 1/s]
  - {between: [2, 3], c_x: 45.0, c_y: 110.0}   # C_23 = C_32 [1/s, 1/s]
perturbations: []
