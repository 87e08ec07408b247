"""Indices of the servo FMU's inputs and outputs in ``ServoFmu.inputs`` / ``ServoFmu.outputs``.

The order is that of the value references (inputs 1000.., outputs 2000..) in modelDescription.xml, where
each variable is documented with its unit; a test keeps the two in step. SI units, motor side unless the
name says link.
"""

# modes (the value of inputs[IN_MODE])
MODE_NO_TORQUE = 0
MODE_POSITION = 1
MODE_VELOCITY = 2
MODE_TORQUE = 3

IN_MODE = 0  # -: control mode, an integer: MODE_NO_TORQUE .. MODE_TORQUE
IN_TARGET_POSITION = 1  # rad: position target, reached at the end of the step (linear interpolation)
IN_TARGET_VELOCITY = 2  # rad/s: velocity target (velocity mode), interpolated the same way
IN_TARGET_TORQUE = 3  # N.m: torque target (torque mode), held over the step
IN_VELOCITY_OFFSET = 4  # rad/s: velocity offset (0x60B1)
IN_TORQUE_OFFSET = 5  # N.m: torque offset (0x60B2)
IN_TORQUE_LIMIT_POSITIVE = 6  # N.m: positive torque limit, a magnitude (0x6072/0x60E0)
IN_TORQUE_LIMIT_NEGATIVE = 7  # N.m: negative torque limit, a magnitude (0x6072/0x60E1)
IN_BRAKE = 8  # -: holding brake, 1 engaged, 0 released
IN_FAULT_RESET = 9  # -: a rising edge clears the following-error fault
IN_LOAD_INERTIA = 10  # kg.m2: link-side load inertia (> 0), from the robot dynamics
IN_LOAD_TORQUE = 11  # N.m: link-side torque the load needs: J_l a_l = shaft_torque - load_torque

OUT_TIME = 0  # s: simulated time: start time + internal steps * dt
OUT_POSITION_ACTUAL = 1  # rad: encoder position, motor side, quantised to whole increments
OUT_VELOCITY_ACTUAL = 2  # rad/s: velocity estimate: difference of encoder positions per internal step, filtered
OUT_TORQUE_ACTUAL = 3  # N.m: motor air-gap torque (current-loop output)
OUT_POSITION_DEMAND = 4  # rad: interpolated position demand at the end of the step
OUT_VELOCITY_DEMAND = 5  # rad/s: velocity reference into the velocity loop at the last internal step
OUT_TORQUE_DEMAND = 6  # N.m: torque command into the current loop after filter and limits, last internal step
OUT_FOLLOWING_ERROR = 7  # rad: position_demand - position_actual at the end of the step
OUT_FOLLOWING_ERROR_FAULT = 8  # -: 1 once the following error has been outside fe_window longer than fe_timeout
OUT_TORQUE_SATURATED = 9  # -: 1 if the torque command was clipped during the step
OUT_VOLTAGE_LIMITED = 10  # -: 1 if the inverter voltage limited the torque during the step
OUT_LINK_POSITION = 11  # rad: true link angle
OUT_LINK_VELOCITY = 12  # rad/s: true link velocity
OUT_SHAFT_TORQUE = 13  # N.m: torque in the gear, link side
OUT_MOTOR_POSITION = 14  # rad: true motor shaft angle
OUT_MOTOR_VELOCITY = 15  # rad/s: true motor shaft velocity
OUT_INDEX_COUNT = 16  # -: number of index marks crossed since the start, in either direction
OUT_INDEX_LATCH_POSITION = 17  # rad: encoder position of the last index mark crossed
OUT_INDEX_LATCH_TIME = 18  # s: time the last index mark was crossed, interpolated inside the internal step
OUT_CURRENT = 19  # A: phase current, A rms, signed: torque_actual / torque_constant
OUT_FRICTION_TORQUE = 20  # N.m: friction torque on the motor (LuGre)
OUT_BRAKE_TORQUE_ACTUAL = 21  # N.m: torque the brake applied to the motor, last internal step

INPUT_NAMES = (
    'mode', 'target_position', 'target_velocity', 'target_torque', 'velocity_offset', 'torque_offset',
    'torque_limit_positive', 'torque_limit_negative', 'brake', 'fault_reset', 'load_inertia', 'load_torque',
)
OUTPUT_NAMES = (
    'time', 'position_actual', 'velocity_actual', 'torque_actual', 'position_demand', 'velocity_demand',
    'torque_demand', 'following_error', 'following_error_fault', 'torque_saturated', 'voltage_limited',
    'link_position', 'link_velocity', 'shaft_torque', 'motor_position', 'motor_velocity', 'index_count',
    'index_latch_position', 'index_latch_time', 'current', 'friction_torque', 'brake_torque_actual',
)
