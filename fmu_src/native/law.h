/* The run-time control law of fmu_src/law.py in C99: tau = u0 + u1 (10), errors (2), ISMC (11)-(14), interval
 * predictor (17), switching (18) between the MPC and the state feedback (19), inversion (5), clipping to V x W.
 *
 * Variant index, diagnostics (UNICYCLE_DIAG_*), modes and MPC status codes: the generated unicycle_interface.h
 * (fmu_src/native/interface_header.py, from fmu_src/interface.py).  The numbers come from design_constants.h
 * (fmu_src/native/design_header.py), the MPC from mpc.h.
 * The state is flat and of fixed size (no pointers): copying a UnicycleLawState is saving the law's state. */
#ifndef UNICYCLE_LAW_H
#define UNICYCLE_LAW_H

#include <stddef.h>
#include <stdint.h>

#include "mpc.h"
#include "unicycle_interface.h"

/* everything the law remembers between steps (fmu_src.law.ControlLaw.internal_state) */
typedef struct {
    int32_t started;           /* a step has been taken since the last reset */
    int32_t mode;              /* UNICYCLE_MODE_* */
    int32_t mpc_status;        /* UNICYCLE_MPC_STATUS_* */
    int32_t pad_;              /* always 0 (explicit padding: the struct has no indeterminate bytes) */
    int64_t mpc_calls, mpc_failures;
    double e0[3];              /* e at the first step */
    double integral[2];        /* int_0^t G [A0 e + B u0], eq. (11) */
    double z[6];               /* predictor (z_lower, z_upper) */
    double u0_hold[2];         /* the MPC's u0 held over [t_i, t_i + h) */
    double next_switch_time;
    double prev_command[2];    /* (v, omega) applied at the previous step */
    double mpc_solve_time;     /* s, of the last MPC solve (a measurement) */
    double mpc_w[UNICYCLE_MPC_MAX_W];      /* MPC warm start: primal, bound and constraint multipliers */
    double mpc_lam_x[UNICYCLE_MPC_MAX_W];
    double mpc_lam_g[UNICYCLE_MPC_MAX_G];
} UnicycleLawState;

typedef struct {
    int variant;
    UnicycleLawState state;
    UnicycleMPC *mpc;          /* work memory of the variant's MPC; NULL when the variant has none */
} UnicycleLaw;

/* index of a variant name, -1 if unknown */
int unicycle_variant_index(const char *name);

/* set up the law of a variant (allocates its MPC work memory) and reset it; 0 ok, non-zero with a message.
 * A law set up before must be freed first (unicycle_law_free), or its MPC memory is lost. */
int unicycle_law_init(UnicycleLaw *law, int variant, char *err, size_t n);

/* back to the state before the first step (the MPC warm start included) */
void unicycle_law_reset(UnicycleLaw *law);

/* free the MPC work memory (the struct itself belongs to the caller) */
void unicycle_law_free(UnicycleLaw *law);

/* (v, omega) at t, held over [t, t + dt), and the diagnostics of the step; 0 ok; non-zero with a message in err
 * (naming the value) on a non-finite t, dt, pose or reference or dt <= 0, the state then unchanged */
int unicycle_law_step(UnicycleLaw *law, double t, const double pose[3], const double ref[5], double dt,
                      double *v, double *omega, double diag[UNICYCLE_N_DIAGNOSTICS], char *err, size_t n);

/* sizeof(UnicycleLaw) and sizeof(UnicycleLawState), for hosts that allocate the law themselves (ctypes) */
size_t unicycle_law_size(void);
size_t unicycle_law_state_size(void);

/* copy the state out (FMU get state: the continuation from a restored copy is bit identical) */
void unicycle_law_save(const UnicycleLaw *law, UnicycleLawState *out);

/* copy a saved state in; non-zero with a message (state unchanged) if it cannot be a state of this law
 * (a flag, mode or status out of range, counters that do not add up, a non-finite number) */
int unicycle_law_restore(UnicycleLaw *law, const UnicycleLawState *in, char *err, size_t n);

/* the controller's calculated parameters of a variant by name (gamma, F_max, A_max, beta, epsilon,
 * application_time, v_max, omega_max, threshold, ...); NaN if unknown or not defined for the variant */
double unicycle_design_number(int variant, const char *name);

/* 1 if the variant's design passed its a-posteriori check, 0 if not (used with --allow-unverified) */
int unicycle_design_verified(int variant);

/* 1 if the variant's design was allowed although unverified, else 0 */
int unicycle_design_allowed_unverified(int variant);

/* the names of the inequalities the variant's design failed, comma-separated, as the pythonfmu controller's
 * warning names them ("no record" when none is named; "" for an unknown variant) */
const char *unicycle_design_failed_checks(int variant);

#endif
