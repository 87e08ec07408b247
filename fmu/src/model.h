/* Servo-drive physics for one robot axis: position/velocity/torque control, current loop, voltage limit,
 * two-mass drive train with gear compliance, LuGre friction, holding brake, encoder, index pulse and the
 * following-error monitor. No FMI types here: fmi2_glue.c maps value references onto these tables.
 *
 * SI units throughout; every quantity is on the motor side (motor shaft, rad, N·m) unless its name says
 * "link" (after the gear: link rad, link N·m). Simulated time is an integer tick count times dt. */
#ifndef SERVO_MODEL_H
#define SERVO_MODEL_H

#include <stddef.h>
#include <stdint.h>

/* The model's functions stay inside the FMU's shared library (only the fmi2* symbols are exported);
 * a test harness compiles model.c with -DSERVO_API= to call them directly. */
#ifndef SERVO_API
#if defined(__GNUC__) && !defined(_WIN32)
#define SERVO_API __attribute__((visibility("hidden")))
#else
#define SERVO_API
#endif
#endif

/* X(name, default, tunable), in value-reference order (VR = index). Units and meaning are documented in
 * modelDescription.xml; the defaults describe a ~1 kW servo motor on a 100:1 gear (robot main axis). */
#define SERVO_PARAMETERS(X)                    \
    X(gear_ratio,             100.0,      0)   \
    X(motor_inertia,          1.6e-4,     0)   \
    X(rated_torque,           3.2,        0)   \
    X(peak_torque,            9.6,        0)   \
    X(torque_constant,        0.62,       0)   \
    X(phase_resistance,       1.2,        0)   \
    X(back_emf_constant,      0.358,      0)   \
    X(dc_bus_voltage,         320.0,      1)   \
    X(current_bw,             1000.0,     1)   \
    X(vel_kp,                 0.18,       1)   \
    X(vel_ti,                 0.008,      1)   \
    X(pos_kp,                 125.0,      1)   \
    X(vel_ff_gain,            1.0,        1)   \
    X(torque_ff_gain,         0.0,        1)   \
    X(vel_filter_tc,          2.0e-4,     1)   \
    X(torque_filter_tc,       0.0,        1)   \
    X(gear_stiffness,         2.0e5,      0)   \
    X(gear_damping,           50.0,       0)   \
    X(coulomb,                0.12,       0)   \
    X(static_friction,        0.18,       0)   \
    X(stribeck_velocity,      2.0,        0)   \
    X(viscous,                4.0e-4,     0)   \
    X(lugre_sigma0,           5000.0,     0)   \
    X(lugre_sigma1,           1.0,        0)   \
    X(brake_torque,           4.0,        0)   \
    X(encoder_increments,     1048576.0,  0)   \
    X(index_angle,            0.0,        0)   \
    X(fe_window,              1.0,        1)   \
    X(fe_timeout,             0.02,       1)   \
    X(dt,                     5.0e-5,     0)   \
    X(initial_link_position,  0.0,        0)

/* X(name, start): inputs, VR = 1000 + index. */
#define SERVO_INPUTS(X)                       \
    X(mode,                   0.0)            \
    X(target_position,        0.0)            \
    X(target_velocity,        0.0)            \
    X(target_torque,          0.0)            \
    X(velocity_offset,        0.0)            \
    X(torque_offset,          0.0)            \
    X(torque_limit_positive,  1.0e6)          \
    X(torque_limit_negative,  1.0e6)          \
    X(brake,                  1.0)            \
    X(fault_reset,            0.0)            \
    X(load_inertia,           2.0)            \
    X(load_torque,            0.0)

/* X(name): outputs, VR = 2000 + index. */
#define SERVO_OUTPUTS(X)              \
    X(time)                           \
    X(position_actual)                \
    X(velocity_actual)                \
    X(torque_actual)                  \
    X(position_demand)                \
    X(velocity_demand)                \
    X(torque_demand)                  \
    X(following_error)                \
    X(following_error_fault)          \
    X(torque_saturated)               \
    X(voltage_limited)                \
    X(link_position)                  \
    X(link_velocity)                  \
    X(shaft_torque)                   \
    X(motor_position)                 \
    X(motor_velocity)                 \
    X(index_count)                    \
    X(index_latch_position)           \
    X(index_latch_time)               \
    X(current)                        \
    X(friction_torque)                \
    X(brake_torque_actual)

#define SERVO_VR_PARAMETERS 0u
#define SERVO_VR_INPUTS 1000u
#define SERVO_VR_OUTPUTS 2000u

#define SERVO_ENUM_P(name, def, tun) SERVO_P_##name,
#define SERVO_ENUM_U(name, start) SERVO_U_##name,
#define SERVO_ENUM_Y(name) SERVO_Y_##name,
enum { SERVO_PARAMETERS(SERVO_ENUM_P) SERVO_N_PARAMETERS };
enum { SERVO_INPUTS(SERVO_ENUM_U) SERVO_N_INPUTS };
enum { SERVO_OUTPUTS(SERVO_ENUM_Y) SERVO_N_OUTPUTS };

#define SERVO_FIELD_P(name, def, tun) double name;
#define SERVO_FIELD_U(name, start) double name;
#define SERVO_FIELD_Y(name) double name;
/* Named fields for the equations, one array for the value-reference tables (all members are doubles). */
typedef union { struct { SERVO_PARAMETERS(SERVO_FIELD_P) }; double v[SERVO_N_PARAMETERS]; } ServoParameters;
typedef union { struct { SERVO_INPUTS(SERVO_FIELD_U) }; double v[SERVO_N_INPUTS]; } ServoInputs;
typedef union { struct { SERVO_OUTPUTS(SERVO_FIELD_Y) }; double v[SERVO_N_OUTPUTS]; } ServoOutputs;

typedef enum { SERVO_FIXED_PARAMETER, SERVO_TUNABLE_PARAMETER, SERVO_INPUT, SERVO_OUTPUT } ServoKind;

typedef struct {
    const char *name;
    unsigned int vr;
    int kind; /* ServoKind */
    double start; /* 0 for outputs */
} ServoVariable;

SERVO_API extern const ServoVariable servo_variables[];
SERVO_API extern const int servo_n_variables;

/* LuGre friction, motor side: g(v) = Fc + (Fs - Fc) exp(-(v/vs)^2), dz/dt = v - sigma0 |v| z / g(v),
 * F = sigma0 z + sigma1 dz/dt + viscous v. */
typedef struct {
    double sigma0, sigma1, viscous, coulomb, stiction, stribeck_velocity;
} ServoLugre;

typedef struct { double z, friction; } ServoLugreStep;

/* One step dt of the bristle state at constant velocity v, updated with the exact exponential
 * solution; friction is the torque over that step (dz/dt taken as the step's mean). */
SERVO_API ServoLugreStep servo_lugre_step(const ServoLugre *f, double z, double v, double dt);
/* The steady sliding friction at velocity v (the Stribeck curve plus viscous). */
SERVO_API double servo_lugre_steady(const ServoLugre *f, double v);

/* The exact transition matrix over dt of y'' + a1 y' + a0 y = 0 (state y, y'). */
typedef struct { double m11, m12, m21, m22; } ServoOscillator;
SERVO_API ServoOscillator servo_oscillator(double a0, double a1, double dt);

/* Constant model data derived from the parameters (and the load inertia): built by servo_prepare. */
typedef struct {
    double two_pi_over_counts;  /* encoder resolution, rad per increment */
    double counts_per_rad;
    double index_mark;          /* index_angle in 0 .. 2 pi */
    double index_count_offset;  /* encoder count of the index mark within one revolution */
    double a_current, a_vel_filter, a_torque_filter; /* exp(-dt/tau) of the three first-order lags */
    double flux;                /* peak phase back-EMF per rad/s = sqrt(2/3) * back_emf_constant */
    double v_max;               /* peak phase voltage the inverter can apply, dc_bus_voltage / sqrt(3) */
    double torque_per_volt;     /* torque_constant / (sqrt(2) * phase_resistance) */
    int64_t fe_timeout_ticks;
    ServoLugre lugre;
    /* drive train, rebuilt when the load inertia changes */
    double load_inertia;        /* link side kg m^2 the numbers below were built for (0 = not yet) */
    double j1;                  /* motor inertia seen from the link, motor_inertia * N^2 */
    double jt, mu;              /* total and reduced inertia, link side */
    double w_motor, w_link;     /* J_link / J_total and J1 / J_total: split of the twist */
    ServoOscillator twist;      /* relative motion of motor and link, both free */
    ServoOscillator held;       /* link swinging on the gear against a motor held by the brake */
} ServoDerived;

/* The workspace a step writes. */
typedef struct {
    int64_t ticks;
    double start_time;
    int started;                /* the first step has put the gear in equilibrium with the load */
    double motor_angle, motor_speed;   /* true motor shaft, rad, rad/s */
    double link_angle, link_speed;     /* true link, rad, rad/s */
    double bristle;             /* LuGre z, rad */
    double friction;            /* last friction torque */
    double brake_torque;        /* last brake torque, counted like friction: J_m a = torque - shaft/N - F - B */
    int held;                   /* brake engaged and motor stuck */
    double torque;              /* air-gap torque (current-loop output) */
    double torque_filtered;     /* torque-command filter state */
    double torque_command;      /* limited command into the current loop */
    double integral;            /* velocity PI integral state, rad/s */
    double velocity;            /* filtered velocity estimate */
    double velocity_reference;
    double count;               /* encoder count (integer-valued) */
    int mode;                   /* mode of the previous step */
    double position_start;      /* interpolation start: last step's target (or the actual position) */
    double velocity_start;
    double slope_previous;      /* last step's position interpolation slope, rad/s */
    double fault_reset_previous;
    int64_t fe_ticks;           /* consecutive ticks beyond the window */
    int fault;
    int64_t index_count;
    double index_latch_position, index_latch_time;
} ServoState;

typedef struct {
    ServoParameters p;
    ServoInputs u;
    ServoOutputs y;
    ServoDerived d;
    ServoState s;
    char message[256];          /* why the last call failed */
} ServoModel;

/* Parameters and inputs to their start values. */
SERVO_API void servo_defaults(ServoModel *m);
/* Check the parameters and build the derived data; 0 = fine, else -1 with m->message. State untouched. */
SERVO_API int servo_prepare(ServoModel *m);
/* The initial state: at rest, link at initial_link_position, motor consistent with it. Needs servo_prepare. */
SERVO_API void servo_initialise(ServoModel *m, double start_time);
/* Advance by h = K * dt (K integer); 0 = fine, else -1 with m->message and nothing changed. */
SERVO_API int servo_do_step(ServoModel *m, double h);
/* Look up a variable by value reference: its slot and description, NULL if unknown. */
SERVO_API double *servo_slot(ServoModel *m, unsigned int vr, const ServoVariable **info);

#endif
