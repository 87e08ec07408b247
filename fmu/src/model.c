/* Servo-drive equations (see model.h). One tick of dt, in this order:
 *   controller (from the encoder reading at the tick's start) -> torque-command filter and limits
 *   -> current loop (first-order lag, exact) -> friction (LuGre, exact bristle update) and brake
 *   -> drive train over dt -> encoder, velocity estimate, index pulse, following-error monitor.
 *
 * Drive train: with the motor angle seen from the link (phi = theta_m / N, inertia J1 = J_m N^2) the
 * two-mass system splits into the centre of inertia, a double integrator, and the twist x = phi - theta_l,
 * a damped oscillator x'' + (d/mu) x' + (k/mu) x = f (mu the reduced inertia). With the air-gap, friction,
 * brake and load torques held over the tick both are integrated exactly (the oscillator by its matrix
 * exponential), so a stiff gear costs no stability at any dt. What is not exact is the splitting: friction
 * and brake are evaluated at the tick's start and held, which bounds the bristle stiffness and damping the
 * tick can carry (checked in servo_prepare). Semi-implicit Euler would instead need dt well below the gear's
 * period (a 2e5 N m/rad gear on a light wrist link rings at kHz). */
#include "model.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#define TWO_PI 6.283185307179586476925286766559

#define SERVO_ROW_P(name, def, tun) \
    {#name, SERVO_VR_PARAMETERS + SERVO_P_##name, (tun) ? SERVO_TUNABLE_PARAMETER : SERVO_FIXED_PARAMETER, (def)},
#define SERVO_ROW_U(name, start) {#name, SERVO_VR_INPUTS + SERVO_U_##name, SERVO_INPUT, (start)},
#define SERVO_ROW_Y(name) {#name, SERVO_VR_OUTPUTS + SERVO_Y_##name, SERVO_OUTPUT, 0.0},

const ServoVariable servo_variables[] = {
    SERVO_PARAMETERS(SERVO_ROW_P) SERVO_INPUTS(SERVO_ROW_U) SERVO_OUTPUTS(SERVO_ROW_Y)
};
const int servo_n_variables = (int)(sizeof(servo_variables) / sizeof(servo_variables[0]));

/* The unions rely on the named fields covering the arrays exactly. */
typedef char servo_check_parameters_size[sizeof(ServoParameters) == SERVO_N_PARAMETERS * sizeof(double) ? 1 : -1];
typedef char servo_check_inputs_size[sizeof(ServoInputs) == SERVO_N_INPUTS * sizeof(double) ? 1 : -1];
typedef char servo_check_outputs_size[sizeof(ServoOutputs) == SERVO_N_OUTPUTS * sizeof(double) ? 1 : -1];

static int fail(ServoModel *m, const char *format, ...) {
    va_list args;
    va_start(args, format);
    vsnprintf(m->message, sizeof(m->message), format, args);
    va_end(args);
    return -1;
}

static double sign(double x) { return (x > 0.0) - (x < 0.0); }

double *servo_slot(ServoModel *m, unsigned int vr, const ServoVariable **info) {
    int row;
    double *slot;
    if (vr < SERVO_VR_PARAMETERS + SERVO_N_PARAMETERS) {
        row = (int)(vr - SERVO_VR_PARAMETERS);
        slot = &m->p.v[row];
    } else if (vr >= SERVO_VR_INPUTS && vr < SERVO_VR_INPUTS + SERVO_N_INPUTS) {
        row = SERVO_N_PARAMETERS + (int)(vr - SERVO_VR_INPUTS);
        slot = &m->u.v[vr - SERVO_VR_INPUTS];
    } else if (vr >= SERVO_VR_OUTPUTS && vr < SERVO_VR_OUTPUTS + SERVO_N_OUTPUTS) {
        row = SERVO_N_PARAMETERS + SERVO_N_INPUTS + (int)(vr - SERVO_VR_OUTPUTS);
        slot = &m->y.v[vr - SERVO_VR_OUTPUTS];
    } else {
        return NULL;
    }
    if (info) *info = &servo_variables[row];
    return slot;
}

void servo_defaults(ServoModel *m) {
    int i;
    for (i = 0; i < SERVO_N_PARAMETERS; i++) m->p.v[i] = servo_variables[i].start;
    for (i = 0; i < SERVO_N_INPUTS; i++) m->u.v[i] = servo_variables[SERVO_N_PARAMETERS + i].start;
    memset(&m->y, 0, sizeof(m->y));
    m->message[0] = '\0';
}

/* ---- pure pieces ------------------------------------------------------------------------------------ */

ServoOscillator servo_oscillator(double a0, double a1, double dt) {
    /* A = [[0, 1], [-a0, -a1]] = s I + B with s = -a1/2 and B^2 = q2 I, so
     * exp(A dt) = exp(s dt) (cosh(q dt) I + sinh(q dt)/q B), written to stay finite when overdamped. */
    ServoOscillator o;
    double s = -0.5 * a1, q2 = s * s - a0, x = q2 * dt * dt;
    double ec, es; /* exp(s dt) cosh(q dt), exp(s dt) sinh(q dt) / q */
    if (fabs(x) < 1e-6) {
        double e = exp(s * dt);
        ec = e * (1.0 + x / 2.0 + x * x / 24.0);
        es = e * dt * (1.0 + x / 6.0 + x * x / 120.0);
    } else if (q2 > 0.0) {
        double q = sqrt(q2), e1 = exp((s + q) * dt), e2 = exp((s - q) * dt);
        ec = 0.5 * (e1 + e2);
        es = 0.5 * (e1 - e2) / q;
    } else {
        double q = sqrt(-q2), e = exp(s * dt);
        ec = e * cos(q * dt);
        es = e * sin(q * dt) / q;
    }
    o.m11 = ec - s * es;
    o.m12 = es;
    o.m21 = -a0 * es;
    o.m22 = ec + s * es;
    return o;
}

static double stribeck(const ServoLugre *f, double v) {
    double r = v / f->stribeck_velocity;
    return f->coulomb + (f->stiction - f->coulomb) * exp(-r * r);
}

ServoLugreStep servo_lugre_step(const ServoLugre *f, double z, double v, double dt) {
    /* At constant v, dz/dt = v - r z with r = sigma0 |v| / g(v) is linear: z relaxes exponentially
     * towards v / r. Explicit Euler multiplies the deviation by (1 - r dt) and diverges once r dt > 2
     * (|v| of a few rad/s at 100 us); the exponential is exact for any dt. */
    ServoLugreStep out;
    double g = stribeck(f, v);
    double r, x, phi1, dz;
    if (g <= 0.0) { /* no dry friction at all */
        out.z = 0.0;
        out.friction = f->viscous * v;
        return out;
    }
    r = f->sigma0 * fabs(v) / g;
    x = r * dt;
    phi1 = x < 1e-8 ? 1.0 - 0.5 * x : -expm1(-x) / x; /* (1 - exp(-x)) / x */
    dz = (v - r * z) * dt * phi1;
    out.z = z + dz;
    out.friction = f->sigma0 * out.z + f->sigma1 * dz / dt + f->viscous * v;
    return out;
}

double servo_lugre_steady(const ServoLugre *f, double v) {
    double g = stribeck(f, v);
    return (g > 0.0 ? g * sign(v) : 0.0) + f->viscous * v;
}

/* ---- parameters ------------------------------------------------------------------------------------- */

static void prepare_train(ServoModel *m, double load_inertia) {
    const ServoParameters *p = &m->p;
    ServoDerived *d = &m->d;
    d->load_inertia = load_inertia;
    d->j1 = p->motor_inertia * p->gear_ratio * p->gear_ratio;
    d->jt = d->j1 + load_inertia;
    d->mu = d->j1 * load_inertia / d->jt;
    d->w_motor = d->j1 / d->jt;
    d->w_link = load_inertia / d->jt;
    d->twist = servo_oscillator(p->gear_stiffness / d->mu, p->gear_damping / d->mu, p->dt);
    d->held = servo_oscillator(p->gear_stiffness / load_inertia, p->gear_damping / load_inertia, p->dt);
}

#define CHECK(cond, name, requirement) \
    if (!(cond)) return fail(m, "parameter %s = %.9g: %s", #name, p->name, requirement)

int servo_prepare(ServoModel *m) {
    const ServoParameters *p = &m->p;
    ServoDerived *d = &m->d;
    double e, angle;
    int i;
    for (i = 0; i < SERVO_N_PARAMETERS; i++)
        if (!isfinite(p->v[i]))
            return fail(m, "parameter %s = %g: must be a finite number", servo_variables[i].name, p->v[i]);
    CHECK(p->dt >= 50e-6 * (1 - 1e-12) && p->dt <= 62.5e-6 * (1 + 1e-12), dt, "must lie in 50e-6 .. 62.5e-6 s");
    CHECK(p->gear_ratio > 0, gear_ratio, "must be > 0 (motor turns per link turn)");
    CHECK(p->motor_inertia > 0, motor_inertia, "must be > 0 kg m^2");
    CHECK(p->rated_torque > 0, rated_torque, "must be > 0 N m");
    CHECK(p->peak_torque >= p->rated_torque, peak_torque, "must be >= rated_torque");
    CHECK(p->torque_constant > 0, torque_constant, "must be > 0 N m/A");
    CHECK(p->phase_resistance > 0, phase_resistance, "must be > 0 Ohm");
    CHECK(p->back_emf_constant > 0, back_emf_constant, "must be > 0 V s/rad");
    CHECK(p->dc_bus_voltage > 0, dc_bus_voltage, "must be > 0 V");
    CHECK(p->current_bw > 0, current_bw, "must be > 0 Hz");
    CHECK(p->vel_kp >= 0, vel_kp, "must be >= 0 N m s/rad");
    CHECK(p->vel_ti >= 0, vel_ti, "must be >= 0 s (0 = no integral)");
    CHECK(p->pos_kp >= 0, pos_kp, "must be >= 0 1/s");
    CHECK(p->vel_filter_tc >= 0, vel_filter_tc, "must be >= 0 s (0 = no filter)");
    CHECK(p->torque_filter_tc >= 0, torque_filter_tc, "must be >= 0 s (0 = no filter)");
    CHECK(p->gear_stiffness > 0, gear_stiffness, "must be > 0 N m/rad");
    CHECK(p->gear_damping >= 0, gear_damping, "must be >= 0 N m s/rad");
    CHECK(p->coulomb >= 0, coulomb, "must be >= 0 N m");
    CHECK(p->static_friction >= p->coulomb, static_friction, "must be >= coulomb");
    CHECK(p->stribeck_velocity > 0, stribeck_velocity, "must be > 0 rad/s");
    CHECK(p->viscous >= 0, viscous, "must be >= 0 N m s/rad");
    CHECK(p->lugre_sigma0 > 0, lugre_sigma0, "must be > 0 N m/rad");
    CHECK(p->lugre_sigma1 >= 0, lugre_sigma1, "must be >= 0 N m s/rad");
    {
        /* The friction torque is held over a tick, so the bristle spring and damper act on the motor
         * explicitly: (w dt)^2 + 2 c dt < 4 is the stability bound of that coupling; keep a margin. */
        double w2 = p->lugre_sigma0 / p->motor_inertia * p->dt * p->dt;
        double c = p->lugre_sigma1 / p->motor_inertia * p->dt;
        if (w2 + 2.0 * c > 3.0)
            return fail(m, "parameters lugre_sigma0 = %g, lugre_sigma1 = %g: too stiff for motor_inertia = %g "
                        "at dt = %g s (sigma0 dt^2/J + 2 sigma1 dt/J = %.3g must stay below 3)",
                        p->lugre_sigma0, p->lugre_sigma1, p->motor_inertia, p->dt, w2 + 2.0 * c);
    }
    CHECK(p->brake_torque >= 0, brake_torque, "must be >= 0 N m");
    CHECK(p->encoder_increments >= 4 && p->encoder_increments <= 2147483648.0 &&
              p->encoder_increments == floor(p->encoder_increments),
          encoder_increments, "must be a whole number in 4 .. 2^31");
    CHECK(p->fe_window >= 0, fe_window, "must be >= 0 rad (0 = monitor off)");
    CHECK(p->fe_timeout >= 0 && p->fe_timeout < 1e6, fe_timeout, "must lie in 0 .. 1e6 s");

    e = p->encoder_increments;
    d->two_pi_over_counts = TWO_PI / e;
    d->counts_per_rad = e / TWO_PI;
    angle = fmod(p->index_angle, TWO_PI);
    if (angle < 0) angle += TWO_PI;
    d->index_mark = angle;
    d->index_count_offset = floor(angle * d->counts_per_rad);
    d->a_current = exp(-TWO_PI * p->current_bw * p->dt);
    d->a_vel_filter = p->vel_filter_tc > 0 ? exp(-p->dt / p->vel_filter_tc) : 0.0;
    d->a_torque_filter = p->torque_filter_tc > 0 ? exp(-p->dt / p->torque_filter_tc) : 0.0;
    d->flux = sqrt(2.0 / 3.0) * p->back_emf_constant;
    d->v_max = p->dc_bus_voltage / sqrt(3.0);
    d->torque_per_volt = p->torque_constant / (sqrt(2.0) * p->phase_resistance);
    d->fe_timeout_ticks = (int64_t)llround(p->fe_timeout / p->dt);
    d->lugre.sigma0 = p->lugre_sigma0;
    d->lugre.sigma1 = p->lugre_sigma1;
    d->lugre.viscous = p->viscous;
    d->lugre.coulomb = p->coulomb;
    d->lugre.stiction = p->static_friction;
    d->lugre.stribeck_velocity = p->stribeck_velocity;
    d->load_inertia = 0.0;
    if (isfinite(m->u.load_inertia) && m->u.load_inertia > 0) prepare_train(m, m->u.load_inertia);
    return 0;
}

/* ---- state and outputs ------------------------------------------------------------------------------ */

static double encoder_count(const ServoModel *m, double angle) { return floor(angle * m->d.counts_per_rad); }

static void write_outputs(ServoModel *m, double demand, double error, int saturated, int voltage_limited) {
    const ServoParameters *p = &m->p;
    const ServoState *s = &m->s;
    ServoOutputs *y = &m->y;
    double twist = s->motor_angle / p->gear_ratio - s->link_angle;
    double twist_rate = s->motor_speed / p->gear_ratio - s->link_speed;
    y->time = s->start_time + (double)s->ticks * p->dt;
    y->position_actual = s->count * m->d.two_pi_over_counts;
    y->velocity_actual = s->velocity;
    y->torque_actual = s->torque;
    y->position_demand = demand;
    y->velocity_demand = s->velocity_reference;
    y->torque_demand = s->torque_command;
    y->following_error = error;
    y->following_error_fault = s->fault;
    y->torque_saturated = saturated;
    y->voltage_limited = voltage_limited;
    y->link_position = s->link_angle;
    y->link_velocity = s->link_speed;
    y->shaft_torque = p->gear_stiffness * twist + p->gear_damping * twist_rate;
    y->motor_position = s->motor_angle;
    y->motor_velocity = s->motor_speed;
    y->index_count = (double)s->index_count;
    y->index_latch_position = s->index_latch_position;
    y->index_latch_time = s->index_latch_time;
    y->current = s->torque / p->torque_constant;
    y->friction_torque = s->friction;
    y->brake_torque_actual = s->brake_torque;
}

void servo_initialise(ServoModel *m, double start_time) {
    ServoState *s = &m->s;
    memset(s, 0, sizeof(*s));
    s->start_time = start_time;
    s->link_angle = m->p.initial_link_position;
    s->motor_angle = m->p.gear_ratio * s->link_angle;
    s->count = encoder_count(m, s->motor_angle);
    s->held = 1; /* at rest: an engaged brake holds from the start */
    s->position_start = s->count * m->d.two_pi_over_counts;
    s->fault_reset_previous = m->u.fault_reset;
    write_outputs(m, s->position_start, 0.0, 0, 0);
}

/* ---- one step ----------------------------------------------------------------------------------------- */

typedef struct {
    int mode;
    double p0, p1, slope;  /* position interpolation over the step, rad and rad/s */
    double v0, v1;         /* velocity interpolation */
    double accel;          /* reference acceleration for the torque feed-forward, rad/s^2 */
    double inertia;        /* motor-side total inertia J_m + J_link / N^2 */
} StepReference;

typedef struct { int saturated, voltage_limited; } StepFlags;

/* Drive train over one tick with the net motor torque (air gap + friction + brake) held constant. */
static void propagate_free(ServoModel *m, double motor_torque, double load_torque) {
    const ServoParameters *p = &m->p;
    const ServoDerived *d = &m->d;
    ServoState *s = &m->s;
    double n = p->gear_ratio, dt = p->dt;
    double u1 = n * motor_torque; /* on the motor, seen from the link */
    double phi = s->motor_angle / n, dphi = s->motor_speed / n;
    /* centre of inertia: a free double integrator */
    double c = d->w_motor * phi + d->w_link * s->link_angle;
    double dc = d->w_motor * dphi + d->w_link * s->link_speed;
    double a = (u1 - load_torque) / d->jt;
    /* twist: a damped oscillator forced by a constant */
    double x = phi - s->link_angle, dx = dphi - s->link_speed;
    double x_eq = (u1 / d->j1 + load_torque / d->load_inertia) * d->mu / p->gear_stiffness;
    double y = x - x_eq;
    c += dc * dt + 0.5 * a * dt * dt;
    dc += a * dt;
    x = x_eq + d->twist.m11 * y + d->twist.m12 * dx;
    dx = d->twist.m21 * y + d->twist.m22 * dx;
    s->motor_angle = n * (c + d->w_link * x);
    s->motor_speed = n * (dc + d->w_link * dx);
    s->link_angle = c - d->w_motor * x;
    s->link_speed = dc - d->w_motor * dx;
}

/* The motor held by the brake: the link swings on the gear spring. */
static void propagate_held(ServoModel *m, double load_torque) {
    const ServoParameters *p = &m->p;
    ServoState *s = &m->s;
    double phi = s->motor_angle / p->gear_ratio;
    double x = phi - s->link_angle, dx = -s->link_speed;
    double x_eq = load_torque / p->gear_stiffness;
    double y = x - x_eq;
    x = x_eq + m->d.held.m11 * y + m->d.held.m12 * dx;
    dx = m->d.held.m21 * y + m->d.held.m22 * dx;
    s->motor_speed = 0.0;
    s->link_angle = phi - x;
    s->link_speed = -dx;
}

static void tick(ServoModel *m, const StepReference *r, double w0, double w1, StepFlags *flags) {
    const ServoParameters *p = &m->p;
    const ServoDerived *d = &m->d;
    const ServoInputs *u = &m->u;
    ServoState *s = &m->s;
    const double dt = p->dt, n = p->gear_ratio;
    const int loop = r->mode == 1 || r->mode == 2;
    double position = s->count * d->two_pi_over_counts;
    double command = 0.0, error = 0.0, hi, lo, v_hi, v_lo, friction, shaft, old_angle, count, v_raw;
    int sat_hi = 0, sat_lo = 0;

    /* controller, on the measurement at the tick's start against the demand at that instant */
    s->velocity_reference = 0.0;
    if (r->mode == 1) {
        double demand = r->p0 * (1.0 - w0) + r->p1 * w0;
        s->velocity_reference = p->pos_kp * (demand - position) + p->vel_ff_gain * r->slope + u->velocity_offset;
    } else if (r->mode == 2) {
        s->velocity_reference = r->v0 * (1.0 - w0) + r->v1 * w0 + u->velocity_offset;
    }
    if (loop) {
        error = s->velocity_reference - s->velocity;
        command = p->vel_kp * (error + s->integral) + p->torque_ff_gain * r->inertia * r->accel + u->torque_offset;
    } else if (r->mode == 3) {
        command = u->target_torque + u->torque_offset;
    }
    s->torque_filtered = d->a_torque_filter * s->torque_filtered + (1.0 - d->a_torque_filter) * command;
    command = s->torque_filtered;

    /* limits: the drive's (peak, 0x6072 as given) and the inverter voltage at the estimated speed */
    if (r->mode == 0) {
        command = 0.0;
        s->torque_filtered = 0.0;
    } else {
        hi = fmin(p->peak_torque, u->torque_limit_positive);
        lo = -fmin(p->peak_torque, u->torque_limit_negative);
        if (command > hi) { command = hi; sat_hi = 1; flags->saturated = 1; }
        if (command < lo) { command = lo; sat_lo = 1; flags->saturated = 1; }
        v_hi = d->torque_per_volt * (d->v_max - d->flux * s->velocity);
        v_lo = d->torque_per_volt * (-d->v_max - d->flux * s->velocity);
        if (command > v_hi) { command = v_hi; sat_hi = 1; flags->voltage_limited = 1; }
        if (command < v_lo) { command = v_lo; sat_lo = 1; flags->voltage_limited = 1; }
    }
    /* anti-windup by clamping: no integration that would push further into a limit */
    if (loop && p->vel_ti > 0 && !(sat_hi && error > 0) && !(sat_lo && error < 0))
        s->integral += error * dt / p->vel_ti;
    s->torque_command = command;

    /* current loop: first-order lag, exact for a command held over the tick; the true speed bounds
     * what the voltage can drive (v_q = R i_q + flux w, |v_q| <= v_max; inductance neglected) */
    s->torque = d->a_current * s->torque + (1.0 - d->a_current) * command;
    if (r->mode != 0) {
        v_hi = d->torque_per_volt * (d->v_max - d->flux * s->motor_speed);
        v_lo = d->torque_per_volt * (-d->v_max - d->flux * s->motor_speed);
        if (s->torque > v_hi) { s->torque = v_hi; flags->voltage_limited = 1; }
        if (s->torque < v_lo) { s->torque = v_lo; flags->voltage_limited = 1; }
    }

    /* friction at the tick's start speed */
    {
        ServoLugreStep f = servo_lugre_step(&d->lugre, s->bristle, s->motor_speed, dt);
        s->bristle = f.z;
        friction = f.friction;
        s->friction = friction;
    }

    /* brake and drive train */
    old_angle = s->motor_angle;
    shaft = p->gear_stiffness * (s->motor_angle / n - s->link_angle) +
            p->gear_damping * (s->motor_speed / n - s->link_speed);
    if (u->brake < 0.5) {
        s->held = 0;
        s->brake_torque = 0.0;
        propagate_free(m, s->torque - friction, u->load_torque);
    } else {
        /* like friction, the brake torque is counted against the motion it opposes (or prevents) */
        if (!s->held && s->motor_speed == 0.0) s->held = 1;
        if (s->held) {
            double net = s->torque - shaft / n - friction; /* what the brake has to hold */
            if (fabs(net) <= p->brake_torque) {
                s->brake_torque = net;
                propagate_held(m, u->load_torque);
            } else {
                double direction = sign(net);
                s->held = 0;
                s->brake_torque = p->brake_torque * direction;
                propagate_free(m, s->torque - friction - s->brake_torque, u->load_torque);
                if (s->motor_speed * direction <= 0.0) { s->motor_speed = 0.0; s->held = 1; }
            }
        } else {
            double direction = sign(s->motor_speed);
            s->brake_torque = p->brake_torque * direction;
            propagate_free(m, s->torque - friction - s->brake_torque, u->load_torque);
            /* the brake grips once the slip reverses within the tick (its momentum is lost there) */
            if (s->motor_speed * direction <= 0.0) { s->motor_speed = 0.0; s->held = 1; }
        }
    }

    /* encoder and velocity estimate */
    count = encoder_count(m, s->motor_angle);
    v_raw = (count - s->count) * d->two_pi_over_counts / dt;
    s->count = count;
    s->velocity = d->a_vel_filter * s->velocity + (1.0 - d->a_vel_filter) * v_raw;

    /* index marks at index_angle + 2 pi k on the true shaft angle */
    {
        double k0 = floor((old_angle - d->index_mark) / TWO_PI);
        double k1 = floor((s->motor_angle - d->index_mark) / TWO_PI);
        if (k1 != k0) {
            double k = k1 > k0 ? k1 : k1 + 1.0; /* the last mark passed */
            double mark = d->index_mark + TWO_PI * k;
            s->index_count += (int64_t)fabs(k1 - k0);
            s->index_latch_position = (d->index_count_offset + k * p->encoder_increments) * d->two_pi_over_counts;
            s->index_latch_time =
                s->start_time + ((double)s->ticks + (mark - old_angle) / (s->motor_angle - old_angle)) * dt;
        }
    }
    s->ticks += 1;

    /* following error against the demand at the tick's end, counted in ticks */
    if (r->mode == 1 && p->fe_window > 0) {
        double demand = r->p0 * (1.0 - w1) + r->p1 * w1;
        if (fabs(demand - s->count * d->two_pi_over_counts) > p->fe_window) {
            if (++s->fe_ticks > d->fe_timeout_ticks) s->fault = 1;
        } else {
            s->fe_ticks = 0;
        }
    } else {
        s->fe_ticks = 0;
    }
}

int servo_do_step(ServoModel *m, double h) {
    const ServoParameters *p = &m->p;
    const ServoInputs *u = &m->u;
    ServoState *s = &m->s;
    StepReference r;
    StepFlags flags = {0, 0};
    double ratio, position, end;
    int64_t k, i;
    int mode, was_loop;

    if (!(h > 0) || !isfinite(h)) return fail(m, "communication step %g s: must be a positive number", h);
    ratio = h / p->dt;
    k = (int64_t)llround(ratio);
    if (k < 1 || fabs((double)k * p->dt - h) > 1e-9 * h)
        return fail(m, "communication step %.9g s: must be a whole number of internal steps dt = %.9g s", h, p->dt);
    for (i = 0; i < SERVO_N_INPUTS; i++)
        if (!isfinite(u->v[i]))
            return fail(m, "input %s = %g: must be a finite number", servo_variables[SERVO_N_PARAMETERS + i].name, u->v[i]);
    if (u->mode != floor(u->mode) || u->mode < 0 || u->mode > 3)
        return fail(m, "input mode = %g: must be 0 (no torque), 1 (position), 2 (velocity) or 3 (torque)", u->mode);
    if (!(u->load_inertia > 0))
        return fail(m, "input load_inertia = %g: must be > 0 kg m^2 (link side)", u->load_inertia);
    if (u->torque_limit_positive < 0)
        return fail(m, "input torque_limit_positive = %g: must be >= 0 N m", u->torque_limit_positive);
    if (u->torque_limit_negative < 0)
        return fail(m, "input torque_limit_negative = %g: must be >= 0 N m (a magnitude)", u->torque_limit_negative);

    if (u->load_inertia != m->d.load_inertia) prepare_train(m, u->load_inertia);
    if (!s->started) {
        /* start at rest in equilibrium with the first load: the gear already twisted, link where asked */
        s->motor_angle = p->gear_ratio * (s->link_angle + u->load_torque / p->gear_stiffness);
        s->count = encoder_count(m, s->motor_angle);
        s->position_start = s->count * m->d.two_pi_over_counts;
        s->started = 1;
    }
    if (u->fault_reset >= 0.5 && s->fault_reset_previous < 0.5) {
        s->fault = 0;
        s->fe_ticks = 0;
    }
    s->fault_reset_previous = u->fault_reset;

    mode = (int)u->mode;
    was_loop = s->mode == 1 || s->mode == 2;
    position = s->count * m->d.two_pi_over_counts;
    memset(&r, 0, sizeof(r));
    r.mode = mode;
    r.inertia = p->motor_inertia + u->load_inertia / (p->gear_ratio * p->gear_ratio);
    /* Entering a loop: from torque control, bumpless (the integral carries the present torque); from torque
     * off, the integral starts empty so the torque offset (a master's gravity feed-forward) holds the load
     * the moment the brake opens, as a drive that preloads its holding torque does. */
    if ((mode == 1 || mode == 2) && !was_loop)
        s->integral = s->mode == 3 && p->vel_kp > 0 && p->vel_ti > 0 ? (s->torque - u->torque_offset) / p->vel_kp
                                                                      : 0.0;
    if (mode == 1) {
        r.p0 = s->mode == 1 ? s->position_start : position; /* entering: from where the axis is */
        r.p1 = u->target_position;
        r.slope = (r.p1 - r.p0) / h;
        r.accel = s->mode == 1 ? (r.slope - s->slope_previous) / h : 0.0;
    } else if (mode == 2) {
        r.v0 = s->mode == 2 ? s->velocity_start : s->velocity;
        r.v1 = u->target_velocity;
        r.accel = (r.v1 - r.v0) / h;
    }

    for (i = 1; i <= k; i++) tick(m, &r, (double)(i - 1) / (double)k, (double)i / (double)k, &flags);

    position = s->count * m->d.two_pi_over_counts;
    s->mode = mode;
    s->position_start = mode == 1 ? r.p1 : position;
    s->slope_previous = mode == 1 ? r.slope : 0.0;
    s->velocity_start = mode == 2 ? r.v1 : s->velocity;
    end = mode == 1 ? r.p1 : position;
    write_outputs(m, end, mode == 1 ? end - position : 0.0, flags.saturated, flags.voltage_limited);
    return 0;
}
