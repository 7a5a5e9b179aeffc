/* The FMI 2.0 co-simulation functions of the native FMUs, once for every model (see fmi2_layer.h).
 *
 * Life cycle (the FMI 2.0 co-simulation state machine): instantiated -> (fmi2EnterInitializationMode)
 * initialization -> (fmi2ExitInitializationMode) step -> (fmi2Terminate) terminated; any fmi2Error puts the
 * instance in its error phase, where fmi2DoStep is refused until fmi2SetFMUstate or fmi2Reset (a refused FMU state
 * leaves the instance as it was).  fmi2Reset returns to instantiated with the start values.
 *
 * FMU state: a blob in the format of fmi2_state.h (fmi2_state.c writes and checks it); applying one is all or
 * nothing.
 *
 * Instances and state handles are known by this binary (fmi2_guard.h's lists of the handles it gave out, each
 * state with the instance that made it, looked up before use): an unknown pointer is refused, never followed.
 * The checks of names, strings and the resource location are fmi2_guard.c's, shared with the pythonfmu FMUs.
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_guard.h"
#include "fmi2_layer.h"
#include "fmi2_state.h"

#ifndef FMI2L_GUID
#error "FMI2L_GUID (the GUID of modelDescription.xml, a string literal) must be defined"
#endif

#define MESSAGE_BYTES 1024
/* relative tolerance of "the step starts where the last one ended" (as fmu_src.fmi.slave.BaseSlave) */
#define TIME_TOLERANCE 1e-9

static const char *const CAUSALITY_NAMES[] = {"parameter", "calculatedParameter", "input", "output", "local"};
static const char *const TYPE_NAMES[] = {"Real", "Integer", "Boolean", "String"};
static const char *const CATEGORIES[] = {"logStatusWarning", "logStatusDiscard", "logStatusError",
                                         "logStatusFatal", "logAll"};

/* what a state handle points to */
typedef struct {
    size_t size;
    unsigned char *bytes;
} StateHandle;

/* what a step may change: the number fields of every variable (strings are never computed) */
typedef struct {
    double r;
    int32_t i;
} NumberValue;

typedef struct Instance {
    fmi2CallbackFunctions cb;
    char name[256];
    int debug;
    Phase phase;
    int set_up;
    int has_stop;
    double time, start_time, stop_time;
    Fmi2lValue *values;
    NumberValue *saved_numbers;   /* the values before a step (rollback) */
    unsigned char *self;          /* the model's run-time struct */
    unsigned char *saved_state;   /* the model's state before a step (rollback) */
} Instance;

struct Fmi2lContext {
    Instance *inst;
    const char *fn;
    int failed;
    fmi2Status status;
    char message[MESSAGE_BYTES];
};

/* the live instances (each its own owner) and the state handles given out (owner: the instance that made it) */
static Fmi2gHandles instances = FMI2G_HANDLES_INIT;
static Fmi2gHandles states = FMI2G_HANDLES_INIT;

#define MODEL fmi2l_model
#define NVARS (MODEL.n_variables)

/* ------------------------------------------------------------------ logging */
/* the logger takes a format: the message goes as one, with '%' written "%%" */
static void log_to(const fmi2CallbackFunctions *cb, const char *name, fmi2Status status, const char *category,
                   const char *message) {
    char escaped[4 * MESSAGE_BYTES + 1];
    size_t n = 0;
    const char *p;
    for (p = message; *p && n + 2 < sizeof escaped; p++) {
        if (*p == '%') escaped[n++] = '%';
        escaped[n++] = *p;
    }
    escaped[n] = '\0';
    cb->logger(cb->componentEnvironment, name, status, category, escaped);
}

static void emit(Instance *inst, fmi2Status status, const char *category, const char *message) {
    log_to(&inst->cb, inst->name, status, category, message);
}

static void vreport(Instance *inst, fmi2Status status, const char *fn, const char *format, va_list ap) {
    char text[MESSAGE_BYTES], line[2 * MESSAGE_BYTES];
    vsnprintf(text, sizeof text, format, ap);
    snprintf(line, sizeof line, "%s: %s", fn, text);
    emit(inst, status, status == fmi2Warning ? "logStatusWarning" : status == fmi2OK ? "logAll"
                       : "logStatusError", line);
}

/* an error of function `fn`: logged; the instance enters its error phase; returns fmi2Error */
static fmi2Status fail(Instance *inst, const char *fn, const char *format, ...)
    __attribute__((format(printf, 3, 4)));
static fmi2Status fail(Instance *inst, const char *fn, const char *format, ...) {
    va_list ap;
    va_start(ap, format);
    vreport(inst, fmi2Error, fn, format, ap);
    va_end(ap);
    inst->phase = PHASE_ERROR;
    return fmi2Error;
}

/* a refusal that leaves the instance as it was (FMU states): logged, fmi2Error */
static fmi2Status refuse(Instance *inst, const char *fn, const char *format, ...)
    __attribute__((format(printf, 3, 4)));
static fmi2Status refuse(Instance *inst, const char *fn, const char *format, ...) {
    va_list ap;
    va_start(ap, format);
    vreport(inst, fmi2Error, fn, format, ap);
    va_end(ap);
    return fmi2Error;
}

void fmi2l_error(Fmi2lContext *ctx, const char *format, ...) {
    va_list ap;
    if (ctx->failed) return; /* the first reason counts */
    va_start(ap, format);
    vsnprintf(ctx->message, sizeof ctx->message, format, ap);
    va_end(ap);
    ctx->failed = 1;
}

void fmi2l_warning(Fmi2lContext *ctx, const char *format, ...) {
    va_list ap;
    va_start(ap, format);
    vreport(ctx->inst, fmi2Warning, ctx->fn, format, ap);
    va_end(ap);
    if (ctx->status < fmi2Warning) ctx->status = fmi2Warning;
}

void fmi2l_info(Fmi2lContext *ctx, const char *format, ...) {
    va_list ap;
    if (!ctx->inst->debug) return;
    va_start(ap, format);
    vreport(ctx->inst, fmi2OK, ctx->fn, format, ap);
    va_end(ap);
}

static void context(Fmi2lContext *ctx, Instance *inst, const char *fn) {
    ctx->inst = inst;
    ctx->fn = fn;
    ctx->failed = 0;
    ctx->status = fmi2OK;
    ctx->message[0] = '\0';
}

/* the reason a callback gave (or a generic one if it gave none) */
static const char *reason(const Fmi2lContext *ctx) {
    return ctx->message[0] ? ctx->message : "the model refused without a reason (a defect of the model)";
}

/* ------------------------------------------------------------------ instances */
static Instance *find(fmi2Component c) {
    return (Instance *)fmi2g_handle_owner(&instances, c);
}

/* ------------------------------------------------------------------ checks */
static int valid_text(const char *s) {
    return fmi2g_valid_utf8((const unsigned char *)s, strlen(s));
}

/* why fmuResourceLocation is not a file URI of an existing folder, or NULL */
static const char *resource_problem(const char *location) {
    char path[FMI2G_PATH_BYTES];
    const char *why = fmi2g_resource_path(location, path);
    return why != NULL ? why : fmi2g_folder_problem(path);
}

static int is_computed(const Fmi2lVariable *v) {
    return v->causality == FMI2L_OUTPUT || v->causality == FMI2L_LOCAL || v->causality == FMI2L_CALCULATED_PARAMETER;
}

/* why a Real value cannot be variable v's (set by a host or read from a state), or NULL; `why` holds the text */
static const char *real_problem(const Fmi2lVariable *v, double x, char *why, size_t n) {
    if (!isfinite(x)) {
        snprintf(why, n, "%s '%s' = %g rejected: value must be finite (NaN/inf not allowed)",
                 CAUSALITY_NAMES[v->causality], v->name, x);
        return why;
    }
    if ((v->causality == FMI2L_INPUT || v->causality == FMI2L_PARAMETER) &&
        ((v->has_min && x < v->min) || (v->has_max && x > v->max))) {
        snprintf(why, n, "%s '%s' = %.17g rejected: outside [%.17g, %.17g]", CAUSALITY_NAMES[v->causality], v->name,
                 x, v->has_min ? v->min : -INFINITY, v->has_max ? v->max : INFINITY);
        return why;
    }
    return NULL;
}

/* why variable v may not be set in the instance's current phase, or NULL */
static const char *set_rule(const Instance *inst, const Fmi2lVariable *v) {
    if (v->causality != FMI2L_INPUT && v->causality != FMI2L_PARAMETER)
        return "only inputs and parameters can be set";
    if (v->causality == FMI2L_PARAMETER && v->variability == FMI2L_FIXED &&
        inst->phase != PHASE_INSTANTIATED && inst->phase != PHASE_INITIALIZATION)
        return "fixed parameters can only be set before fmi2ExitInitializationMode";
    return NULL;
}

/* 0 if vr/values are usable for nvr entries; else reports and returns 1 */
static int bad_arrays(Instance *inst, const char *fn, const void *vr, size_t nvr, const void *values) {
    if (nvr == 0) return 0;
    if (vr == NULL) { fail(inst, fn, "the value reference array must not be NULL"); return 1; }
    if (values == NULL) { fail(inst, fn, "the value array must not be NULL"); return 1; }
    return 0;
}

/* the variable of reference vr if it has type `type`, else NULL after reporting */
static const Fmi2lVariable *variable(Instance *inst, const char *fn, fmi2ValueReference vr, Fmi2lType type) {
    if (vr >= NVARS || MODEL.variables[vr].type != type) {
        fail(inst, fn, "unknown %s value reference %u", TYPE_NAMES[type], vr);
        return NULL;
    }
    return &MODEL.variables[vr];
}

static void start_values(Instance *inst) {
    size_t k;
    for (k = 0; k < NVARS; k++) {
        const Fmi2lVariable *v = &MODEL.variables[k];
        Fmi2lValue *x = &inst->values[k];
        memset(x, 0, sizeof *x);
        x->r = v->start_real;
        x->i = v->start_integer;
        snprintf(x->s, sizeof x->s, "%s", v->start_string ? v->start_string : "");
    }
}

/* Real parameters finite and within min/max; 0 ok, else the reason in `why` */
static int parameter_ranges(const Fmi2lValue *values, char *why, size_t n) {
    size_t k;
    for (k = 0; k < NVARS; k++) {
        const Fmi2lVariable *v = &MODEL.variables[k];
        if (v->causality == FMI2L_PARAMETER && v->type == FMI2L_REAL && real_problem(v, values[k].r, why, n))
            return 1;
    }
    return 0;
}

static void release(Instance *inst) {
    if (inst->set_up && MODEL.release) MODEL.release(inst->self);
    memset(inst->self, 0, MODEL.instance_size);
    inst->set_up = 0;
}

/* ------------------------------------------------------------------ FMU states */
static unsigned char *serialise(Instance *inst, size_t *size) {
    Fmi2lSnapshot now = {inst->phase, inst->set_up, inst->has_stop, inst->time, inst->start_time, inst->stop_time,
                         inst->values, NULL};
    return fmi2l_state_write(&now, inst->self, size);
}

static StateHandle *known_state(Instance *inst, fmi2FMUstate s) {
    return fmi2g_handle_owner(&states, s) == inst ? (StateHandle *)s : NULL;
}

static int unknown_state(Instance *inst, const char *fn, fmi2FMUstate s) {
    if (known_state(inst, s) != NULL) return 0;
    refuse(inst, fn, "unknown FMU state %p (not made by fmi2GetFMUstate or fmi2DeSerializeFMUstate of this "
                     "instance, or already freed)", s);
    return 1;
}

/* a handle to `bytes` given out to inst, or NULL when memory is short (bytes then stay the caller's) */
static StateHandle *new_state(Instance *inst, unsigned char *bytes, size_t size) {
    StateHandle *h = (StateHandle *)calloc(1, sizeof *h);
    if (h == NULL) return NULL;
    h->bytes = bytes;
    h->size = size;
    if (fmi2g_handle_add(&states, h, inst) != 0) {
        free(h);
        return NULL;
    }
    return h;
}

/* a handle taken back, and its blob freed */
static void drop_state(StateHandle *h) {
    fmi2g_handle_remove(&states, h);
    free(h->bytes);
    free(h);
}

static int same_parameters(const Fmi2lValue *a, const Fmi2lValue *b) {
    size_t k;
    for (k = 0; k < NVARS; k++) {
        const Fmi2lVariable *v = &MODEL.variables[k];
        if (v->causality != FMI2L_PARAMETER) continue;
        if (v->type == FMI2L_REAL ? memcmp(&a[k].r, &b[k].r, sizeof a[k].r) != 0
            : v->type == FMI2L_STRING ? strcmp(a[k].s, b[k].s) != 0 : a[k].i != b[k].i)
            return 0;
    }
    return 1;
}

/* apply a decoded state; 0 ok, else the reason in ctx (the instance may then be half-applied: the caller rolls
 * back) */
static int apply(Instance *inst, const Fmi2lSnapshot *d, Fmi2lContext *ctx) {
    int rebuild = d->set_up && !(inst->set_up && same_parameters(inst->values, d->values));
    if (d->set_up) {
        char why[MESSAGE_BYTES];
        if (parameter_ranges(d->values, why, sizeof why)) { fmi2l_error(ctx, "%s", why); return 1; }
        if (MODEL.validate && MODEL.validate(ctx, d->values)) return 1;
    }
    if (!d->set_up || rebuild) release(inst);
    memcpy(inst->values, d->values, NVARS * sizeof *inst->values);
    if (rebuild) {
        if (MODEL.setup(ctx, inst->self, inst->values, d->start_time)) { release(inst); return 1; }
        inst->set_up = 1;
        memcpy(inst->values, d->values, NVARS * sizeof *inst->values); /* setup wrote the outputs at t0 */
    }
    if (d->set_up && MODEL.restore(ctx, inst->self, inst->values, d->model_state)) return 1;
    inst->time = d->time;
    inst->start_time = d->start_time;
    inst->stop_time = d->stop_time;
    inst->has_stop = d->has_stop;
    inst->phase = d->phase != PHASE_ERROR ? d->phase : d->set_up ? PHASE_STEP : PHASE_INSTANTIATED;
    return 0;
}

/* check and apply a blob, all or nothing */
static fmi2Status set_state(Instance *inst, const char *fn, const unsigned char *blob, size_t size) {
    Fmi2lSnapshot d, back;
    Fmi2lContext ctx;
    char why[MESSAGE_BYTES];
    unsigned char *saved;
    size_t saved_size = 0;
    if (fmi2l_state_read(blob, size, real_problem, &d, why, sizeof why))
        return refuse(inst, fn, "state refused, instance unchanged: %s", why);
    saved = serialise(inst, &saved_size);
    if (saved == NULL) {
        free(d.values);
        return refuse(inst, fn, "state refused, instance unchanged: out of memory");
    }
    context(&ctx, inst, fn);
    if (apply(inst, &d, &ctx) == 0) {
        free(d.values);
        free(saved);
        return ctx.status;
    }
    free(d.values);
    snprintf(why, sizeof why, "%s", reason(&ctx));
    context(&ctx, inst, fn);
    if (fmi2l_state_read(saved, saved_size, real_problem, &back, ctx.message, sizeof ctx.message) == 0) {
        int failed = apply(inst, &back, &ctx);
        free(back.values);
        if (!failed) {
            free(saved);
            return refuse(inst, fn, "state refused, instance unchanged: %s", why);
        }
    }
    free(saved);
    release(inst);
    return fail(inst, fn, "%s; rolling back failed too: %s", why, reason(&ctx));
}

/* the memory of an instance (NULL, or out of the list of instances) */
static void free_instance(Instance *inst) {
    if (inst == NULL) return;
    free(inst->values);
    free(inst->saved_numbers);
    free(inst->self);
    free(inst->saved_state);
    free(inst);
}

/* ------------------------------------------------------------------ exported API */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    const char *why = NULL;
    Instance *inst;
    (void)visible;
    if (cb == NULL || cb->logger == NULL) return NULL; /* a logger is mandatory: nobody to tell */
    if (name == NULL || name[0] == '\0') why = "instanceName must be a non-empty string";
    else if (!valid_text(name)) why = "instanceName must be valid UTF-8";
    else if (cb->allocateMemory == NULL || cb->freeMemory == NULL)
        why = "the allocateMemory and freeMemory callbacks are required";
    else if (type != fmi2CoSimulation) why = "this FMU supports fmi2CoSimulation only";
    else if (guid == NULL || strcmp(guid, FMI2L_GUID) != 0)
        why = "GUID does not match modelDescription.xml (" FMI2L_GUID ")";
    else if (resources == NULL || resources[0] == '\0') why = "fmuResourceLocation is required";
    else if (!valid_text(resources)) why = "fmuResourceLocation must be valid UTF-8";
    else why = resource_problem(resources);
    if (why != NULL) {
        char line[MESSAGE_BYTES];
        snprintf(line, sizeof line, "fmi2Instantiate: %s", why);
        log_to(cb, name != NULL && valid_text(name) ? name : "",
               fmi2Error, "logStatusError", line);
        return NULL;
    }
    inst = (Instance *)calloc(1, sizeof *inst);
    if (inst != NULL) {
        inst->values = (Fmi2lValue *)calloc(NVARS ? NVARS : 1, sizeof *inst->values);
        inst->saved_numbers = (NumberValue *)calloc(NVARS ? NVARS : 1, sizeof *inst->saved_numbers);
        inst->self = (unsigned char *)calloc(1, MODEL.instance_size ? MODEL.instance_size : 1);
        inst->saved_state = (unsigned char *)calloc(1, MODEL.state_size ? MODEL.state_size : 1);
    }
    if (inst != NULL && inst->values && inst->saved_numbers && inst->self && inst->saved_state) {
        inst->cb = *cb;
        snprintf(inst->name, sizeof inst->name, "%s", name);
        inst->debug = logging != 0;
        inst->phase = PHASE_INSTANTIATED;
        start_values(inst);
        if (fmi2g_handle_add(&instances, inst, inst) == 0) return inst; /* known from now on */
    }
    free_instance(inst);
    log_to(cb, name, fmi2Error, "logStatusError", "fmi2Instantiate: out of memory");
    return NULL;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = (Instance *)fmi2g_handle_remove(&instances, c);
    StateHandle *h;
    if (inst == NULL) return; /* not an instance of this FMU, or freed already */
    release(inst);
    while ((h = (StateHandle *)fmi2g_handle_remove_owned(&states, inst)) != NULL) {
        free(h->bytes);
        free(h);
    }
    free_instance(inst);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    Instance *inst = find(c);
    size_t k, j;
    if (inst == NULL) return fmi2Error;
    if (n > 0 && categories == NULL) return fail(inst, "fmi2SetDebugLogging", "categories must not be NULL");
    for (k = 0; k < n; k++) {
        for (j = 0; j < sizeof CATEGORIES / sizeof *CATEGORIES; j++)
            if (categories[k] != NULL && strcmp(categories[k], CATEGORIES[j]) == 0) break;
        if (j == sizeof CATEGORIES / sizeof *CATEGORIES)
            return fail(inst, "fmi2SetDebugLogging", "unknown log category (the model description lists them)");
    }
    inst->debug = on != 0;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolerance_defined, fmi2Real tolerance,
                               fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    static const char fn[] = "fmi2SetupExperiment";
    Instance *inst = find(c);
    (void)tolerance_defined;
    (void)tolerance;
    if (inst == NULL) return fmi2Error;
    if (inst->phase != PHASE_INSTANTIATED)
        return fail(inst, fn, "not allowed in phase '%s' (only after fmi2Instantiate or fmi2Reset)",
                    fmi2l_phase_names[inst->phase]);
    if (!isfinite(start)) return fail(inst, fn, "startTime=%g must be finite", start);
    if (fabs(start) > MODEL.max_time)
        return fail(inst, fn, "startTime=%.17g lies outside the model's time range [-%g, %g] s", start,
                    MODEL.max_time, MODEL.max_time);
    if (stop_defined && !(stop >= start))
        return fail(inst, fn, "stopTime=%.17g must be >= startTime=%.17g", stop, start);
    inst->start_time = start;
    inst->has_stop = stop_defined != 0;
    inst->stop_time = stop_defined ? stop : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *inst = find(c);
    if (inst == NULL) return fmi2Error;
    if (inst->phase != PHASE_INSTANTIATED)
        return fail(inst, "fmi2EnterInitializationMode", "not allowed in phase '%s' (only after fmi2Instantiate, "
                    "fmi2SetupExperiment or fmi2Reset)", fmi2l_phase_names[inst->phase]);
    inst->phase = PHASE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    static const char fn[] = "fmi2ExitInitializationMode";
    Instance *inst = find(c);
    Fmi2lContext ctx;
    char why[MESSAGE_BYTES];
    if (inst == NULL) return fmi2Error;
    if (inst->phase == PHASE_ERROR) return fail(inst, fn, "instance is in error state");
    if (inst->phase != PHASE_INITIALIZATION)
        return fail(inst, fn, "not allowed in phase '%s' (call fmi2EnterInitializationMode first)",
                    fmi2l_phase_names[inst->phase]);
    if (parameter_ranges(inst->values, why, sizeof why)) return fail(inst, fn, "invalid parameter: %s", why);
    context(&ctx, inst, fn);
    if (MODEL.validate && MODEL.validate(&ctx, inst->values))
        return fail(inst, fn, "invalid parameter: %s", reason(&ctx));
    release(inst);
    if (MODEL.setup(&ctx, inst->self, inst->values, inst->start_time)) {
        release(inst);
        return fail(inst, fn, "setup: %s", reason(&ctx));
    }
    inst->set_up = 1;
    inst->time = inst->start_time;
    inst->phase = PHASE_STEP;
    return ctx.status;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *inst = find(c);
    if (inst == NULL) return fmi2Error;
    if (inst->phase == PHASE_INSTANTIATED || inst->phase == PHASE_INITIALIZATION)
        return fail(inst, "fmi2Terminate", "not allowed in phase '%s' (only after fmi2ExitInitializationMode)",
                    fmi2l_phase_names[inst->phase]);
    if (inst->phase == PHASE_STEP) inst->phase = PHASE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *inst = find(c);
    if (inst == NULL) return fmi2Error;
    release(inst);
    start_values(inst);
    inst->phase = PHASE_INSTANTIATED;
    inst->time = inst->start_time = inst->stop_time = 0.0;
    inst->has_stop = 0;
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_state_prior) {
    static const char fn[] = "fmi2DoStep";
    Instance *inst = find(c);
    Fmi2lContext ctx;
    size_t k;
    double tol;
    (void)no_set_state_prior;
    if (inst == NULL) return fmi2Error;
    if (inst->phase == PHASE_ERROR)
        return fail(inst, fn, "instance is in error state; call fmi2SetFMUstate or fmi2Reset");
    if (inst->phase != PHASE_STEP)
        return fail(inst, fn, "not allowed in phase '%s' (only between fmi2ExitInitializationMode and "
                    "fmi2Terminate)", fmi2l_phase_names[inst->phase]);
    if (!isfinite(h) || h <= 0.0) return fail(inst, fn, "communicationStepSize=%g must be finite and > 0", h);
    tol = fmin(TIME_TOLERANCE * fmax(1.0, fabs(inst->time)), 1e-3 * h);
    if (!isfinite(t) || fabs(t - inst->time) > tol)
        return fail(inst, fn, "currentCommunicationPoint=%.17g does not continue the previous step, which ended at "
                    "%.17g", t, inst->time);
    if (t + h > MODEL.max_time)
        return fail(inst, fn, "the step would end at t = %g s, beyond the model's time range [-%g, %g] s", t + h,
                    MODEL.max_time, MODEL.max_time);
    for (k = 0; k < NVARS; k++) {
        inst->saved_numbers[k].r = inst->values[k].r;
        inst->saved_numbers[k].i = inst->values[k].i;
    }
    MODEL.save(inst->self, inst->saved_state);
    context(&ctx, inst, fn);
    if (MODEL.step(&ctx, inst->self, inst->values, t, h) == 0) {
        char bad[MESSAGE_BYTES];
        size_t n = 0;
        bad[0] = '\0';
        for (k = 0; k < NVARS; k++) {
            const Fmi2lVariable *v = &MODEL.variables[k];
            if (v->type == FMI2L_REAL && is_computed(v) && !isfinite(inst->values[k].r) && n + 2 < sizeof bad)
                n += (size_t)snprintf(bad + n, sizeof bad - n, "%s%s", n ? ", " : "", v->name);
        }
        if (n == 0) {
            inst->time = t + h;
            return ctx.status;
        }
        fmi2l_error(&ctx, "model produced non-finite value for %s", bad);
    }
    for (k = 0; k < NVARS; k++) {
        inst->values[k].r = inst->saved_numbers[k].r;
        inst->values[k].i = inst->saved_numbers[k].i;
    }
    {
        Fmi2lContext quiet;
        context(&quiet, inst, fn);
        MODEL.restore(&quiet, inst->self, inst->values, inst->saved_state);
    }
    return fail(inst, fn, "at t=%.17g: %s; outputs kept at their previous values", t, reason(&ctx));
}

/* ------------------------------------------------------------------ get and set */
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Instance *inst = find(c);
    size_t k;
    if (inst == NULL) return fmi2Error;
    if (bad_arrays(inst, "fmi2GetReal", vr, nvr, value)) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        if (variable(inst, "fmi2GetReal", vr[k], FMI2L_REAL) == NULL) return fmi2Error;
        value[k] = inst->values[vr[k]].r;
    }
    return fmi2OK;
}

static fmi2Status get_int(fmi2Component c, const char *fn, Fmi2lType type, const fmi2ValueReference vr[],
                          size_t nvr, fmi2Integer value[]) {
    Instance *inst = find(c);
    size_t k;
    if (inst == NULL) return fmi2Error;
    if (bad_arrays(inst, fn, vr, nvr, value)) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        if (variable(inst, fn, vr[k], type) == NULL) return fmi2Error;
        value[k] = inst->values[vr[k]].i;
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    return get_int(c, "fmi2GetInteger", FMI2L_INTEGER, vr, nvr, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    return get_int(c, "fmi2GetBoolean", FMI2L_BOOLEAN, vr, nvr, value);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    Instance *inst = find(c);
    size_t k;
    if (inst == NULL) return fmi2Error;
    if (bad_arrays(inst, "fmi2GetString", vr, nvr, value)) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        if (variable(inst, "fmi2GetString", vr[k], FMI2L_STRING) == NULL) return fmi2Error;
        value[k] = inst->values[vr[k]].s;
    }
    return fmi2OK;
}

/* every reference of a set call checked before any value is written (all or nothing) */
static int check_set(Instance *inst, const char *fn, Fmi2lType type, const fmi2ValueReference vr[], size_t nvr) {
    size_t k;
    for (k = 0; k < nvr; k++) {
        const Fmi2lVariable *v = variable(inst, fn, vr[k], type);
        const char *rule;
        if (v == NULL) return 1;
        rule = set_rule(inst, v);
        if (rule != NULL) {
            fail(inst, fn, "%s '%s' rejected: %s", CAUSALITY_NAMES[v->causality], v->name, rule);
            return 1;
        }
    }
    return 0;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    static const char fn[] = "fmi2SetReal";
    Instance *inst = find(c);
    size_t k;
    if (inst == NULL) return fmi2Error;
    if (bad_arrays(inst, fn, vr, nvr, value) || check_set(inst, fn, FMI2L_REAL, vr, nvr)) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        char why[MESSAGE_BYTES];
        if (real_problem(&MODEL.variables[vr[k]], value[k], why, sizeof why))
            return fail(inst, fn, "%s; previous value %.17g kept", why, inst->values[vr[k]].r);
    }
    for (k = 0; k < nvr; k++) inst->values[vr[k]].r = value[k];
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    Instance *inst = find(c);
    size_t k;
    if (inst == NULL) return fmi2Error;
    if (bad_arrays(inst, "fmi2SetInteger", vr, nvr, value) || check_set(inst, "fmi2SetInteger", FMI2L_INTEGER, vr,
                                                                         nvr))
        return fmi2Error;
    for (k = 0; k < nvr; k++) inst->values[vr[k]].i = value[k];
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    Instance *inst = find(c);
    size_t k;
    if (inst == NULL) return fmi2Error;
    if (bad_arrays(inst, "fmi2SetBoolean", vr, nvr, value) || check_set(inst, "fmi2SetBoolean", FMI2L_BOOLEAN, vr,
                                                                         nvr))
        return fmi2Error;
    for (k = 0; k < nvr; k++) inst->values[vr[k]].i = value[k] != fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    static const char fn[] = "fmi2SetString";
    Instance *inst = find(c);
    size_t k;
    if (inst == NULL) return fmi2Error;
    if (bad_arrays(inst, fn, vr, nvr, value) || check_set(inst, fn, FMI2L_STRING, vr, nvr)) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        const char *name = MODEL.variables[vr[k]].name;
        size_t len;
        if (value[k] == NULL) return fail(inst, fn, "the value of '%s' is NULL", name);
        len = strnlen(value[k], FMI2L_MAX_STRING);
        if (len >= FMI2L_MAX_STRING)
            return fail(inst, fn, "the value of '%s' is longer than %d bytes", name, FMI2L_MAX_STRING - 1);
        if (!fmi2g_valid_utf8((const unsigned char *)value[k], len))
            return fail(inst, fn, "the value of '%s' is not valid UTF-8", name);
    }
    for (k = 0; k < nvr; k++) snprintf(inst->values[vr[k]].s, FMI2L_MAX_STRING, "%s", value[k]);
    return fmi2OK;
}

/* ------------------------------------------------------------------ FMU states */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    static const char fn[] = "fmi2GetFMUstate";
    Instance *inst = find(c);
    StateHandle *old;
    unsigned char *blob;
    size_t size = 0;
    if (inst == NULL) return fmi2Error;
    if (s == NULL) return refuse(inst, fn, "the state pointer must not be NULL");
    blob = serialise(inst, &size);
    if (blob == NULL) return refuse(inst, fn, "out of memory");
    old = *s != NULL ? known_state(inst, *s) : NULL;
    if (old != NULL) { /* the standard: a given state is overwritten */
        free(old->bytes);
        old->bytes = blob;
        old->size = size;
        return fmi2OK;
    }
    old = new_state(inst, blob, size);
    if (old == NULL) {
        free(blob);
        return refuse(inst, fn, "out of memory");
    }
    *s = old;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    Instance *inst = find(c);
    StateHandle *h;
    if (inst == NULL) return fmi2Error;
    if (unknown_state(inst, "fmi2SetFMUstate", s)) return fmi2Error;
    h = known_state(inst, s);
    return set_state(inst, "fmi2SetFMUstate", h->bytes, h->size);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    Instance *inst = find(c);
    if (inst == NULL) return fmi2Error;
    if (s == NULL) return refuse(inst, "fmi2FreeFMUstate", "the state pointer must not be NULL");
    if (*s == NULL) return fmi2OK; /* the standard: a NULL state is ignored */
    if (unknown_state(inst, "fmi2FreeFMUstate", *s)) return fmi2Error;
    drop_state(known_state(inst, *s));
    *s = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    Instance *inst = find(c);
    if (inst == NULL) return fmi2Error;
    if (size == NULL) return refuse(inst, "fmi2SerializedFMUstateSize", "the size pointer must not be NULL");
    if (unknown_state(inst, "fmi2SerializedFMUstateSize", s)) return fmi2Error;
    *size = known_state(inst, s)->size;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t n) {
    static const char fn[] = "fmi2SerializeFMUstate";
    Instance *inst = find(c);
    StateHandle *h;
    if (inst == NULL) return fmi2Error;
    if (unknown_state(inst, fn, s)) return fmi2Error;
    if (bytes == NULL) return refuse(inst, fn, "the byte buffer must not be NULL");
    h = known_state(inst, s);
    if (n < h->size)
        return refuse(inst, fn, "the buffer holds %zu bytes, the state needs %zu (fmi2SerializedFMUstateSize)", n,
                      h->size);
    memcpy(bytes, h->bytes, h->size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t n, fmi2FMUstate *s) {
    static const char fn[] = "fmi2DeSerializeFMUstate";
    Instance *inst = find(c);
    Fmi2lSnapshot d;
    char why[MESSAGE_BYTES];
    unsigned char *copy;
    StateHandle *h;
    if (inst == NULL) return fmi2Error;
    if (s == NULL) return refuse(inst, fn, "the state pointer must not be NULL");
    if (n > 0 && bytes == NULL) return refuse(inst, fn, "the byte buffer must not be NULL");
    if (n > FMI2L_MAX_STATE_BYTES)
        return refuse(inst, fn, "%zu bytes is more than a state of this FMU may take (%zu)", n,
                      FMI2L_MAX_STATE_BYTES);
    if (fmi2l_state_read((const unsigned char *)bytes, n, real_problem, &d, why, sizeof why))
        return refuse(inst, fn, "state refused: %s", why);
    free(d.values);
    copy = (unsigned char *)malloc(n);
    if (copy == NULL) return refuse(inst, fn, "out of memory");
    memcpy(copy, bytes, n);
    h = new_state(inst, copy, n);
    if (h == NULL) {
        free(copy);
        return refuse(inst, fn, "out of memory");
    }
    *s = h;
    return fmi2OK;
}

/* ------------------------------------------------------------------ status and unsupported calls */
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Status *value) {
    Instance *inst = find(c);
    if (inst == NULL) return fmi2Error;
    if (value == NULL) return fail(inst, "fmi2GetStatus", "the result pointer must not be NULL");
    if (kind != fmi2DoStepStatus)
        return fail(inst, "fmi2GetStatus", "status kind %d is not supported (only fmi2DoStepStatus)", (int)kind);
    *value = inst->phase == PHASE_ERROR ? fmi2Error : fmi2OK; /* fmi2DoStep is synchronous */
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real *value) {
    Instance *inst = find(c);
    if (inst == NULL) return fmi2Error;
    if (value == NULL) return fail(inst, "fmi2GetRealStatus", "the result pointer must not be NULL");
    if (kind != fmi2LastSuccessfulTime)
        return fail(inst, "fmi2GetRealStatus", "status kind %d is not supported (only fmi2LastSuccessfulTime)",
                    (int)kind);
    *value = inst->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Integer *value) {
    Instance *inst = find(c);
    (void)kind;
    (void)value;
    if (inst == NULL) return fmi2Error;
    return fail(inst, "fmi2GetIntegerStatus", "no Integer status is defined by FMI 2.0 co-simulation");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Boolean *value) {
    Instance *inst = find(c);
    if (inst == NULL) return fmi2Error;
    if (value == NULL) return fail(inst, "fmi2GetBooleanStatus", "the result pointer must not be NULL");
    if (kind != fmi2Terminated)
        return fail(inst, "fmi2GetBooleanStatus", "status kind %d is not supported (only fmi2Terminated)",
                    (int)kind);
    *value = fmi2False; /* the model never asks to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind kind, fmi2String *value) {
    Instance *inst = find(c);
    (void)kind;
    (void)value;
    if (inst == NULL) return fmi2Error;
    return fail(inst, "fmi2GetStringStatus", "not supported: fmi2DoStep never returns fmi2Pending");
}

#define UNSUPPORTED(name, why) \
    do { \
        Instance *inst = find(c); \
        if (inst == NULL) return fmi2Error; \
        return fail(inst, name, "not supported by this FMU (%s)", why); \
    } while (0)

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    UNSUPPORTED("fmi2GetDirectionalDerivative", "providesDirectionalDerivative is false");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    UNSUPPORTED("fmi2SetRealInputDerivatives", "canInterpolateInputs is false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    UNSUPPORTED("fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder is 0");
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    UNSUPPORTED("fmi2CancelStep", "fmi2DoStep is synchronous and never returns fmi2Pending");
}
