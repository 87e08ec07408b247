# Two fillet seams with seam tracking: the default program of `hil run` (with the shipped seam recording
# gateway/tracking/data/weld_fillets_seam, a rosbag2 folder). Each seam has a run-in along it, so the torch's laser sensor
# (40 mm ahead of the wire) has seen the seam's start when the arc goes on, and the torch is turned with the
# travel direction between the seams: a sensor bolted to the torch looks along one direction of the tool.
# Shop units: mm, deg, mm/s (see PROGRAM.md).
program: weld_fillets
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
  - MOVJ: {joints: [0, 0, 0, 0, -90, 0]}                                         # home
  - MOVJ: {pose: {xyz: [1100, -200, 480], rpy: [180, -25, 180]}}                 # above seam 1's run-in
  - MOVL: {pose: {xyz: [1100, -200, 405], rpy: [180, -25, 180]}, speed: 100}     # down to the plate
  - MOVL: {pose: {xyz: [1100, -150, 405], rpy: [180, -25, 180]}, speed: 25}      # run-in along seam 1
  - ARC_ON: {current: 180, voltage: 22.5, wire_feed: 8.0}                        # A, V, m/min
  - MOVL: {pose: {xyz: [1100, 50, 405], rpy: [180, -25, 180]}, speed: 10}        # seam 1, 200 mm along +y
  - DWELL: 0.3                                                                   # crater fill
  - ARC_OFF
  - MOVL: {pose: {xyz: [1100, 50, 480], rpy: [180, -25, 180]}, speed: 100}       # retract
  - MOVJ: {pose: {xyz: [1100, 150, 480], rpy: [180, -25, 90]}}                   # torch turned for seam 2 (+x)
  - MOVL: {pose: {xyz: [1100, 150, 405], rpy: [180, -25, 90]}, speed: 100}
  - MOVL: {pose: {xyz: [1150, 150, 405], rpy: [180, -25, 90]}, speed: 25}        # run-in along seam 2
  - ARC_ON: {current: 170, voltage: 22.0, wire_feed: 7.5}
  - MOVL: {pose: {xyz: [1270, 150, 405], rpy: [180, -25, 90]}, speed: 12}        # seam 2, 120 mm along +x
  - DWELL: 0.3
  - ARC_OFF
  - MOVL: {pose: {xyz: [1270, 150, 480], rpy: [180, -25, 90]}, speed: 100}       # retract
  - MOVJ: {joints: [0, 0, 0, 0, -90, 0]}                                         # home
