<?xml version="1.0" encoding="UTF-8"?>
<!-- The servo-drive FMU: one robot axis (drive control loops, motor, gear, friction, brake, encoder).
     SI units; motor side unless a name says link. Value references: parameters 0.., inputs 1000.., outputs 2000..,
     in the order of the X-macro tables in model.h (a test keeps the two in step). -->
<fmiModelDescription fmiVersion="2.0" modelName="servo_drive" guid="{5e2a3c1f-9b7d-4e61-a0c8-3f4d2b6e9a17}"
  description="CiA-402 servo drive on one robot joint: position/velocity/torque loops, current loop, voltage limit, two-mass gear, LuGre friction, brake, encoder, index pulse, following-error monitor"
  generationTool="hil-gateway" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="servo_drive" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true" canSerializeFMUstate="true" canBeInstantiatedOnlyOncePerProcess="false">
    <SourceFiles>
      <File name="model.c"/>
      <File name="fmi2_glue.c"/>
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
    <Unit name="1/s"><BaseUnit s="-1"/></Unit>
    <Unit name="A"><BaseUnit A="1"/></Unit>
    <Unit name="Hz"><BaseUnit s="-1"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="N.m.s/rad"><BaseUnit kg="1" m="2" s="-1" rad="-1"/></Unit>
    <Unit name="N.m/A"><BaseUnit kg="1" m="2" s="-2" A="-1"/></Unit>
    <Unit name="N.m/rad"><BaseUnit kg="1" m="2" s="-2" rad="-1"/></Unit>
    <Unit name="Ohm"><BaseUnit kg="1" m="2" s="-3" A="-2"/></Unit>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="V.s/rad"><BaseUnit kg="1" m="2" s="-2" A="-1" rad="-1"/></Unit>
    <Unit name="kg.m2"><BaseUnit kg="1" m="2"/></Unit>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="rad/s"><BaseUnit rad="1" s="-1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusError" description="Errors: bad parameters, inputs or calls (always reported)"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="gear_ratio" valueReference="0" causality="parameter" variability="fixed" initial="exact"
      description="Gear ratio N: motor revolutions per link revolution (0x6091)"><Real start="100.0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="motor_inertia" valueReference="1" causality="parameter" variability="fixed" initial="exact"
      description="Motor-side inertia J_m: rotor, brake and gear input"><Real start="0.00016" unit="kg.m2"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="rated_torque" valueReference="2" causality="parameter" variability="fixed" initial="exact"
      description="Motor rated torque (0x6076), the base of the per-mille torque units at the wire; the equations do not use it (no thermal model)"><Real start="3.2" unit="N.m"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="peak_torque" valueReference="3" causality="parameter" variability="fixed" initial="exact"
      description="Peak motor torque the drive can command"><Real start="9.6" unit="N.m"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="torque_constant" valueReference="4" causality="parameter" variability="fixed" initial="exact"
      description="Torque constant k_T per A rms of phase current: current = torque / k_T, and the peak q-axis current sqrt(2) torque / k_T sets the resistive voltage drop"><Real start="0.62" unit="N.m/A"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="phase_resistance" valueReference="5" causality="parameter" variability="fixed" initial="exact"
      description="Winding resistance per phase (line to neutral), half the terminal-to-terminal value of most datasheets"><Real start="1.2" unit="Ohm"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="back_emf_constant" valueReference="6" causality="parameter" variability="fixed" initial="exact"
      description="Back-EMF constant k_E in V rms line-to-line per rad/s of motor speed (datasheet V per 1000 1/min times 60/(2 pi 1000)); peak phase back-EMF = sqrt(2/3) k_E w; an ideal sinusoidal machine has k_T = sqrt(3) k_E. Mixing in dq-amplitude or phase constants is off by sqrt(3) to 2.1 and saturates the voltage"><Real start="0.358" unit="V.s/rad"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="dc_bus_voltage" valueReference="7" causality="parameter" variability="tunable" initial="exact"
      description="DC bus voltage; the inverter applies at most V_dc/sqrt(3) peak phase voltage (space-vector modulation); no-load speed = V_dc/(sqrt(2) k_E)"><Real start="320.0" unit="V"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="current_bw" valueReference="8" causality="parameter" variability="tunable" initial="exact"
      description="Bandwidth f_c of the closed current (torque) loop, modelled as a first-order lag with tau = 1/(2 pi f_c)"><Real start="1000.0" unit="Hz"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="vel_kp" valueReference="9" causality="parameter" variability="tunable" initial="exact"
      description="Velocity-loop proportional gain: torque per rad/s of velocity error (2 pi f_v J for a crossover f_v on inertia J)"><Real start="0.18" unit="N.m.s/rad"/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="vel_ti" valueReference="10" causality="parameter" variability="tunable" initial="exact"
      description="Velocity-loop integral time; 0 = no integral action"><Real start="0.008" unit="s"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="pos_kp" valueReference="11" causality="parameter" variability="tunable" initial="exact"
      description="Position-loop gain: velocity reference per rad of position error"><Real start="125.0" unit="1/s"/></ScalarVariable>
    <!-- 13 --><ScalarVariable name="vel_ff_gain" valueReference="12" causality="parameter" variability="tunable" initial="exact"
      description="Velocity feed-forward gain on the slope of the interpolated position target"><Real start="1.0"/></ScalarVariable>
    <!-- 14 --><ScalarVariable name="torque_ff_gain" valueReference="13" causality="parameter" variability="tunable" initial="exact"
      description="Torque feed-forward gain on (motor_inertia + load_inertia/N^2) times the reference acceleration"><Real start="0.0"/></ScalarVariable>
    <!-- 15 --><ScalarVariable name="vel_filter_tc" valueReference="14" causality="parameter" variability="tunable" initial="exact"
      description="Time constant of the first-order filter on the velocity estimate from the encoder; 0 = none"><Real start="0.0002" unit="s"/></ScalarVariable>
    <!-- 16 --><ScalarVariable name="torque_filter_tc" valueReference="15" causality="parameter" variability="tunable" initial="exact"
      description="Time constant of the first-order torque-command filter; 0 = none"><Real start="0.0" unit="s"/></ScalarVariable>
    <!-- 17 --><ScalarVariable name="gear_stiffness" valueReference="16" causality="parameter" variability="fixed" initial="exact"
      description="Torsional stiffness k of the gear between motor/N and link, link side"><Real start="200000.0" unit="N.m/rad"/></ScalarVariable>
    <!-- 18 --><ScalarVariable name="gear_damping" valueReference="17" causality="parameter" variability="fixed" initial="exact"
      description="Torsional damping d of the gear, link side"><Real start="50.0" unit="N.m.s/rad"/></ScalarVariable>
    <!-- 19 --><ScalarVariable name="coulomb" valueReference="18" causality="parameter" variability="fixed" initial="exact"
      description="Coulomb friction F_c on the motor side (gear friction lumped there)"><Real start="0.12" unit="N.m"/></ScalarVariable>
    <!-- 20 --><ScalarVariable name="static_friction" valueReference="19" causality="parameter" variability="fixed" initial="exact"
      description="Static (breakaway) friction F_s on the motor side, at least F_c"><Real start="0.18" unit="N.m"/></ScalarVariable>
    <!-- 21 --><ScalarVariable name="stribeck_velocity" valueReference="20" causality="parameter" variability="fixed" initial="exact"
      description="Stribeck velocity v_s: g(v) = F_c + (F_s - F_c) exp(-(v/v_s)^2)"><Real start="2.0" unit="rad/s"/></ScalarVariable>
    <!-- 22 --><ScalarVariable name="viscous" valueReference="21" causality="parameter" variability="fixed" initial="exact"
      description="Viscous friction coefficient on the motor side"><Real start="0.0004" unit="N.m.s/rad"/></ScalarVariable>
    <!-- 23 --><ScalarVariable name="lugre_sigma0" valueReference="22" causality="parameter" variability="fixed" initial="exact"
      description="LuGre bristle stiffness sigma_0 (pre-sliding displacement F_s/sigma_0)"><Real start="5000.0" unit="N.m/rad"/></ScalarVariable>
    <!-- 24 --><ScalarVariable name="lugre_sigma1" valueReference="23" causality="parameter" variability="fixed" initial="exact"
      description="LuGre bristle damping sigma_1"><Real start="1.0" unit="N.m.s/rad"/></ScalarVariable>
    <!-- 25 --><ScalarVariable name="brake_torque" valueReference="24" causality="parameter" variability="fixed" initial="exact"
      description="Holding-brake torque capacity on the motor shaft"><Real start="4.0" unit="N.m"/></ScalarVariable>
    <!-- 26 --><ScalarVariable name="encoder_increments" valueReference="25" causality="parameter" variability="fixed" initial="exact"
      description="Encoder increments per motor revolution (0x608F), a whole number"><Real start="1048576.0"/></ScalarVariable>
    <!-- 27 --><ScalarVariable name="index_angle" valueReference="26" causality="parameter" variability="fixed" initial="exact"
      description="Motor shaft angle of the index mark (one per revolution)"><Real start="0.0" unit="rad"/></ScalarVariable>
    <!-- 28 --><ScalarVariable name="fe_window" valueReference="27" causality="parameter" variability="tunable" initial="exact"
      description="Following-error window on the motor position (0x6065); 0 switches the monitor off"><Real start="1.0" unit="rad"/></ScalarVariable>
    <!-- 29 --><ScalarVariable name="fe_timeout" valueReference="28" causality="parameter" variability="tunable" initial="exact"
      description="Following-error time-out (0x6066): the fault latches once the window has been exceeded for more than round(fe_timeout/dt) consecutive internal steps"><Real start="0.02" unit="s"/></ScalarVariable>
    <!-- 30 --><ScalarVariable name="dt" valueReference="29" causality="parameter" variability="fixed" initial="exact"
      description="Internal step, 50e-6 .. 62.5e-6 s; simulated time is an integer count of it, and a communication step must be a whole number of it"><Real start="5e-05" unit="s"/></ScalarVariable>
    <!-- 31 --><ScalarVariable name="initial_link_position" valueReference="30" causality="parameter" variability="fixed" initial="exact"
      description="Link angle at the start; the motor starts at N times it, plus the gear twist of the first load torque"><Real start="0.0" unit="rad"/></ScalarVariable>
    <!-- 32 --><ScalarVariable name="mode" valueReference="1000" causality="input" variability="discrete"
      description="Control mode, an integer: 0 no torque (brake as the brake input says), 1 position, 2 velocity, 3 torque"><Real start="0.0"/></ScalarVariable>
    <!-- 33 --><ScalarVariable name="target_position" valueReference="1001" causality="input" variability="continuous"
      description="Position target, motor side, reached at the end of the communication step; interpolated linearly from the previous target (from the actual position on entering position mode)"><Real start="0.0" unit="rad"/></ScalarVariable>
    <!-- 34 --><ScalarVariable name="target_velocity" valueReference="1002" causality="input" variability="continuous"
      description="Velocity target (velocity mode), motor side, interpolated linearly like the position target"><Real start="0.0" unit="rad/s"/></ScalarVariable>
    <!-- 35 --><ScalarVariable name="target_torque" valueReference="1003" causality="input" variability="continuous"
      description="Torque target (torque mode), motor side, held over the step"><Real start="0.0" unit="N.m"/></ScalarVariable>
    <!-- 36 --><ScalarVariable name="velocity_offset" valueReference="1004" causality="input" variability="continuous"
      description="Velocity offset added to the velocity reference (0x60B1)"><Real start="0.0" unit="rad/s"/></ScalarVariable>
    <!-- 37 --><ScalarVariable name="torque_offset" valueReference="1005" causality="input" variability="continuous"
      description="Torque offset added to the torque command (0x60B2)"><Real start="0.0" unit="N.m"/></ScalarVariable>
    <!-- 38 --><ScalarVariable name="torque_limit_positive" valueReference="1006" causality="input" variability="continuous"
      description="Positive torque limit, a magnitude (0x6072 / 0x60E0); the drive uses min(peak_torque, this)"><Real start="1000000.0" unit="N.m"/></ScalarVariable>
    <!-- 39 --><ScalarVariable name="torque_limit_negative" valueReference="1007" causality="input" variability="continuous"
      description="Negative torque limit, a magnitude (0x6072 / 0x60E1); the drive uses min(peak_torque, this)"><Real start="1000000.0" unit="N.m"/></ScalarVariable>
    <!-- 40 --><ScalarVariable name="brake" valueReference="1008" causality="input" variability="discrete"
      description="Holding brake: 1 engaged (holds the motor up to brake_torque), 0 released"><Real start="1.0"/></ScalarVariable>
    <!-- 41 --><ScalarVariable name="fault_reset" valueReference="1009" causality="input" variability="discrete"
      description="A rising edge (0 to 1) clears a latched following-error fault"><Real start="0.0"/></ScalarVariable>
    <!-- 42 --><ScalarVariable name="load_inertia" valueReference="1010" causality="input" variability="continuous"
      description="Link-side inertia of the load seen by this joint, from the robot dynamics (&gt; 0)"><Real start="2.0" unit="kg.m2"/></ScalarVariable>
    <!-- 43 --><ScalarVariable name="load_torque" valueReference="1011" causality="input" variability="continuous"
      description="Link-side torque the load needs (gravity, Coriolis, coupling): J_link a_link = shaft_torque - load_torque"><Real start="0.0" unit="N.m"/></ScalarVariable>
    <!-- 44 --><ScalarVariable name="time" valueReference="2000" causality="output" variability="continuous"
      description="Simulated time: start time + internal steps * dt"><Real unit="s"/></ScalarVariable>
    <!-- 45 --><ScalarVariable name="position_actual" valueReference="2001" causality="output" variability="continuous"
      description="Encoder position, motor side, quantised to whole increments"><Real unit="rad"/></ScalarVariable>
    <!-- 46 --><ScalarVariable name="velocity_actual" valueReference="2002" causality="output" variability="continuous"
      description="Velocity estimate: difference of encoder positions per internal step, filtered (vel_filter_tc)"><Real unit="rad/s"/></ScalarVariable>
    <!-- 47 --><ScalarVariable name="torque_actual" valueReference="2003" causality="output" variability="continuous"
      description="Motor air-gap torque (current-loop output)"><Real unit="N.m"/></ScalarVariable>
    <!-- 48 --><ScalarVariable name="position_demand" valueReference="2004" causality="output" variability="continuous"
      description="Interpolated position demand at the end of the step (position mode; otherwise the actual position)"><Real unit="rad"/></ScalarVariable>
    <!-- 49 --><ScalarVariable name="velocity_demand" valueReference="2005" causality="output" variability="continuous"
      description="Velocity reference into the velocity loop at the last internal step (0 outside position and velocity modes)"><Real unit="rad/s"/></ScalarVariable>
    <!-- 50 --><ScalarVariable name="torque_demand" valueReference="2006" causality="output" variability="continuous"
      description="Torque command into the current loop after filter and limits, last internal step"><Real unit="N.m"/></ScalarVariable>
    <!-- 51 --><ScalarVariable name="following_error" valueReference="2007" causality="output" variability="continuous"
      description="position_demand - position_actual at the end of the step (0 outside position mode)"><Real unit="rad"/></ScalarVariable>
    <!-- 52 --><ScalarVariable name="following_error_fault" valueReference="2008" causality="output" variability="discrete"
      description="1 once the following error has been outside fe_window longer than fe_timeout; stays until fault_reset rises"><Real/></ScalarVariable>
    <!-- 53 --><ScalarVariable name="torque_saturated" valueReference="2009" causality="output" variability="discrete"
      description="1 if the torque command was clipped by peak_torque or the torque-limit inputs during the step (the voltage limit sets voltage_limited)"><Real/></ScalarVariable>
    <!-- 54 --><ScalarVariable name="voltage_limited" valueReference="2010" causality="output" variability="discrete"
      description="1 if the inverter voltage (back-EMF at speed) limited the torque during the step"><Real/></ScalarVariable>
    <!-- 55 --><ScalarVariable name="link_position" valueReference="2011" causality="output" variability="continuous"
      description="True link angle"><Real unit="rad"/></ScalarVariable>
    <!-- 56 --><ScalarVariable name="link_velocity" valueReference="2012" causality="output" variability="continuous"
      description="True link velocity"><Real unit="rad/s"/></ScalarVariable>
    <!-- 57 --><ScalarVariable name="shaft_torque" valueReference="2013" causality="output" variability="continuous"
      description="Torque in the gear, link side: k (motor/N - link) + d (rates)"><Real unit="N.m"/></ScalarVariable>
    <!-- 58 --><ScalarVariable name="motor_position" valueReference="2014" causality="output" variability="continuous"
      description="True motor shaft angle"><Real unit="rad"/></ScalarVariable>
    <!-- 59 --><ScalarVariable name="motor_velocity" valueReference="2015" causality="output" variability="continuous"
      description="True motor shaft velocity"><Real unit="rad/s"/></ScalarVariable>
    <!-- 60 --><ScalarVariable name="index_count" valueReference="2016" causality="output" variability="discrete"
      description="Number of index marks crossed since the start, in either direction"><Real/></ScalarVariable>
    <!-- 61 --><ScalarVariable name="index_latch_position" valueReference="2017" causality="output" variability="discrete"
      description="Encoder position of the last index mark crossed"><Real unit="rad"/></ScalarVariable>
    <!-- 62 --><ScalarVariable name="index_latch_time" valueReference="2018" causality="output" variability="discrete"
      description="Time the last index mark was crossed, interpolated inside the internal step"><Real unit="s"/></ScalarVariable>
    <!-- 63 --><ScalarVariable name="current" valueReference="2019" causality="output" variability="continuous"
      description="Phase current, A rms, signed: torque_actual / torque_constant"><Real unit="A"/></ScalarVariable>
    <!-- 64 --><ScalarVariable name="friction_torque" valueReference="2020" causality="output" variability="continuous"
      description="Friction torque F on the motor (LuGre), last internal step; it enters as J_m a = torque_actual - shaft_torque/N - F - brake, so it has the sign of the motion it opposes"><Real unit="N.m"/></ScalarVariable>
    <!-- 65 --><ScalarVariable name="brake_torque_actual" valueReference="2021" causality="output" variability="continuous"
      description="Brake torque B on the motor, last internal step; it enters as J_m a = torque_actual - shaft_torque/N - F - B: like friction it has the sign of the motion it opposes (while holding, of the motion it prevents)"><Real unit="N.m"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="44" dependencies=""/>
      <Unknown index="45" dependencies=""/>
      <Unknown index="46" dependencies=""/>
      <Unknown index="47" dependencies=""/>
      <Unknown index="48" dependencies=""/>
      <Unknown index="49" dependencies=""/>
      <Unknown index="50" dependencies=""/>
      <Unknown index="51" dependencies=""/>
      <Unknown index="52" dependencies=""/>
      <Unknown index="53" dependencies=""/>
      <Unknown index="54" dependencies=""/>
      <Unknown index="55" dependencies=""/>
      <Unknown index="56" dependencies=""/>
      <Unknown index="57" dependencies=""/>
      <Unknown index="58" dependencies=""/>
      <Unknown index="59" dependencies=""/>
      <Unknown index="60" dependencies=""/>
      <Unknown index="61" dependencies=""/>
      <Unknown index="62" dependencies=""/>
      <Unknown index="63" dependencies=""/>
      <Unknown index="64" dependencies=""/>
      <Unknown index="65" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="44"/>
      <Unknown index="45"/>
      <Unknown index="46"/>
      <Unknown index="47"/>
      <Unknown index="48"/>
      <Unknown index="49"/>
      <Unknown index="50"/>
      <Unknown index="51"/>
      <Unknown index="52"/>
      <Unknown index="53"/>
      <Unknown index="54"/>
      <Unknown index="55"/>
      <Unknown index="56"/>
      <Unknown index="57"/>
      <Unknown index="58"/>
      <Unknown index="59"/>
      <Unknown index="60"/>
      <Unknown index="61"/>
      <Unknown index="62"/>
      <Unknown index="63"/>
      <Unknown index="64"/>
      <Unknown index="65"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
