/* The FMI 2.0 co-simulation layer of the native FMUs, written once for the three models (issue 7).
 *
 * fmi2_layer.c implements every fmi2* function of the standard headers (fmpy's c-code folder): instantiate (GUID,
 * resource location and callbacks checked), setupExperiment, initialization mode, get/set of every type with
 * value-reference, causality/variability and call-sequence checks, doStep (step size, time continuity, non-finite
 * results), terminate, reset, freeInstance, FMU states (get/set/free, serialised as a versioned, checksummed blob:
 * fmi2_state.c) and the logger.  Every error returns fmi2Error with a message naming what was wrong; nothing a host
 * passes is taken for a pointer except the instance and state handles this binary gave out, which are looked up
 * first (fmu_src/fmi/fmi2_guard.c, shared with the pythonfmu FMUs' shim).
 *
 * A model is one C file that defines the constant `fmi2l_model` (below); one shared library holds the layer and one
 * model.  Its variable table is generated at build time by fmu_src/native/package.py from the same Var list as the
 * pythonfmu FMU (fmu_src/fmi/{controller,plant,reference}.py), into the header "model_variables.h" of the build
 * folder, which defines
 *
 *     #define FMI2L_MODEL_IDENTIFIER "UnicyclePlant"
 *     #define FMI2L_N_VARIABLES 33
 *     #define VR_<name> <value reference>          one per variable, e.g. VR_x0, VR_d1_kind, VR_u0_1
 *     static const Fmi2lVariable FMI2L_VARIABLES[FMI2L_N_VARIABLES] = {...};   index = value reference
 *
 * with the start values of the scenario the FMU is built for.  The GUID comes in as the macro FMI2L_GUID (a string
 * literal, -D at compile time), the same as in modelDescription.xml.
 *
 * Values live in the layer: `values[VR_x].r` (Real), `.i` (Integer, Boolean 0/1), `.s` (String).  The layer checks
 * everything a host sets (finite Reals, inputs' min/max, only inputs and parameters, fixed parameters only before
 * fmi2ExitInitializationMode, strings of valid UTF-8 shorter than FMI2L_MAX_STRING) before a model sees it; Real
 * parameters are checked finite and within min/max before `validate`.  A model writes its outputs and calculated
 * parameters into `values` in `setup` and `step`; after a step every Real computed variable must be finite, else
 * the step is undone and refused.
 *
 * Callbacks return 0 on success; on failure non-zero after calling fmi2l_error(ctx, ...) with the reason (the layer
 * prefixes the FMI function, returns fmi2Error and, as the FMI standard says, puts the instance in its error state
 * until fmi2SetFMUstate or fmi2Reset).  A failed `step` leaves nothing changed: the layer restores the values and
 * the model's saved state from before the step.
 */
#ifndef UNICYCLE_FMI2_LAYER_H
#define UNICYCLE_FMI2_LAYER_H

#include <stddef.h>
#include <stdint.h>

#include "fmi2Functions.h"

/* longest String value, NUL included */
/* the size of a String variable's buffer, terminating NUL included: fmu_src.native.package.MAX_STRING, given by the
 * build (fmu_src.native.package.layer_defines) */
#ifndef FMI2L_MAX_STRING
#error "FMI2L_MAX_STRING (the String buffer size, fmu_src.native.package.MAX_STRING) must be defined"
#endif

typedef enum { FMI2L_REAL, FMI2L_INTEGER, FMI2L_BOOLEAN, FMI2L_STRING } Fmi2lType;
typedef enum {
    FMI2L_PARAMETER, FMI2L_CALCULATED_PARAMETER, FMI2L_INPUT, FMI2L_OUTPUT, FMI2L_LOCAL
} Fmi2lCausality;
typedef enum { FMI2L_CONSTANT, FMI2L_FIXED, FMI2L_TUNABLE, FMI2L_DISCRETE, FMI2L_CONTINUOUS } Fmi2lVariability;

/* one row of the generated variable table (index = value reference) */
typedef struct {
    const char *name;
    Fmi2lType type;
    Fmi2lCausality causality;
    Fmi2lVariability variability;
    double start_real;        /* start values (0 / "" where the description has none) */
    int32_t start_integer;    /* Integer, and Boolean as 0/1 */
    const char *start_string;
    int has_min, has_max;     /* Real only */
    double min, max;
} Fmi2lVariable;

/* the value of one variable */
typedef struct {
    double r;
    int32_t i;
    char s[FMI2L_MAX_STRING];
} Fmi2lValue;

/* the call a callback runs in: for messages (opaque) */
typedef struct Fmi2lContext Fmi2lContext;

/* report why a callback fails (printf-style; the callback then returns non-zero) */
void fmi2l_error(Fmi2lContext *ctx, const char *format, ...) __attribute__((format(printf, 2, 3)));
/* a warning to the host's logger (category logStatusWarning); the FMI function returns fmi2Warning */
void fmi2l_warning(Fmi2lContext *ctx, const char *format, ...) __attribute__((format(printf, 2, 3)));
/* an informational message (category logAll, only when the host enabled debug logging) */
void fmi2l_info(Fmi2lContext *ctx, const char *format, ...) __attribute__((format(printf, 2, 3)));

/* A model: its table, the size of its run-time struct `self` (zeroed by the layer at fmi2Instantiate) and of its
 * saved state, and its callbacks.  Any callback may be NULL where noted. */
typedef struct {
    const char *model_identifier;          /* FMI2L_MODEL_IDENTIFIER */
    const Fmi2lVariable *variables;         /* FMI2L_VARIABLES */
    size_t n_variables;                     /* FMI2L_N_VARIABLES */
    size_t instance_size;                   /* bytes of `self` (>= 1) */
    size_t state_size;                      /* bytes `save` writes and `restore` reads (plain data, no pointers) */
    double max_time;                        /* the model is defined for |t| <= max_time (INFINITY: no limit) */
    /* check the parameters (fmi2ExitInitializationMode, and a state's parameters before it is applied) */
    int (*validate)(Fmi2lContext *ctx, const Fmi2lValue *values);
    /* build the run-time state from the parameters and write the outputs and calculated parameters at t0
     * (fmi2ExitInitializationMode; also when a state with other parameters is applied, so it must release what an
     * earlier setup of `self` holds) */
    int (*setup)(Fmi2lContext *ctx, void *self, Fmi2lValue *values, double t0);
    /* advance from t to t + dt with the inputs held, write the outputs at t + dt */
    int (*step)(Fmi2lContext *ctx, void *self, Fmi2lValue *values, double t, double dt);
    /* write the run-time state (state_size bytes) */
    void (*save)(const void *self, unsigned char *buffer);
    /* restore what `save` wrote, after `setup` with the state's parameters; check it (finite numbers, ranges) and
     * refuse a state that cannot be this model's with fmi2l_error, leaving `self` usable */
    int (*restore)(Fmi2lContext *ctx, void *self, const Fmi2lValue *values, const unsigned char *buffer);
    /* release everything `setup` acquired (fmi2Reset, fmi2FreeInstance); may be NULL */
    void (*release)(void *self);
} Fmi2lModel;

/* defined by the model's C file */
extern const Fmi2lModel fmi2l_model;

#endif /* UNICYCLE_FMI2_LAYER_H */
