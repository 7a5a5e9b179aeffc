/* The MPC of the native controller: the real-time iteration of fmu_src.mpc (UNICYCLE_MPC_ITERATIONS SQP iterations
 * per sample, the exact Hessian clipped by a fixed number of Jacobi sweeps, each QP solved by DAQP) on
 * casadi-generated functions, one NLP per
 * variant (index = position in fmu_src.interface.VARIANTS: 0 paper, 1 paper-published, 2 corrected).
 *
 * The functions are written at build time by fmu_src.native.mpc_codegen.write_mpc_sources into the build folder
 * (mpc_generated.h and the casadi C files); this header and mpc_wrapper.c are the fixed part.
 *
 * Parameter vector p, as the Python classes build it:
 *   SlidingMPC (corrected):  e1, e2, e3, x_d, y_d, theta_d, v_d, w_d
 *   IntervalMPC (paper*):    z = (z_lower, z_upper), 6 numbers
 * Decision vector w: the controls of the horizon first (u0 = (w[0], w[1])), then the slacks (SlidingMPC only).
 */
#ifndef UNICYCLE_MPC_H
#define UNICYCLE_MPC_H

#include "mpc_generated.h" /* UNICYCLE_MPC_MAX_W, _MAX_G, _MAX_P (largest sizes), UNICYCLE_MPC_MAX_INSTANCES */

#ifdef __cplusplus
extern "C" {
#endif

/* return codes of unicycle_mpc_solve */
#define UNICYCLE_MPC_OK 0
#define UNICYCLE_MPC_FAILED 1      /* no optimal QP, an evaluation error (linearise) or a non-finite result */
#define UNICYCLE_MPC_TIME_BUDGET 2 /* done, but slower than the design's wall-clock budget (mpc.time_budget) */
#define UNICYCLE_MPC_NO_MPC 3      /* the variant has no MPC (e.g. empty E_f), or m, p, w or lam is NULL */

typedef struct UnicycleMPC UnicycleMPC;

/* sizes of the variant's NLP; returns 0 when the variant has no MPC (e.g. empty E_f), 1 otherwise */
int unicycle_mpc_dims(int variant, int *n_w, int *n_p, int *n_g);

/* work memory for one solver instance (malloc); NULL when the variant has no MPC, memory is short or
 * UNICYCLE_MPC_MAX_INSTANCES instances of the variant exist.  Creating and freeing instances is not
 * thread-safe (casadi's memory pools are static counters); solves of distinct instances may run in parallel. */
UnicycleMPC *unicycle_mpc_new(int variant);

void unicycle_mpc_free(UnicycleMPC *m);

/* the warm start after a reset, exactly as fmu_src.mpc._MPCBase.reset: w = clip(0, lbx, ubx), lam = 0
 * (arrays of n_w, n_w, n_g doubles; nothing is written for a variant without MPC) */
void unicycle_mpc_reset_warm_start(int variant, double *w, double *lam_x, double *lam_g);

/* one real-time iteration at parameter p from (w, lam_x, lam_g); on success (return 0) they hold the new iterate
 * and the QP's multipliers, on failure (return > 0: UNICYCLE_MPC_FAILED, _TIME_BUDGET, _NO_MPC) they are unchanged
 * (the law then resets its warm start).  Same success rule as the Python rti path (fmu_src.mpc): an optimal QP,
 * every number of w, lam_x, lam_g finite, and within the time budget if there is one. */
int unicycle_mpc_solve(UnicycleMPC *m, const double *p, double *w, double *lam_x, double *lam_g);

/* wall-clock time of the last unicycle_mpc_solve of m, in s (0 before the first, or for m NULL) */
double unicycle_mpc_last_solve_time(const UnicycleMPC *m);

#ifdef __cplusplus
}
#endif

#endif /* UNICYCLE_MPC_H */
