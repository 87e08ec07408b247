# The seam of the default run (`hil run`): how the real joint deviates from the programmed path along the
# weld, and what the sensor adds. Made into the rosbag2 folder weld_fillets_seam/ beside this file by:
#   hil bag make gateway/motion/programs/weld_fillets.yaml gateway/tracking/data/weld_fillets_seam.yaml \
#       --out gateway/tracking/data/weld_fillets_seam
# s is the path position along the welds (m); seam 2 continues s after seam 1 (see `hil bag make --help`).
# Units: SI (m).
seed: 7
joint: fillet
lateral:
  - {kind: sine, amplitude: 0.004, wavelength: 0.16}        # the plate set at a wavy line: ±4 mm
  - {kind: ramp, start: 0.05, end: 0.20, delta: 0.001}      # a slow drift of 1 mm
  - {kind: step, at: 0.12, delta: 0.0003}                   # a 0.3 mm misalignment at a tack weld
height:
  - {kind: sine, amplitude: 0.0015, wavelength: 0.12}       # ±1.5 mm of plate warp
  - {kind: step, at: 0.30, delta: -0.0002}
sensor:
  noise: {lateral: 5.0e-5, height: 5.0e-5}                  # 0.05 mm
  outliers: {rate: 0.02, amplitude: 0.003}                  # 2 % spatter, up to 3 mm off
  dropouts: {rate: 0.005}                                   # lost profiles (spatter on the window)
  latency: 0.01                                             # 10 ms capture -> frame
  quality: {mean: 0.9, spread: 0.03}
