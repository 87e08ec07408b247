/* Generic FMI 2.0 co-simulation functions around model.c. All state lives in the instance (no globals),
 * so any number of instances share one library. Model-exchange entry points exist and return fmi2Error,
 * so importers that look them up still load the FMU. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model.h"

/* Must equal the guid attribute of modelDescription.xml (a test checks it). */
#define SERVO_GUID "{5e2a3c1f-9b7d-4e61-a0c8-3f4d2b6e9a17}"

typedef enum { INSTANTIATED, INITIALISATION, STEPPING, TERMINATED } Phase;

typedef struct {
    ServoModel model;
    fmi2CallbackFunctions callbacks;
    char name[128];
    fmi2Boolean logging_on;
    Phase phase;
    double start_time;
} Instance;

/* The logger is variadic; the text goes in as the format itself with '%' doubled, so a printf-style logger
 * prints it unchanged and a plain callback (ctypes cannot declare variadic ones) receives it whole. */
static void emit(const fmi2CallbackFunctions *cb, const char *name, fmi2Status status, const char *category,
                 const char *text) {
    char escaped[1024];
    size_t i = 0;
    if (!cb || !cb->logger) return;
    for (; *text && i + 2 < sizeof(escaped); text++) {
        if (*text == '%') escaped[i++] = '%';
        escaped[i++] = *text;
    }
    escaped[i] = '\0';
    cb->logger(cb->componentEnvironment, name, status, category, escaped);
}

static void log_message(Instance *c, fmi2Status status, const char *category, const char *format, ...) {
    char text[512];
    va_list args;
    if (!c) return;
    if (status == fmi2OK && !c->logging_on) return; /* errors are always reported */
    va_start(args, format);
    vsnprintf(text, sizeof(text), format, args);
    va_end(args);
    emit(&c->callbacks, c->name, status, category, text);
}

static fmi2Status error(Instance *c, const char *format, ...) {
    char text[512];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof(text), format, args);
    va_end(args);
    log_message(c, fmi2Error, "logStatusError", "%s", text);
    return fmi2Error;
}

static fmi2Status not_supported(fmi2Component c, const char *function) {
    return error((Instance *)c, "%s: not supported by this co-simulation FMU", function);
}

/* ---- general ---------------------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories;
    (void)categories;
    if (!c) return fmi2Error;
    ((Instance *)c)->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance *c;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->logger) return NULL;
    if (fmuType != fmi2CoSimulation) {
        emit(functions, instanceName, fmi2Error, "logStatusError",
             "fmi2Instantiate: this FMU supports co-simulation only");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, SERVO_GUID) != 0) {
        char text[256];
        snprintf(text, sizeof(text), "fmi2Instantiate: GUID %s does not match this binary's %s",
                 fmuGUID ? fmuGUID : "(null)", SERVO_GUID);
        emit(functions, instanceName, fmi2Error, "logStatusError", text);
        return NULL;
    }
    c = functions->allocateMemory ? (Instance *)functions->allocateMemory(1, sizeof(Instance))
                                  : (Instance *)calloc(1, sizeof(Instance));
    if (!c) return NULL;
    memset(c, 0, sizeof(*c));
    c->callbacks = *functions;
    snprintf(c->name, sizeof(c->name), "%s", instanceName ? instanceName : "servo");
    c->logging_on = loggingOn;
    c->phase = INSTANTIATED;
    servo_defaults(&c->model);
    if (servo_prepare(&c->model) != 0) { /* the defaults are valid; this guards edits of model.h */
        log_message(c, fmi2Error, "logStatusError", "fmi2Instantiate: %s", c->model.message);
        if (functions->freeMemory) functions->freeMemory(c); else free(c);
        return NULL;
    }
    servo_initialise(&c->model, 0.0);
    return c;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *i = (Instance *)c;
    if (!i) return;
    if (i->callbacks.freeMemory) i->callbacks.freeMemory(i); else free(i);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *i = (Instance *)c;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!i) return fmi2Error;
    if (i->phase != INSTANTIATED) return error(i, "fmi2SetupExperiment: only allowed right after instantiation");
    if (!isfinite(startTime)) return error(i, "fmi2SetupExperiment: start time %g is not finite", startTime);
    i->start_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *i = (Instance *)c;
    if (!i) return fmi2Error;
    if (i->phase != INSTANTIATED) return error(i, "fmi2EnterInitializationMode: not after instantiation");
    i->phase = INITIALISATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *i = (Instance *)c;
    if (!i) return fmi2Error;
    if (i->phase != INITIALISATION) return error(i, "fmi2ExitInitializationMode: not in initialisation mode");
    if (servo_prepare(&i->model) != 0) return error(i, "%s", i->model.message);
    servo_initialise(&i->model, i->start_time);
    i->phase = STEPPING;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *i = (Instance *)c;
    if (!i) return fmi2Error;
    i->phase = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *i = (Instance *)c;
    if (!i) return fmi2Error;
    servo_defaults(&i->model);
    if (servo_prepare(&i->model) != 0) return error(i, "fmi2Reset: %s", i->model.message);
    servo_initialise(&i->model, 0.0);
    i->start_time = 0.0;
    i->phase = INSTANTIATED;
    return fmi2OK;
}

/* ---- values ------------------------------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Instance *i = (Instance *)c;
    size_t k;
    if (!i) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        double *slot = servo_slot(&i->model, vr[k], NULL);
        if (!slot) return error(i, "fmi2GetReal: unknown value reference %u", vr[k]);
        value[k] = *slot;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Instance *i = (Instance *)c;
    size_t k;
    if (!i) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        const ServoVariable *info;
        double *slot = servo_slot(&i->model, vr[k], &info);
        if (!slot) return error(i, "fmi2SetReal: unknown value reference %u", vr[k]);
        switch (info->kind) {
        case SERVO_INPUT:
            *slot = value[k];
            break;
        case SERVO_OUTPUT:
            return error(i, "fmi2SetReal: %s is an output and cannot be set", info->name);
        case SERVO_FIXED_PARAMETER:
            if (i->phase != INSTANTIATED && i->phase != INITIALISATION)
                return error(i, "fmi2SetReal: parameter %s is fixed: set it before initialisation", info->name);
            *slot = value[k];
            break;
        case SERVO_TUNABLE_PARAMETER:
            if (i->phase == STEPPING) {
                /* a live change: validate at once and keep the old value if it is refused */
                double old = *slot;
                *slot = value[k];
                if (servo_prepare(&i->model) != 0) {
                    char why[256];
                    snprintf(why, sizeof(why), "%s", i->model.message);
                    *slot = old;
                    servo_prepare(&i->model);
                    return error(i, "fmi2SetReal: %s", why);
                }
            } else {
                *slot = value[k];
            }
            break;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi2OK : error((Instance *)c, "fmi2GetInteger: this FMU has no Integer variables");
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi2OK : error((Instance *)c, "fmi2GetBoolean: this FMU has no Boolean variables");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi2OK : error((Instance *)c, "fmi2GetString: this FMU has no String variables");
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi2OK : error((Instance *)c, "fmi2SetInteger: this FMU has no Integer variables");
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi2OK : error((Instance *)c, "fmi2SetBoolean: this FMU has no Boolean variables");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi2OK : error((Instance *)c, "fmi2SetString: this FMU has no String variables");
}

/* ---- FMU state: a copy of the model ------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *i = (Instance *)c;
    ServoModel *copy;
    if (!i || !state) return fmi2Error;
    copy = (ServoModel *)*state;
    if (!copy) {
        copy = i->callbacks.allocateMemory ? (ServoModel *)i->callbacks.allocateMemory(1, sizeof(ServoModel))
                                           : (ServoModel *)calloc(1, sizeof(ServoModel));
        if (!copy) return error(i, "fmi2GetFMUstate: out of memory");
    }
    *copy = i->model;
    *state = copy;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    Instance *i = (Instance *)c;
    if (!i || !state) return fmi2Error;
    i->model = *(const ServoModel *)state;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *i = (Instance *)c;
    if (!i || !state) return fmi2Error;
    if (*state) {
        if (i->callbacks.freeMemory) i->callbacks.freeMemory(*state); else free(*state);
    }
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    (void)c;
    (void)state;
    *size = sizeof(ServoModel);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte serializedState[], size_t size) {
    Instance *i = (Instance *)c;
    if (!i || !state) return fmi2Error;
    if (size < sizeof(ServoModel)) return error(i, "fmi2SerializeFMUstate: buffer of %zu bytes is too small", size);
    memcpy(serializedState, state, sizeof(ServoModel));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *state) {
    Instance *i = (Instance *)c;
    if (!i || !state) return fmi2Error;
    if (size != sizeof(ServoModel))
        return error(i, "fmi2DeSerializeFMUstate: %zu bytes, expected %zu (another build of the FMU?)", size,
                     sizeof(ServoModel));
    if (!*state) {
        *state = i->callbacks.allocateMemory ? i->callbacks.allocateMemory(1, sizeof(ServoModel))
                                             : calloc(1, sizeof(ServoModel));
        if (!*state) return error(i, "fmi2DeSerializeFMUstate: out of memory");
    }
    memcpy(*state, serializedState, sizeof(ServoModel));
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return not_supported(c, "fmi2GetDirectionalDerivative");
}

/* ---- co-simulation -------------------------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return not_supported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return not_supported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *i = (Instance *)c;
    double now;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!i) return fmi2Error;
    if (i->phase != STEPPING) return error(i, "fmi2DoStep: the FMU is not initialised (or terminated)");
    now = i->model.y.time;
    if (!(fabs(currentCommunicationPoint - now) <= 0.5 * i->model.p.dt))
        return error(i, "fmi2DoStep: called at t = %.9g s but the FMU is at t = %.9g s", currentCommunicationPoint,
                     now);
    if (servo_do_step(&i->model, communicationStepSize) != 0) return error(i, "fmi2DoStep: %s", i->model.message);
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { return not_supported(c, "fmi2CancelStep"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    (void)value;
    return not_supported(c, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *i = (Instance *)c;
    if (!i) return fmi2Error;
    if (s == fmi2LastSuccessfulTime) {
        *value = i->model.y.time;
        return fmi2OK;
    }
    return not_supported(c, "fmi2GetRealStatus for this status kind");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    (void)value;
    return not_supported(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    Instance *i = (Instance *)c;
    if (!i) return fmi2Error;
    if (s == fmi2Terminated) {
        *value = fmi2False;
        return fmi2OK;
    }
    return not_supported(c, "fmi2GetBooleanStatus for this status kind");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    (void)value;
    return not_supported(c, "fmi2GetStringStatus");
}

/* ---- model exchange: declared absent in modelDescription.xml, present as symbols ------------------------ */

fmi2Status fmi2EnterEventMode(fmi2Component c) { return not_supported(c, "fmi2EnterEventMode"); }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    (void)eventInfo;
    return not_supported(c, "fmi2NewDiscreteStates");
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return not_supported(c, "fmi2EnterContinuousTimeMode"); }

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return not_supported(c, "fmi2CompletedIntegratorStep");
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    (void)time;
    return not_supported(c, "fmi2SetTime");
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x;
    (void)nx;
    return not_supported(c, "fmi2SetContinuousStates");
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    (void)derivatives;
    (void)nx;
    return not_supported(c, "fmi2GetDerivatives");
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    (void)ni;
    return not_supported(c, "fmi2GetEventIndicators");
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x;
    (void)nx;
    return not_supported(c, "fmi2GetContinuousStates");
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)x_nominal;
    (void)nx;
    return not_supported(c, "fmi2GetNominalsOfContinuousStates");
}
