/* The run-time control law of fmu_src/law.py in C99 (see law.h): PaperLaw for the variants paper and
 * paper-published, CorrectedLaw for corrected.  The numbers come from the generated design_constants.h
 * (fmu_src/native/design_header.py), the MPC from mpc.h (fmu_src/native/mpc_codegen.py).
 *
 * Every expression is evaluated in the order the Python law evaluates it (left to right, sums from 0.0, no fused
 * multiply-add: compiled with -ffp-contract=off), with the same libm functions (cos, sin, sqrt, remainder), so
 * that both laws give the same doubles; only mpc_solve_time, a wall-clock measurement, differs. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "design_constants.h"
#include "law.h"

#define PI 0x1.921fb54442d18p+1 /* math.pi */
#define CLIP 1e150              /* the paper predictor is kept within +-CLIP (fmu_src.law.PaperLaw) */
#define INCLUSION_TOL 1e-12     /* tolerance of the inclusion test z_lower <= e <= z_upper */
#define SWITCH_TOL 1e-9         /* an MPC instant is due at t >= next_switch_time - SWITCH_TOL */

static const char *const VARIANT_NAMES[UNICYCLE_N_VARIANTS] = UNICYCLE_VARIANT_NAMES;
static const char *const NUMBER_NAMES[UNICYCLE_N_DESIGN_NUMBERS] = UNICYCLE_DESIGN_NUMBER_NAMES;

/* ------------------------------------------------------------------------------------------ helpers */

/* Python's max(a, b) and min(a, b): the first argument unless the second is greater (smaller) */
static double py_max(double a, double b) { return b > a ? b : a; }
static double py_min(double a, double b) { return b < a ? b : a; }

/* fmu_src.law.norm2: sqrt(a^2 + b^2) as written, scaled by max(|a|, |b|) above 1e150 */
static double norm2(double a, double b)
{
    double m = py_max(fabs(a), fabs(b));
    if (m > 1e150) {
        a = a / m;
        b = b / m;
        return m * sqrt(a * a + b * b);
    }
    return sqrt(a * a + b * b);
}

/* sum_j a[j] x[j], added left to right from 0.0 (fmu_src.law._dot; the zero entries it skips add nothing) */
static double dot(const double *a, const double *x, int n)
{
    double acc = 0.0;
    for (int j = 0; j < n; j++)
        acc += a[j] * x[j];
    return acc;
}

/* the shortest decimal that reads back as x, with ".0" when it would look like an integer, as Python's repr
 * writes most numbers (nan, inf, -inf for the others) */
static void format_double(double x, char *buf, size_t n)
{
    if (isnan(x)) {
        snprintf(buf, n, "nan");
        return;
    }
    if (isinf(x)) {
        snprintf(buf, n, x > 0 ? "inf" : "-inf");
        return;
    }
    for (int digits = 1; digits <= 17; digits++) {
        snprintf(buf, n, "%.*g", digits, x);
        if (strtod(buf, NULL) == x)
            break;
    }
    if (strpbrk(buf, ".e") == NULL && strlen(buf) + 3 <= n)
        strcat(buf, ".0");
}

static void set_error(char *err, size_t n, const char *what, double value, const char *rule)
{
    char num[40];
    if (err == NULL || n == 0)
        return;
    format_double(value, num, sizeof num);
    snprintf(err, n, "%s must be %s, got %s", what, rule, num);
}

/* ------------------------------------------------------------------------------------------ the laws */

/* tracking errors (2) (fmu_src.errors.tracking_errors); the corrected law wraps e1 to (-pi, pi] */
static void tracking_errors(const UnicycleDesign *d, const double pose[3], const double ref[5], double e[3])
{
    double e1 = ref[2] - pose[2];
    if (d->corrected)
        e1 = remainder(e1, 2.0 * PI);
    double c = cos(pose[2]), s = sin(pose[2]);
    double dx = ref[0] - pose[0], dy = ref[1] - pose[1];
    e[0] = e1;
    e[1] = c * dx + s * dy;
    e[2] = c * dy - s * dx;
}

static void positive_negative(const double z[6], double zp[6], double zm[6])
{
    for (int i = 0; i < 6; i++) {
        zp[i] = z[i] > 0.0 ? z[i] : 0.0;
        zm[i] = -z[i] > 0.0 ? -z[i] : 0.0;
    }
}

/* V_z of the switching test (18): (22) on the predictor's z (paper), e'Pe on the measured e (correction 5) */
static double lyapunov(const UnicycleDesign *d, const UnicycleLawState *st, const double e[3])
{
    if (d->corrected) {
        const double (*P)[3] = d->P;
        double e1 = e[0], e2 = e[1], e3 = e[2];
        return P[0][0] * e1 * e1 + P[1][1] * e2 * e2 + P[2][2] * e3 * e3
               + 2.0 * (P[0][1] * e1 * e2 + P[0][2] * e1 * e3 + P[1][2] * e2 * e3);
    }
    double a = 0.0, b = 0.0, c = 0.0;
    for (int i = 0; i < 6; i++) {
        double zi = st->z[i];
        a += d->Pl[0][i] * zi * zi;
        b += d->Pl[1][i] * zi * (zi > 0.0 ? zi : 0.0);
        c += d->Pl[2][i] * zi * (-zi > 0.0 ? -zi : 0.0);
    }
    return a + b - c;
}

/* u0 in feedback mode: (19) on the predictor's z (paper), K e on the measured e (correction 5) */
static void feedback(const UnicycleDesign *d, const UnicycleLawState *st, const double e[3], double u0[2])
{
    if (d->corrected) {
        for (int r = 0; r < 2; r++)
            u0[r] = d->K[r][0] * e[0] + d->K[r][1] * e[1] + d->K[r][2] * e[2];
        return;
    }
    double zp[6], zm[6];
    positive_negative(st->z, zp, zm);
    for (int r = 0; r < 2; r++)
        u0[r] = dot(d->Kl[0][r], st->z, 6) + dot(d->Kl[1][r], zp, 6) + dot(d->Kl[2][r], zm, 6);
}

/* u1 of (13) and its gain zeta: (14) for the paper, correction 6 (previous command, boundary layer) */
static double ismc(const UnicycleDesign *d, const UnicycleLawState *st, const double e[3], const double s[2],
                   double dt, double u1[2])
{
    double sn = norm2(s[0], s[1]);
    if (d->corrected) {
        double v = st->prev_command[0], w = st->prev_command[1];
        double zeta = d->gamma + d->d_max * norm2(w, v) + (1.0 + d->d_max) * fabs(w) * fabs(e[2]);
        double den = py_max(py_max(sn, d->phi_min), zeta * dt);
        u1[0] = -zeta * s[0] / den;
        u1[1] = -zeta * s[1] / den;
        return zeta;
    }
    double zeta = d->gamma + d->F_max + d->A_max * sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
    if (sn == 0.0) {
        u1[0] = 0.0;
        u1[1] = 0.0;
    } else {
        u1[0] = -zeta * s[0] / sn;
        u1[1] = -zeta * s[1] / sn;
    }
    return zeta;
}

/* upper and lower bound of sum_j a_j e_j over lo <= e <= hi (fmu_src.law._bounds) */
static void row_bounds(const double a[3], const double lo[3], const double hi[3], double *up, double *dn)
{
    double u = 0.0, l = 0.0;
    for (int j = 0; j < 3; j++) {
        if (a[j] > 0) {
            u += a[j] * hi[j];
            l += a[j] * lo[j];
        } else {
            u += a[j] * lo[j];
            l += a[j] * hi[j];
        }
    }
    *up = u;
    *dn = l;
}

/* one Euler step of the interval predictor: (17) summed over the vertices and clipped (paper), the A0 part
 * bounded as in (17) plus the max/min over the vertices A_tilde (correction 4) */
static void advance_predictor(const UnicycleDesign *d, UnicycleLawState *st, const double u0[2], double dt)
{
    double *z = st->z, next[6];
    if (!d->corrected) {
        double zp[6], zm[6];
        positive_negative(z, zp, zm);
        for (int i = 0; i < 6; i++) {
            double dz = dot(d->A0c[i], z, 6) + dot(d->A1c[i], zp, 6) + dot(d->A2c[i], zm, 6) + dot(d->Bc[i], u0, 2);
            double zi = z[i] + dt * dz;
            next[i] = zi < -CLIP ? -CLIP : zi > CLIP ? CLIP : zi;
        }
    } else {
        const double *lo = z, *hi = z + 3;
        for (int i = 0; i < 3; i++) {
            double up, dn;
            row_bounds(d->A0[i], lo, hi, &up, &dn);
            int uncertain = 0;
            for (int k = 0; k < d->n_vertices; k++)
                for (int j = 0; j < 3; j++)
                    uncertain |= d->A_tilde[k][i][j] != 0.0;
            if (uncertain) {
                double max_up = 0.0, min_dn = 0.0;
                for (int k = 0; k < d->n_vertices; k++) {
                    double vu, vd;
                    row_bounds(d->A_tilde[k][i], lo, hi, &vu, &vd);
                    max_up = k == 0 ? vu : py_max(max_up, vu);
                    min_dn = k == 0 ? vd : py_min(min_dn, vd);
                }
                up += max_up;
                dn += min_dn;
            }
            double bu = i < 2 ? u0[i] : 0.0;
            next[i] = lo[i] + dt * (dn + bu);
            next[i + 3] = hi[i] + dt * (up + bu);
        }
    }
    memcpy(z, next, sizeof next);
}

static void reset_warm_start(const UnicycleLaw *law, UnicycleLawState *st)
{
    if (UNICYCLE_DESIGNS[law->variant].has_mpc)
        unicycle_mpc_reset_warm_start(law->variant, st->mpc_w, st->mpc_lam_x, st->mpc_lam_g);
}

/* an MPC instant: solve and hold u0 over [t_i, t_i + h); a failed solve (its warm start forgotten, as
 * fmu_src.mpc does) or a variant without MPC (empty E_f: counted as infeasible) gives the state feedback */
static void mpc_instant(const UnicycleLaw *law, UnicycleLawState *st, const double e[3], const double ref[5])
{
    const UnicycleDesign *d = &UNICYCLE_DESIGNS[law->variant];
    st->mpc_calls++;
    if (!d->has_mpc) {
        st->mpc_failures++;
        st->mpc_status = UNICYCLE_MPC_STATUS_INFEASIBLE_EMPTY_TERMINAL_SET;
        st->mpc_solve_time = 0.0;
        st->mode = UNICYCLE_MODE_FEEDBACK;
        return;
    }
    double p[8];
    if (d->corrected) {
        memcpy(p, e, 3 * sizeof *p);       /* SlidingMPC: e, x_d, y_d, theta_d, v_d, w_d */
        memcpy(p + 3, ref, 5 * sizeof *p);
    } else {
        memcpy(p, st->z, 6 * sizeof *p);   /* IntervalMPC: z */
    }
    /* the wrapper measures the solve (CLOCK_MONOTONIC) and applies the design's time budget */
    int rc = unicycle_mpc_solve(law->mpc, p, st->mpc_w, st->mpc_lam_x, st->mpc_lam_g);
    st->mpc_solve_time = unicycle_mpc_last_solve_time(law->mpc);
    if (rc == UNICYCLE_MPC_OK) {
        st->mpc_status = UNICYCLE_MPC_STATUS_SOLVED;
        st->u0_hold[0] = st->mpc_w[0];
        st->u0_hold[1] = st->mpc_w[1];
    } else {
        st->mpc_failures++;
        st->mpc_status = UNICYCLE_MPC_STATUS_FAILED;
        st->mode = UNICYCLE_MODE_FEEDBACK;
        reset_warm_start(law, st);
    }
}

/* switching instant t_i (18): the corrected law first restarts the interval from the measured e, rows 1-2
 * widened by |s| + 2 phi_min (correction 4); state feedback if V_z <= threshold, else the MPC */
static void switching_instant(const UnicycleLaw *law, UnicycleLawState *st, const double e[3], const double s[2],
                              const double ref[5])
{
    const UnicycleDesign *d = &UNICYCLE_DESIGNS[law->variant];
    if (d->corrected) {
        double wid[3] = {fabs(s[0]) + 2.0 * d->phi_min, fabs(s[1]) + 2.0 * d->phi_min, 0.0};
        for (int i = 0; i < 3; i++) {
            st->z[i] = e[i] - wid[i];
            st->z[i + 3] = e[i] + wid[i];
        }
    }
    if (d->has_threshold && lyapunov(d, st, e) <= d->threshold) {
        st->mode = UNICYCLE_MODE_FEEDBACK;
        return;
    }
    st->mode = UNICYCLE_MODE_MPC;
    mpc_instant(law, st, e, ref);
}

/* ------------------------------------------------------------------------------------------ interface */

int unicycle_variant_index(const char *name)
{
    if (name == NULL)
        return -1;
    for (int v = 0; v < UNICYCLE_N_VARIANTS; v++)
        if (strcmp(name, VARIANT_NAMES[v]) == 0)
            return v;
    return -1;
}

int unicycle_law_init(UnicycleLaw *law, int variant, char *err, size_t n)
{
    if (law == NULL) {
        if (err != NULL && n > 0)
            snprintf(err, n, "law is NULL");
        return 1;
    }
    memset(law, 0, sizeof *law);
    if (variant < 0 || variant >= UNICYCLE_N_VARIANTS) {
        if (err != NULL && n > 0)
            snprintf(err, n, "variant must be 0 to %d (" UNICYCLE_VARIANT_LIST "), got %d",
                     UNICYCLE_N_VARIANTS - 1, variant);
        return 1;
    }
    law->variant = variant;
    if (UNICYCLE_DESIGNS[variant].has_mpc) {
        int n_w = 0, n_p = 0, n_g = 0;
        if (!unicycle_mpc_dims(variant, &n_w, &n_p, &n_g) || n_w < 2 || n_w > UNICYCLE_MPC_MAX_W
            || n_g > UNICYCLE_MPC_MAX_G || n_p != (UNICYCLE_DESIGNS[variant].corrected ? 8 : 6)) {
            if (err != NULL && n > 0)
                snprintf(err, n, "variant %s: the generated MPC does not fit its design (n_w %d, n_p %d, n_g %d)",
                         VARIANT_NAMES[variant], n_w, n_p, n_g);
            return 1;
        }
        law->mpc = unicycle_mpc_new(variant);
        if (law->mpc == NULL) {
            if (err != NULL && n > 0)
                snprintf(err, n, "variant %s: no memory for the MPC solver", VARIANT_NAMES[variant]);
            return 1;
        }
    }
    unicycle_law_reset(law);
    return 0;
}

void unicycle_law_reset(UnicycleLaw *law)
{
    if (law == NULL || law->variant < 0 || law->variant >= UNICYCLE_N_VARIANTS)
        return;
    UnicycleLawState *st = &law->state;
    memset(st, 0, sizeof *st);
    memcpy(st->z, UNICYCLE_DESIGNS[law->variant].z0, sizeof st->z);
    st->mode = UNICYCLE_MODE_MPC;
    st->mpc_status = UNICYCLE_MPC_STATUS_NONE;
    reset_warm_start(law, st);
}

void unicycle_law_free(UnicycleLaw *law)
{
    if (law == NULL)
        return;
    unicycle_mpc_free(law->mpc);
    law->mpc = NULL;
}

int unicycle_law_step(UnicycleLaw *law, double t, const double pose[3], const double ref[5], double dt,
                      double *v, double *omega, double diag[UNICYCLE_N_DIAGNOSTICS], char *err, size_t n)
{
    static const char *const names[10] = {"t", "dt", "x", "y", "theta", "x_d", "y_d", "theta_d", "v_d", "omega_d"};
    if (law == NULL || pose == NULL || ref == NULL || v == NULL || omega == NULL || diag == NULL) {
        if (err != NULL && n > 0)
            snprintf(err, n, "unicycle_law_step: a NULL argument");
        return 1;
    }
    if (law->variant < 0 || law->variant >= UNICYCLE_N_VARIANTS) {
        if (err != NULL && n > 0)
            snprintf(err, n, "unicycle_law_step: the law is not initialised");
        return 1;
    }
    const double in[10] = {t, dt, pose[0], pose[1], pose[2], ref[0], ref[1], ref[2], ref[3], ref[4]};
    for (int i = 0; i < 10; i++) {
        if (!isfinite(in[i])) {
            set_error(err, n, names[i], in[i], "finite");
            return 2;
        }
    }
    if (!(dt > 0.0)) {
        set_error(err, n, "dt", dt, "> 0");
        return 2;
    }

    const UnicycleDesign *d = &UNICYCLE_DESIGNS[law->variant];
    UnicycleLawState *st = &law->state;
    double e[3];
    tracking_errors(d, pose, ref, e);
    if (!st->started) {
        st->started = 1;
        memcpy(st->e0, e, sizeof st->e0);
        st->next_switch_time = t;
    }
    double *I = st->integral;
    /* (11): G e - G e(0) - int G [A0 e + B u0], G = B' */
    double s[2] = {e[0] - st->e0[0] - I[0], e[1] - st->e0[1] - I[1]};

    if (t >= st->next_switch_time - SWITCH_TOL) {
        st->next_switch_time += d->h;
        switching_instant(law, st, e, s, ref);
    }
    double u0[2], u1[2];
    if (st->mode == UNICYCLE_MODE_FEEDBACK)
        feedback(d, st, e, u0);
    else
        memcpy(u0, st->u0_hold, sizeof u0);
    double zeta = ismc(d, st, e, s, dt, u1);

    double tau1 = u0[0] + u1[0], tau2 = u0[1] + u1[1];
    double w = ref[4] - tau1;               /* (5a) */
    double vv = ref[3] * cos(e[0]) - tau2;  /* (5b) */
    int sat_w = !(d->w_lo <= w && w <= d->w_hi), sat_v = !(d->v_lo <= vv && vv <= d->v_hi);
    w = py_min(py_max(w, d->w_lo), d->w_hi);
    vv = py_min(py_max(vv, d->v_lo), d->v_hi);

    int included = 1;
    for (int i = 0; i < 3; i++)
        included &= st->z[i] - INCLUSION_TOL <= e[i] && e[i] <= st->z[i + 3] + INCLUSION_TOL;
    double out[UNICYCLE_N_DIAGNOSTICS] = {
        [UNICYCLE_DIAG_E1] = e[0], [UNICYCLE_DIAG_E2] = e[1], [UNICYCLE_DIAG_E3] = e[2],
        [UNICYCLE_DIAG_S_NORM] = norm2(s[0], s[1]), [UNICYCLE_DIAG_U0_1] = u0[0], [UNICYCLE_DIAG_U0_2] = u0[1],
        [UNICYCLE_DIAG_U1_1] = u1[0], [UNICYCLE_DIAG_U1_2] = u1[1], [UNICYCLE_DIAG_ZETA] = zeta,
        [UNICYCLE_DIAG_MODE] = (double)st->mode, [UNICYCLE_DIAG_V_Z] = lyapunov(d, st, e),
        [UNICYCLE_DIAG_MPC_STATUS] = (double)st->mpc_status, [UNICYCLE_DIAG_MPC_SOLVE_TIME] = st->mpc_solve_time,
        [UNICYCLE_DIAG_MPC_CALLS] = (double)st->mpc_calls, [UNICYCLE_DIAG_MPC_FAILURES] = (double)st->mpc_failures,
        [UNICYCLE_DIAG_SATURATED_V] = (double)sat_v, [UNICYCLE_DIAG_SATURATED_OMEGA] = (double)sat_w,
        [UNICYCLE_DIAG_Z_LOWER_1] = st->z[0], [UNICYCLE_DIAG_Z_LOWER_2] = st->z[1],
        [UNICYCLE_DIAG_Z_LOWER_3] = st->z[2], [UNICYCLE_DIAG_Z_UPPER_1] = st->z[3],
        [UNICYCLE_DIAG_Z_UPPER_2] = st->z[4], [UNICYCLE_DIAG_Z_UPPER_3] = st->z[5],
        [UNICYCLE_DIAG_INCLUDED] = (double)included,
    };
    memcpy(diag, out, sizeof out);

    /* integrators to t + dt (explicit Euler, as the plant) */
    const double (*A0)[3] = d->A0;
    I[0] += dt * (A0[0][0] * e[0] + A0[0][1] * e[1] + A0[0][2] * e[2] + u0[0]);
    I[1] += dt * (A0[1][0] * e[0] + A0[1][1] * e[1] + A0[1][2] * e[2] + u0[1]);
    advance_predictor(d, st, u0, dt);
    st->prev_command[0] = vv;
    st->prev_command[1] = w;
    *v = vv;
    *omega = w;
    return 0;
}

size_t unicycle_law_size(void) { return sizeof(UnicycleLaw); }

size_t unicycle_law_state_size(void) { return sizeof(UnicycleLawState); }

void unicycle_law_save(const UnicycleLaw *law, UnicycleLawState *out)
{
    if (law != NULL && out != NULL)
        memcpy(out, &law->state, sizeof *out);
}

static int all_finite(const double *x, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (!isfinite(x[i]))
            return 0;
    return 1;
}

int unicycle_law_restore(UnicycleLaw *law, const UnicycleLawState *in, char *err, size_t n)
{
    const char *bad = NULL;
    if (law == NULL || in == NULL)
        bad = "a NULL argument";
    else if ((in->started != 0 && in->started != 1) || in->pad_ != 0)
        bad = "a flag out of range";
    else if (in->mode != UNICYCLE_MODE_FEEDBACK && in->mode != UNICYCLE_MODE_MPC)
        bad = "a mode out of range";
    else if (in->mpc_status < UNICYCLE_MPC_STATUS_MIN || in->mpc_status > UNICYCLE_MPC_STATUS_MAX)
        bad = "an MPC status out of range";
    else if (in->mpc_calls < 0 || in->mpc_failures < 0 || in->mpc_failures > in->mpc_calls)
        bad = "MPC counters that do not add up";
    else if (!all_finite(in->e0, 3) || !all_finite(in->integral, 2) || !all_finite(in->z, 6)
             || !all_finite(in->u0_hold, 2) || !all_finite(&in->next_switch_time, 1)
             || !all_finite(in->prev_command, 2) || !all_finite(&in->mpc_solve_time, 1)
             || !all_finite(in->mpc_w, UNICYCLE_MPC_MAX_W) || !all_finite(in->mpc_lam_x, UNICYCLE_MPC_MAX_W)
             || !all_finite(in->mpc_lam_g, UNICYCLE_MPC_MAX_G))
        bad = "a number that is not finite";
    if (bad != NULL) {
        if (err != NULL && n > 0)
            snprintf(err, n, "not a state of the law: %s", bad);
        return 1;
    }
    memcpy(&law->state, in, sizeof *in);
    return 0;
}

double unicycle_design_number(int variant, const char *name)
{
    if (variant < 0 || variant >= UNICYCLE_N_VARIANTS || name == NULL)
        return NAN;
    for (int i = 0; i < UNICYCLE_N_DESIGN_NUMBERS; i++)
        if (strcmp(name, NUMBER_NAMES[i]) == 0)
            return UNICYCLE_DESIGNS[variant].numbers[i];
    return NAN;
}

int unicycle_design_verified(int variant)
{
    return variant >= 0 && variant < UNICYCLE_N_VARIANTS && UNICYCLE_DESIGNS[variant].verified;
}

int unicycle_design_allowed_unverified(int variant)
{
    return variant >= 0 && variant < UNICYCLE_N_VARIANTS && UNICYCLE_DESIGNS[variant].allowed_unverified;
}

const char *unicycle_design_failed_checks(int variant)
{
    return variant >= 0 && variant < UNICYCLE_N_VARIANTS ? UNICYCLE_DESIGNS[variant].failed_checks : "";
}
