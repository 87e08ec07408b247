# A short program for the socketcan tests: a small MOVJ, then a 20 mm MOVL, about 0.8 s simulated
# (the VM runs ~35x slower than the host: keep it short). The robot's own tool (no tools section).
program: socketcan_short
robot: weld6
defaults:
  linear:  {velocity: 250, acceleration: 2000, jerk: 20000}
  angular: {velocity: 90, acceleration: 360, jerk: 3600}
  joint_speed: 50
instructions:
  - MOVJ: {joints: [4, 5, -5, 0, -90, 0]}
  - MOVL: {pose: {xyz: [1173.404, 102.052, 799.370], rpy: [180, -32, -176]}, speed: 100}
