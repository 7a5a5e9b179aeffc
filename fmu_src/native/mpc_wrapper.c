/* The MPC of mpc.h: UNICYCLE_MPC_ITERATIONS real-time SQP iterations per solve (fmu_src.mpc.RealTimeIteration) on
 * top of the casadi-generated functions linearise and qp of each variant.
 *
 * Everything per variant (sizes, the bounds lbx, ubx as exact doubles for the warm-start reset, the time budget,
 * the generated entry points) comes from the table unicycle_mpc_variants of mpc_generated.h, written at build time
 * by fmu_src/native/mpc_codegen.py together with the generated functions.  This file holds no number of a design.
 *
 * An iteration: linearise(w, p, lam_g) gives the QP (H, grad f, J_g and the bounds of dw), which must be well posed
 * (finite data, no NaN or wrong-signed infinite bound: mpc.well_posed); qp solves it (DAQP,
 * cold start; its generated function returns non-zero when DAQP does not report an optimum); the new iterate is
 * w + dw with the QP's multipliers, accepted when every number is finite, exactly as RealTimeIteration.iterate;
 * a failure in any iteration fails the solve, the caller's arrays unchanged.
 *
 * Not thread-safe when instances are created or freed concurrently (the generated code's memory pools are plain
 * static counters); solves of distinct instances may run in parallel.  The generated incref/decref are not used:
 * decref to zero resets a pool's counter while released slots stay on its free list, so that two instances would
 * then share one slot; the pools' memory is static, nothing is left to free.
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime */

#include <math.h>
#include <stdlib.h>
#include <time.h>

#include "unicycle_mpc_casadi.h"

/* one generated casadi function */
typedef struct {
    int (*eval)(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem);
    int (*work)(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);
    int (*checkout)(void);
    void (*release)(int mem);
} UnicycleCasadiFunction;

/* one variant's NLP and its real-time iteration; has_mpc = 0: no MPC, every other field is zero */
typedef struct {
    int has_mpc;
    int n_w, n_p, n_g;
    int nnz_h, nnz_a;     /* non-zeros of the QP's H and A as linearise gives them */
    const double *lbx, *ubx;
    double time_budget_s; /* 0: no budget */
    UnicycleCasadiFunction linearise, qp;
} UnicycleMPCVariant;

#define UNICYCLE_MPC_TABLES /* mpc_generated.h defines unicycle_mpc_variants[UNICYCLE_MPC_N_VARIANTS] */
#include "mpc.h"

/* the QP of one step, as linearise writes it and qp reads it */
enum { QP_H, QP_G, QP_A, QP_LBX, QP_UBX, QP_LBA, QP_UBA, QP_N_PARTS };

struct UnicycleMPC {
    const UnicycleMPCVariant *v;
    int mem_linearise, mem_qp;
    double last_solve_time;
    /* work memory, sized for the larger of the two functions */
    const casadi_real **arg;
    casadi_real **res;
    casadi_int *iw;
    casadi_real *work;
    double *qp[QP_N_PARTS]; /* the QP's data */
    double *dw, *lam_x, *lam_a, cost; /* the QP's solution */
    double *w, *lam_x0, *lam_g0;      /* the current iterate and multipliers */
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

static casadi_int larger(casadi_int a, casadi_int b) {
    return a > b ? a : b;
}

static void release_all(UnicycleMPC *m) {
    int i;
    if (m->mem_linearise >= 0) m->v->linearise.release(m->mem_linearise);
    if (m->mem_qp >= 0) m->v->qp.release(m->mem_qp);
    free(m->arg);
    free(m->res);
    free(m->iw);
    free(m->work);
    for (i = 0; i < QP_N_PARTS; i++) free(m->qp[i]);
    free(m->dw);
    free(m->lam_x);
    free(m->lam_a);
    free(m->w);
    free(m->lam_x0);
    free(m->lam_g0);
    free(m);
}

UnicycleMPC *unicycle_mpc_new(int variant) {
    const UnicycleMPCVariant *v = variant_of(variant);
    casadi_int a1, r1, i1, w1, a2, r2, i2, w2;
    int sizes[QP_N_PARTS], i, ok;
    UnicycleMPC *m;
    if (!v || v->linearise.work(&a1, &r1, &i1, &w1) || v->qp.work(&a2, &r2, &i2, &w2)) return NULL;
    m = (UnicycleMPC *)calloc(1, sizeof *m);
    if (!m) return NULL;
    m->v = v;
    m->mem_linearise = m->mem_qp = -1;
    sizes[QP_H] = v->nnz_h;
    sizes[QP_G] = sizes[QP_LBX] = sizes[QP_UBX] = v->n_w;
    sizes[QP_A] = v->nnz_a;
    sizes[QP_LBA] = sizes[QP_UBA] = v->n_g;
    m->arg = (const casadi_real **)calloc((size_t)larger(a1, a2) + 1, sizeof *m->arg);
    m->res = (casadi_real **)calloc((size_t)larger(r1, r2) + 1, sizeof *m->res);
    m->iw = (casadi_int *)calloc((size_t)larger(i1, i2) + 1, sizeof *m->iw);
    m->work = (casadi_real *)calloc((size_t)larger(w1, w2) + 1, sizeof *m->work);
    ok = m->arg && m->res && m->iw && m->work;
    for (i = 0; i < QP_N_PARTS; i++) ok = (m->qp[i] = (double *)calloc((size_t)sizes[i] + 1, sizeof(double))) && ok;
    m->dw = (double *)calloc((size_t)v->n_w + 1, sizeof(double));
    m->lam_x = (double *)calloc((size_t)v->n_w + 1, sizeof(double));
    m->lam_a = (double *)calloc((size_t)v->n_g + 1, sizeof(double));
    m->w = (double *)calloc((size_t)v->n_w + 1, sizeof(double));
    m->lam_x0 = (double *)calloc((size_t)v->n_w + 1, sizeof(double));
    m->lam_g0 = (double *)calloc((size_t)v->n_g + 1, sizeof(double));
    ok = ok && m->dw && m->lam_x && m->lam_a && m->w && m->lam_x0 && m->lam_g0;
    if (ok) m->mem_linearise = v->linearise.checkout();
    if (ok && m->mem_linearise >= 0) m->mem_qp = v->qp.checkout();
    if (!ok || m->mem_linearise < 0 || m->mem_qp < 0) {
        release_all(m);
        return NULL;
    }
    return m;
}

void unicycle_mpc_free(UnicycleMPC *m) {
    if (m) release_all(m);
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

/* every bound of n not NaN, and not +inf when a lower bound, not -inf when an upper one */
static int bounds_ok(const double *x, int n, int lower) {
    int i;
    for (i = 0; i < n; i++)
        if (isnan(x[i]) || x[i] == (lower ? INFINITY : -INFINITY)) return 0;
    return 1;
}

/* the linearisation in m->qp is a QP: H, grad f, J_g finite, the bounds as bounds_ok (mpc.well_posed) */
static int well_posed(const UnicycleMPC *m) {
    const UnicycleMPCVariant *v = m->v;
    return all_finite(m->qp[QP_H], v->nnz_h) && all_finite(m->qp[QP_G], v->n_w) && all_finite(m->qp[QP_A], v->nnz_a)
        && bounds_ok(m->qp[QP_LBX], v->n_w, 1) && bounds_ok(m->qp[QP_UBX], v->n_w, 0)
        && bounds_ok(m->qp[QP_LBA], v->n_g, 1) && bounds_ok(m->qp[QP_UBA], v->n_g, 0);
}

/* one of the solve's SQP iterations, from (w, lam_x, lam_g) into m->dw, m->lam_x, m->lam_a: 0 done, 1 an evaluation error or no
 * optimal QP */
static int iterate(UnicycleMPC *m, const double *p, const double *w, const double *lam_x, const double *lam_g) {
    const UnicycleMPCVariant *v = m->v;
    int i;
    /* linearise: w, p, lam_g -> h, g, a, lbx, ubx, lba, uba */
    m->arg[0] = w;
    m->arg[1] = p;
    m->arg[2] = lam_g;
    for (i = 0; i < QP_N_PARTS; i++) m->res[i] = m->qp[i];
    if (v->linearise.eval(m->arg, m->res, m->iw, m->work, m->mem_linearise)) return 1;
    if (!well_posed(m)) return 1;
    /* qp: h, g, a, lba, uba, lbx, ubx, x0 (0), lam_x0, lam_a0, q, p -> x, cost, lam_a, lam_x */
    m->arg[0] = m->qp[QP_H];
    m->arg[1] = m->qp[QP_G];
    m->arg[2] = m->qp[QP_A];
    m->arg[3] = m->qp[QP_LBA];
    m->arg[4] = m->qp[QP_UBA];
    m->arg[5] = m->qp[QP_LBX];
    m->arg[6] = m->qp[QP_UBX];
    m->arg[7] = NULL;
    m->arg[8] = lam_x;
    m->arg[9] = lam_g;
    m->arg[10] = NULL;
    m->arg[11] = NULL;
    m->res[0] = m->dw;
    m->res[1] = &m->cost;
    m->res[2] = m->lam_a;
    m->res[3] = m->lam_x;
    return v->qp.eval(m->arg, m->res, m->iw, m->work, m->mem_qp) != 0;
}

int unicycle_mpc_solve(UnicycleMPC *m, const double *p, double *w, double *lam_x, double *lam_g) {
    const UnicycleMPCVariant *v;
    double t0;
    int failed = 0, k, i;
    if (!m || !p || !w || !lam_x || !lam_g) return UNICYCLE_MPC_NO_MPC;
    v = m->v;
    t0 = now_s();
    /* UNICYCLE_MPC_ITERATIONS iterations from (w, lam_x, lam_g), each from the last (RealTimeIteration.step) */
    for (i = 0; i < v->n_w; i++) {
        m->w[i] = w[i];
        m->lam_x0[i] = lam_x[i];
    }
    for (i = 0; i < v->n_g; i++) m->lam_g0[i] = lam_g[i];
    for (k = 0; k < UNICYCLE_MPC_ITERATIONS && !failed; k++) {
        failed = iterate(m, p, m->w, m->lam_x0, m->lam_g0);
        if (!failed) {
            for (i = 0; i < v->n_w; i++) m->w[i] = m->w[i] + m->dw[i]; /* the new iterate */
            failed = !all_finite(m->w, v->n_w) || !all_finite(m->lam_x, v->n_w) || !all_finite(m->lam_a, v->n_g);
        }
        if (!failed) {
            for (i = 0; i < v->n_w; i++) m->lam_x0[i] = m->lam_x[i];
            for (i = 0; i < v->n_g; i++) m->lam_g0[i] = m->lam_a[i];
        }
    }
    m->last_solve_time = now_s() - t0;
    if (failed) return UNICYCLE_MPC_FAILED;
    if (v->time_budget_s > 0.0 && m->last_solve_time > v->time_budget_s) return UNICYCLE_MPC_TIME_BUDGET;
    for (i = 0; i < v->n_w; i++) {
        w[i] = m->w[i];
        lam_x[i] = m->lam_x0[i];
    }
    for (i = 0; i < v->n_g; i++) lam_g[i] = m->lam_g0[i];
    return UNICYCLE_MPC_OK;
}

double unicycle_mpc_last_solve_time(const UnicycleMPC *m) {
    return m ? m->last_solve_time : 0.0;
}
