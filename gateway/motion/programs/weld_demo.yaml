# Demo weld program (the default of `hil run`): air move, approach, three fillet seams and a quarter
# arc on a plate at z = 405 mm, crater dwell, retract, home. Shop units: mm, deg, mm/s (see PROGRAM.md).
program: weld_demo
robot: weld6

defaults:
  linear:  {velocity: 250, acceleration: 2000, jerk: 20000}    # mm/s, mm/s², mm/s³
  angular: {velocity: 90, acceleration: 360, jerk: 3600}       # deg/s, deg/s², deg/s³
  joint_speed: 50                                              # % of the robot's joint speed limits (MOVJ)
  on_singularity: refuse

tools:
  torch22: {xyz: [56.2, 0, 389.0], rpy: [0, 22, 0]}            # flange -> TCP, the robot's MIG torch

tool: torch22

instructions:
  - MOVJ: {joints: [0, 0, 0, 0, -90, 0]}                       # home
  - MOVJ: {pose: {xyz: [1100, -150, 500], rpy: [180, -25, 180]}}   # air move above the start
  - MOVL: {pose: {xyz: [1100, -150, 405], rpy: [180, -25, 180]}, speed: 100}   # approach
  - ARC_ON: {current: 180, voltage: 22.5, wire_feed: 8.0}      # A, V, m/min
  - MOVL: {pose: {xyz: [1100, 0, 405], rpy: [180, -25, 180]}, speed: 15, zone: 5}   # seam 1, 150 mm
  - MOVL: {pose: {xyz: [1200, 0, 405], rpy: [180, -25, 180]}, speed: 15}            # seam 2, 100 mm
  - MOVC: {via: [1228.284, 11.716, 405], pose: {xyz: [1240, 40, 405], rpy: [180, -25, 180]}, speed: 12}  # r = 40 mm
  - MOVL: {pose: {xyz: [1240, 140, 405], rpy: [180, -25, 180]}, speed: 15}          # seam 3, 100 mm
  - DWELL: 0.5                                                  # crater fill
  - ARC_OFF
  - MOVL: {pose: {xyz: [1240, 140, 500], rpy: [180, -25, 180]}, speed: 100}   # retract
  - MOVJ: {joints: [0, 0, 0, 0, -90, 0]}                       # home
