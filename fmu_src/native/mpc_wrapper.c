/* The MPC of mpc.h on top of the casadi-generated sqpmethod + qrqp solvers.
 *
 * Everything per variant (sizes, the bounds lbx, ubx, lbg, ubg as exact doubles, the time budget, the generated
 * entry points) comes from the table unicycle_mpc_variants of mpc_generated.h, written at build time by
 * fmu_src/native/mpc_codegen.py together with the generated solver (whose return value it patches to tell
 * convergence, 0, from the iteration cap, 2, and any other stop, 1).  This file holds no number of a design.
 *
 * Not thread-safe when instances are created or freed concurrently (the generated code's memory pool is a plain
 * static counter); solves of distinct instances may run in parallel.  The generated incref/decref are not used:
 * decref to zero resets the pool's counter while released slots stay on its free list, so that two instances would
 * then share one slot (and the free list could overflow); the pool's memory is static, nothing is left to free.
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime */

#include <math.h>
#include <stdlib.h>
#include <time.h>

#include "unicycle_mpc_casadi.h"

/* one variant's NLP and its generated solver; has_mpc = 0: no MPC, every other field is zero */
typedef struct {
    int has_mpc;
    int n_w, n_p, n_g;
    const double *lbx, *ubx, *lbg, *ubg;
    double time_budget_s; /* 0: no budget */
    int (*solve)(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem);
    int (*work)(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);
    int (*checkout)(void);
    void (*release)(int mem);
} UnicycleMPCVariant;

#define UNICYCLE_MPC_TABLES /* mpc_generated.h defines unicycle_mpc_variants[UNICYCLE_MPC_N_VARIANTS] */
#include "mpc.h"

struct UnicycleMPC {
    const UnicycleMPCVariant *v;
    int mem;
    double last_solve_time;
    const casadi_real **arg;
    casadi_real **res;
    casadi_int *iw;
    casadi_real *work;
    /* outputs, copied to the caller's arrays only on success */
    double x[UNICYCLE_MPC_MAX_W], lam_x[UNICYCLE_MPC_MAX_W], lam_g[UNICYCLE_MPC_MAX_G], g[UNICYCLE_MPC_MAX_G];
    double lam_p[UNICYCLE_MPC_MAX_P], f;
};

static const UnicycleMPCVariant *variant_of(int variant) {
    if (variant < 0 || variant >= UNICYCLE_MPC_N_VARIANTS || !unicycle_mpc_variants[variant].has_mpc) return NULL;
    return &unicycle_mpc_variants[variant];
}

int unicycle_mpc_dims(int variant, int *n_w, int *n_p, int *n_g) {
    const UnicycleMPCVariant *v = variant_of(variant);
    if (n_w) *n_w = v ? v->n_w : 0;
    if (n_p) *n_p = v ? v->n_p : 0;
    if (n_g) *n_g = v ? v->n_g : 0;
    return v != NULL;
}

UnicycleMPC *unicycle_mpc_new(int variant) {
    const UnicycleMPCVariant *v = variant_of(variant);
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    UnicycleMPC *m;
    if (!v || v->work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return NULL;
    m = (UnicycleMPC *)calloc(1, sizeof *m);
    if (!m) return NULL;
    m->v = v;
    m->arg = (const casadi_real **)calloc((size_t)sz_arg + 1, sizeof *m->arg);
    m->res = (casadi_real **)calloc((size_t)sz_res + 1, sizeof *m->res);
    m->iw = (casadi_int *)calloc((size_t)sz_iw + 1, sizeof *m->iw);
    m->work = (casadi_real *)calloc((size_t)sz_w + 1, sizeof *m->work);
    m->mem = (m->arg && m->res && m->iw && m->work) ? v->checkout() : -1;
    if (m->mem < 0) {
        free(m->arg);
        free(m->res);
        free(m->iw);
        free(m->work);
        free(m);
        return NULL;
    }
    return m;
}

void unicycle_mpc_free(UnicycleMPC *m) {
    if (!m) return;
    m->v->release(m->mem);
    free(m->arg);
    free(m->res);
    free(m->iw);
    free(m->work);
    free(m);
}

void unicycle_mpc_reset_warm_start(int variant, double *w, double *lam_x, double *lam_g) {
    const UnicycleMPCVariant *v = variant_of(variant);
    int i;
    if (!v) return;
    for (i = 0; i < v->n_w; i++) {
        /* numpy.clip(0, lbx, ubx) = min(max(0, lbx), ubx) */
        double x = v->lbx[i] > 0.0 ? v->lbx[i] : 0.0;
        if (w) w[i] = x > v->ubx[i] ? v->ubx[i] : x;
        if (lam_x) lam_x[i] = 0.0;
    }
    if (lam_g)
        for (i = 0; i < v->n_g; i++) lam_g[i] = 0.0;
}

static int all_finite(const double *x, int n) {
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(x[i])) return 0;
    return 1;
}

static double now_s(void) {
    struct timespec ts;
    if (clock_gettime(CLOCK_MONOTONIC, &ts) != 0) return 0.0;
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int unicycle_mpc_solve(UnicycleMPC *m, const double *p, double *w, double *lam_x, double *lam_g) {
    const UnicycleMPCVariant *v;
    double t0;
    int ret, i;
    if (!m || !p || !w || !lam_x || !lam_g) return UNICYCLE_MPC_NO_MPC;
    v = m->v;
    /* inputs: x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0; outputs: x, f, g, lam_x, lam_g, lam_p */
    m->arg[0] = w;
    m->arg[1] = p;
    m->arg[2] = v->lbx;
    m->arg[3] = v->ubx;
    m->arg[4] = v->lbg;
    m->arg[5] = v->ubg;
    m->arg[6] = lam_x;
    m->arg[7] = lam_g;
    m->res[0] = m->x;
    m->res[1] = &m->f;
    m->res[2] = m->g;
    m->res[3] = m->lam_x;
    m->res[4] = m->lam_g;
    m->res[5] = m->lam_p;
    t0 = now_s();
    ret = v->solve(m->arg, m->res, m->iw, m->work, m->mem);
    m->last_solve_time = now_s() - t0;
    if (ret == 2) return UNICYCLE_MPC_ITERATION_CAP;
    if (ret != 0 || !all_finite(m->x, v->n_w) || !all_finite(m->lam_x, v->n_w) || !all_finite(m->lam_g, v->n_g))
        return UNICYCLE_MPC_FAILED;
    if (v->time_budget_s > 0.0 && m->last_solve_time > v->time_budget_s) return UNICYCLE_MPC_TIME_BUDGET;
    for (i = 0; i < v->n_w; i++) {
        w[i] = m->x[i];
        lam_x[i] = m->lam_x[i];
    }
    for (i = 0; i < v->n_g; i++) lam_g[i] = m->lam_g[i];
    return UNICYCLE_MPC_OK;
}

double unicycle_mpc_last_solve_time(const UnicycleMPC *m) {
    return m ? m->last_solve_time : 0.0;
}
