/* The controller FMU of the native kind: the law of law.h (tau = u0 + u1 (10), errors (2), ISMC (11)-(14),
 * interval predictor (17), switching (18) between the MPC and the state feedback (19), inversion (5), clipping to
 * V x W) behind the FMI 2.0 layer of fmi2_layer.h, with the variables of the pythonfmu controller
 * (fmu_src.interface.CONTROLLER_MODEL): the `variant` parameter, the pose and reference inputs, the commands v and
 * omega, the law's diagnostics and the design's calculated parameters.
 *
 * As the pythonfmu controller, it is a sampled controller: doStep(t, dt) reads the inputs set for time t and its
 * outputs become the command held over [t, t + dt) (no direct feedthrough).  The FMU state is the law's flat
 * UnicycleLawState, the MPC warm start included.
 *
 * Built by fmu_src/native/package.py with the generated model_variables.h (the variable table, VR_<name>),
 * unicycle_interface.h (the variants, diagnostics and design numbers: fmu_src/native/interface_header.py),
 * design_constants.h (fmu_src/native/design_header.py) and the generated MPC (fmu_src/native/mpc_codegen.py).
 */
#include <math.h>
#include <string.h>

#include "fmi2_layer.h"
#include "law.h"
#include "model_variables.h"

/* the run-time struct of one instance (zeroed by the layer at fmi2Instantiate) */
typedef struct {
    UnicycleLaw law;
    int ready; /* law holds what unicycle_law_init acquired */
} Controller;

/* the diagnostic outputs, in the order of the law's diagnostics array (unicycle_interface.h) */
static const fmi2ValueReference DIAGNOSTIC_VR[UNICYCLE_N_DIAGNOSTICS] = UNICYCLE_DIAGNOSTIC_VRS;

/* the calculated parameters: the design numbers of fmu_src.interface.DESIGN_NUMBERS, by name and reference */
static const char *const DESIGN_NUMBER_NAMES[UNICYCLE_N_DESIGN_NUMBERS] = UNICYCLE_DESIGN_NUMBER_NAMES;
static const fmi2ValueReference DESIGN_NUMBER_VR[UNICYCLE_N_DESIGN_NUMBERS] = UNICYCLE_DESIGN_NUMBER_VRS;

static int ctrl_validate(Fmi2lContext *ctx, const Fmi2lValue *values) {
    const char *name = values[VR_variant].s;
    if (unicycle_variant_index(name) < 0) {
        fmi2l_error(ctx, "parameter 'variant' = '%s' must be one of %s", name, UNICYCLE_VARIANT_LIST);
        return 1;
    }
    return 0;
}

static void ctrl_release(void *self) {
    Controller *c = self;
    if (c->ready) unicycle_law_free(&c->law);
    c->ready = 0;
}

static int ctrl_setup(Fmi2lContext *ctx, void *self, Fmi2lValue *values, double t0) {
    Controller *c = self;
    const char *name = values[VR_variant].s;
    int variant = unicycle_variant_index(name);
    char err[256] = "";
    int k;
    (void)t0;
    ctrl_release(c);
    if (variant < 0) {
        fmi2l_error(ctx, "parameter 'variant' = '%s' must be one of %s", name, UNICYCLE_VARIANT_LIST);
        return 1;
    }
    if (unicycle_law_init(&c->law, variant, err, sizeof err) != 0) {
        fmi2l_error(ctx, "variant '%s': %s", name, err);
        return 1;
    }
    c->ready = 1;
    if (!unicycle_design_verified(variant))
        fmi2l_warning(ctx, "variant '%s': the design failed its a-posteriori LMI check (%s); it is used only "
                      "because the FMU was built with --allow-unverified", name,
                      unicycle_design_failed_checks(variant));
    for (k = 0; k < UNICYCLE_N_DESIGN_NUMBERS; k++)
        values[DESIGN_NUMBER_VR[k]].r = unicycle_design_number(variant, DESIGN_NUMBER_NAMES[k]);
    return 0;
}

static int ctrl_step(Fmi2lContext *ctx, void *self, Fmi2lValue *values, double t, double dt) {
    Controller *c = self;
    const double pose[3] = {values[VR_x].r, values[VR_y].r, values[VR_theta].r};
    const double ref[5] = {values[VR_x_d].r, values[VR_y_d].r, values[VR_theta_d].r, values[VR_v_d].r,
                           values[VR_omega_d].r};
    double v, omega, diag[UNICYCLE_N_DIAGNOSTICS];
    char err[256] = "";
    int k;
    if (unicycle_law_step(&c->law, t, pose, ref, dt, &v, &omega, diag, err, sizeof err) != 0) {
        fmi2l_error(ctx, "%s", err);
        return 1;
    }
    values[VR_v].r = v;
    values[VR_omega].r = omega;
    for (k = 0; k < UNICYCLE_N_DIAGNOSTICS; k++) {
        fmi2ValueReference vr = DIAGNOSTIC_VR[k];
        if (FMI2L_VARIABLES[vr].type == FMI2L_REAL) values[vr].r = diag[k];
        else values[vr].i = (int32_t)diag[k]; /* Integer, and Boolean as 0/1 */
    }
    return 0;
}

static void ctrl_save(const void *self, unsigned char *buffer) {
    const Controller *c = self;
    UnicycleLawState st;
    unicycle_law_save(&c->law, &st);
    memcpy(buffer, &st, sizeof st);
}

/* the law applies a state only if it can be one it wrote (flags, codes, counters, finite numbers) */
static int ctrl_restore(Fmi2lContext *ctx, void *self, const Fmi2lValue *values, const unsigned char *buffer) {
    Controller *c = self;
    UnicycleLawState st;
    char err[256] = "";
    (void)values;
    memcpy(&st, buffer, sizeof st); /* the buffer need not be aligned */
    if (unicycle_law_restore(&c->law, &st, err, sizeof err) != 0) {
        fmi2l_error(ctx, "controller state: %s", err);
        return 1;
    }
    return 0;
}

const Fmi2lModel fmi2l_model = {
    FMI2L_MODEL_IDENTIFIER,
    FMI2L_VARIABLES,
    FMI2L_N_VARIABLES,
    sizeof(Controller),
    sizeof(UnicycleLawState),
    INFINITY,
    ctrl_validate,
    ctrl_setup,
    ctrl_step,
    ctrl_save,
    ctrl_restore,
    ctrl_release,
};
