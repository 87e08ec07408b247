# weld6: what the URDF cannot hold. Read and checked (types, signs, cross-consistency) by robots.description.
#
# Units: SI (m, rad, s, kg, N·m, A, V, Ω, H) unless the key says otherwise: *_deg in degrees, *_rpm in
# revolutions per minute, back_emf_v_per_krpm in V (rms, line to line) per 1000 min⁻¹.
#
# Sources. PUBLISHED: joint ranges and maximum speeds (in weld6.urdf) as ROS-Industrial's motoman_ma2010_support
# carries them from the MA2010 data sheet (the data sheet itself was not at hand); from the MA2010 manual the rated
# payload 10 kg, the allowable wrist moments R/B 22 N·m, T 9.8 N·m and wrist inertias R/B 0.65 kg·m²,
# T 0.17 kg·m²; the mass ~280 kg; the OPW lengths. ESTIMATED here (no published figures): acceleration and jerk
# limits, link masses and inertias (URDF), the torch and payload, and the whole drive train below, chosen to be consistent
# with the published figures (speeds reachable below the motor's maximum speed, holding and accelerating torques
# within the peak torque, back-EMF at maximum speed below the DC bus).

name: weld6
description: 6-axis arc-welding robot, Yaskawa MA2010-like (10 kg payload, 2010 mm reach), spherical wrist
urdf: weld6.urdf
base_frame: base_link
flange_frame: flange
joints: [joint_1_s, joint_2_l, joint_3_u, joint_4_r, joint_5_b, joint_6_t]

# OPW geometry (Brandstötter, Angerer, Hofbaur 2014) and the map from the robot's joint angles q to the OPW
# angles θ: θ = sign·q + offset. OPW's zero posture points the whole arm straight up; the robot's zero has the
# forearm horizontal, hence the 90° on J3. The signs follow from the URDF axes (U, R, B, T turn about -y/-x).
opw:
  a1: 0.150
  a2: -0.200
  b: 0.0
  c1: 0.505
  c2: 0.760
  c3: 1.082
  c4: 0.100
  signs: [1, 1, -1, -1, -1, -1]
  offsets_deg: [0, 0, 90, 0, 0, 0]

# Estimated: main axes reach full speed in about 0.4 s, wrist axes in about 0.25 s; jerk ramps of 80 ms.
acceleration_limits: [8.0, 8.0, 10.0, 30.0, 30.0, 45.0]        # rad/s²
jerk_limits: [100.0, 100.0, 125.0, 375.0, 375.0, 560.0]         # rad/s³

# Forearm horizontal, torch pointing down (B = -90°): the usual Yaskawa home, away from every singularity.
home_deg: [0, 0, 0, 0, -90, 0]

# A 22° swan-neck MIG torch (500 A class, water-cooled): 0.25 m straight body along the flange z, then 0.15 m
# bent by 22° about the flange y, stick-out included. TCP z along the wire.
tool:
  name: MIG torch, 22° neck
  xyz: [0.0562, 0.0, 0.3890]        # m, in the flange frame
  rpy_deg: [0.0, 22.0, 0.0]         # roll, pitch, yaw: R = Rz(yaw)·Ry(pitch)·Rx(roll)

# Torch with its mount and collision sensor (2.2 kg) plus the share of the hose package the wrist carries (1.3 kg).
payload:
  mass: 3.5                         # kg
  com: [0.018, 0.0, 0.140]          # m, in the flange frame
  inertia: [0.030, 0.030, 0.004, 0.0, 0.0012, 0.0]   # kg·m² about the COM, flange axes: ixx iyy izz ixy ixz iyz

# Per joint, in the order of `joints`. gear_ratio: motor turns per link turn. Motors: 200 V class AC servo motors
# (3000 min⁻¹ rated, 6000 min⁻¹ max) of the size such a robot carries. torque_constant in N·m per A rms; it must
# agree with the back-EMF constant (Kt = √3·Ke with Ke in V rms line to line per rad/s). phase_resistance and
# phase_inductance line to neutral. Gear stiffness and damping on the link side (damping ~5 % of critical at
# home); friction on the motor side, the reducer's friction reflected to the motor shaft; bristle_* are LuGre
# parameters for the same friction. Encoders: 24-bit absolute (2^24 increments per motor revolution), so every
# range and the maximum motor speed fit INTEGER32 (checked on load).
drives:
  - joint: joint_1_s
    reducer: RV cycloidal, RV-80E class
    gear_ratio: 121
    motor: {rated_torque: 4.90, peak_torque: 14.7, rotor_inertia: 2.0e-4, torque_constant: 0.52,
            phase_resistance: 0.36, phase_inductance: 2.4e-3, back_emf_v_per_krpm: 31.4,
            rated_speed_rpm: 3000, max_speed_rpm: 6000, bus_voltage: 300}
    gear: {stiffness: 6.7e+5, damping: 450}
    friction: {coulomb: 0.30, static: 0.40, stribeck_velocity: 3.0, viscous: 3.0e-4,
               bristle_stiffness: 1500, bristle_damping: 3.7}
    encoder_increments: 16777216
  - joint: joint_2_l
    reducer: RV cycloidal, RV-110E class
    gear_ratio: 153
    motor: {rated_torque: 6.37, peak_torque: 19.1, rotor_inertia: 2.6e-4, torque_constant: 0.53,
            phase_resistance: 0.24, phase_inductance: 1.9e-3, back_emf_v_per_krpm: 32.0,
            rated_speed_rpm: 3000, max_speed_rpm: 6000, bus_voltage: 300}
    gear: {stiffness: 1.0e+6, damping: 970}
    friction: {coulomb: 0.38, static: 0.50, stribeck_velocity: 3.0, viscous: 4.0e-4,
               bristle_stiffness: 1900, bristle_damping: 5.7}
    encoder_increments: 16777216
  - joint: joint_3_u
    reducer: RV cycloidal, RV-40E class
    gear_ratio: 121
    motor: {rated_torque: 3.18, peak_torque: 9.50, rotor_inertia: 1.3e-4, torque_constant: 0.49,
            phase_resistance: 0.65, phase_inductance: 3.6e-3, back_emf_v_per_krpm: 29.6,
            rated_speed_rpm: 3000, max_speed_rpm: 6000, bus_voltage: 300}
    gear: {stiffness: 3.7e+5, damping: 280}
    friction: {coulomb: 0.19, static: 0.25, stribeck_velocity: 3.0, viscous: 2.0e-4,
               bristle_stiffness: 950, bristle_damping: 2.4}
    encoder_increments: 16777216
  - joint: joint_4_r
    reducer: harmonic, CSF-25 class
    gear_ratio: 80
    motor: {rated_torque: 0.637, peak_torque: 2.23, rotor_inertia: 2.0e-5, torque_constant: 0.41,
            phase_resistance: 2.9, phase_inductance: 9.0e-3, back_emf_v_per_krpm: 24.8,
            rated_speed_rpm: 3000, max_speed_rpm: 6000, bus_voltage: 300}
    gear: {stiffness: 3.0e+4, damping: 11}
    friction: {coulomb: 0.05, static: 0.065, stribeck_velocity: 3.0, viscous: 4.0e-5,
               bristle_stiffness: 250, bristle_damping: 0.28}
    encoder_increments: 16777216
  - joint: joint_5_b
    reducer: harmonic, CSF-20 class
    gear_ratio: 80
    motor: {rated_torque: 0.637, peak_torque: 2.23, rotor_inertia: 2.0e-5, torque_constant: 0.41,
            phase_resistance: 2.9, phase_inductance: 9.0e-3, back_emf_v_per_krpm: 24.8,
            rated_speed_rpm: 3000, max_speed_rpm: 6000, bus_voltage: 300}
    gear: {stiffness: 2.5e+4, damping: 8.5}
    friction: {coulomb: 0.05, static: 0.065, stribeck_velocity: 3.0, viscous: 4.0e-5,
               bristle_stiffness: 250, bristle_damping: 0.26}
    encoder_increments: 16777216
  - joint: joint_6_t
    reducer: harmonic, CSF-14 class
    gear_ratio: 50
    motor: {rated_torque: 0.318, peak_torque: 1.11, rotor_inertia: 6.0e-6, torque_constant: 0.36,
            phase_resistance: 5.5, phase_inductance: 1.2e-2, back_emf_v_per_krpm: 21.8,
            rated_speed_rpm: 3000, max_speed_rpm: 6000, bus_voltage: 300}
    gear: {stiffness: 5.0e+3, damping: 0.5}
    friction: {coulomb: 0.03, static: 0.04, stribeck_velocity: 3.0, viscous: 2.0e-5,
               bristle_stiffness: 150, bristle_damping: 0.07}
    encoder_increments: 16777216
