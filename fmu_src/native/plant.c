/* Native plant FMU: the perturbed unicycle (1), theta' = (1 + d1) omega, x' = (1 + d2) cos(theta) v,
 * y' = (1 + d2) sin(theta) v, integrated exactly as plant_model.UnicyclePlant (explicit Euler or classical RK4 with
 * internal sub-steps, (v, omega) held over a step), with the perturbation profiles of plant_model.perturbations:
 * constant, sinusoid a + b sin(w t + phi), and piecewise-constant random (the SplitMix64 draw of
 * plant_model.perturbations._uniform).  Variables: fmu_src.interface.PLANT_MODEL, generated into model_variables.h;
 * the perturbation kinds: unicycle_interface.h (fmu_src/native/interface_header.py). */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "fmi2_layer.h"
#include "model_variables.h"
#include "unicycle_interface.h"

/* UNICYCLE_PERTURBATION_<KIND>: the index of a kind in the names of unicycle_interface.h */
static const char *const KINDS[UNICYCLE_N_PERTURBATION_KINDS] = UNICYCLE_PERTURBATION_KIND_NAMES;

typedef struct {
    int kind;
    double value, offset, amplitude, frequency, phase, low, high, hold;
    uint64_t seed;
} Profile;

typedef struct {
    Profile d[2];
    int rk4;
    int substeps;
    double pose[3]; /* x, y, theta: the state */
} Plant;

/* SplitMix64's output function */
static uint64_t finalise(uint64_t z) {
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

#define GAMMA 0x9E3779B97F4A7C15ull

/* the k-th uniform draw in [0, 1) of the stream of `seed` (plant_model.perturbations._uniform) */
static double uniform(uint64_t seed, uint64_t k) {
    uint64_t start = finalise(seed + GAMMA);
    return (double)(finalise(start + (k + 1) * GAMMA) >> 11) * 0x1.0p-53;
}

static double profile_at(const Profile *p, double t) {
    double q;
    switch (p->kind) {
    case UNICYCLE_PERTURBATION_CONSTANT: return p->value;
    case UNICYCLE_PERTURBATION_SINUSOID: return p->offset + p->amplitude * sin(p->frequency * t + p->phase);
    default:
        q = floor(t / p->hold);
        if (!isfinite(q)) return NAN; /* t / hold beyond the floats: no interval index (the step is refused) */
        if (q < 0.0) q = 0.0;
        /* k modulo 2^64, exactly as the Python integer (fmod is exact) */
        return p->low + (p->high - p->low) * uniform(p->seed, (uint64_t)fmod(q, 18446744073709551616.0));
    }
}

/* the interval a profile spans (plant_model.perturbations bounds()) */
static void profile_bounds(const Profile *p, double *lo, double *hi) {
    switch (p->kind) {
    case UNICYCLE_PERTURBATION_CONSTANT: *lo = *hi = p->value; return;
    case UNICYCLE_PERTURBATION_SINUSOID:
        if (p->frequency == 0.0) {
            *lo = *hi = p->offset + p->amplitude * sin(p->phase);
        } else {
            *lo = p->offset - fabs(p->amplitude);
            *hi = p->offset + fabs(p->amplitude);
        }
        return;
    default: *lo = p->low; *hi = p->high;
    }
}

static int kind_index(const char *name) {
    int k;
    for (k = 0; k < UNICYCLE_N_PERTURBATION_KINDS; k++)
        if (strcmp(name, KINDS[k]) == 0) return k;
    return -1;
}

#define PROFILE_VRS(i) \
    {VR_d##i##_kind, VR_d##i##_value, VR_d##i##_offset, VR_d##i##_amplitude, VR_d##i##_frequency, \
     VR_d##i##_phase, VR_d##i##_low, VR_d##i##_high, VR_d##i##_hold, VR_d##i##_seed}
static const unsigned int PROFILE[2][10] = {PROFILE_VRS(1), PROFILE_VRS(2)};

static Profile read_profile(const Fmi2lValue *v, int i) {
    const unsigned int *r = PROFILE[i];
    Profile p;
    p.kind = kind_index(v[r[0]].s);
    p.value = v[r[1]].r;
    p.offset = v[r[2]].r;
    p.amplitude = v[r[3]].r;
    p.frequency = v[r[4]].r;
    p.phase = v[r[5]].r;
    p.low = v[r[6]].r;
    p.high = v[r[7]].r;
    p.hold = v[r[8]].r;
    p.seed = (uint64_t)(int64_t)v[r[9]].i; /* modulo 2^64, as the Python generator takes it */
    return p;
}

/* the rules of fmu_src.fmi.plant.UnicyclePlant._profile and plant_model.perturbations.check_admissible */
static int check_profile(Fmi2lContext *ctx, const Fmi2lValue *v, int i, double d_max) {
    Profile p = read_profile(v, i);
    double lo, hi;
    if (p.kind < 0) {
        fmi2l_error(ctx, "parameter 'd%d_kind' = '%s' must be one of " UNICYCLE_PERTURBATION_KIND_LIST, i + 1,
                    v[PROFILE[i][0]].s);
        return 1;
    }
    if (p.kind == UNICYCLE_PERTURBATION_PIECEWISE_RANDOM && !(p.hold > 0.0)) {
        fmi2l_error(ctx, "d%d.hold must be > 0, got %.17g (parameter 'd%d_hold')", i + 1, p.hold, i + 1);
        return 1;
    }
    if (p.kind == UNICYCLE_PERTURBATION_PIECEWISE_RANDOM && p.low > p.high) {
        fmi2l_error(ctx, "d%d: low (%.17g) must not exceed high (%.17g) (parameters 'd%d_low', 'd%d_high')", i + 1,
                    p.low, p.high, i + 1, i + 1);
        return 1;
    }
    profile_bounds(&p, &lo, &hi);
    if (lo <= -1.0) {
        fmi2l_error(ctx, "d%d (parameters d%d_*) can reach %g: the perturbation must stay > -1 (it would reverse the "
                    "input)", i + 1, i + 1, lo);
        return 1;
    }
    if (hi > d_max + 1e-12) {
        fmi2l_error(ctx, "d%d (parameters d%d_*) can reach %g, above d_max = %g", i + 1, i + 1, hi, d_max);
        return 1;
    }
    return 0;
}

static int plant_validate(Fmi2lContext *ctx, const Fmi2lValue *v) {
    double d_max = v[VR_d_max].r;
    const char *method = v[VR_method].s;
    if (!(UNICYCLE_PLANT_D_MAX_LOWER < d_max && d_max < UNICYCLE_PLANT_D_MAX_UPPER)) {
        fmi2l_error(ctx, "parameter 'd_max' = %.17g must satisfy %g < d_max < %g", d_max, UNICYCLE_PLANT_D_MAX_LOWER,
                    UNICYCLE_PLANT_D_MAX_UPPER);
        return 1;
    }
    if (strcmp(method, "euler") != 0 && strcmp(method, "rk4") != 0) {
        fmi2l_error(ctx, "parameter 'method' = '%s' must be one of euler, rk4", method);
        return 1;
    }
    if (v[VR_substeps].i < 1 || v[VR_substeps].i > UNICYCLE_PLANT_MAX_SUBSTEPS) {
        fmi2l_error(ctx, "parameter 'substeps' = %d must be in [1, %d]", (int)v[VR_substeps].i,
                    UNICYCLE_PLANT_MAX_SUBSTEPS);
        return 1;
    }
    return check_profile(ctx, v, 0, d_max) || check_profile(ctx, v, 1, d_max);
}

static void publish(const Plant *p, Fmi2lValue *v, double t) {
    v[VR_x].r = p->pose[0];
    v[VR_y].r = p->pose[1];
    v[VR_theta].r = p->pose[2];
    v[VR_d1].r = profile_at(&p->d[0], t);
    v[VR_d2].r = profile_at(&p->d[1], t);
}

static int plant_setup(Fmi2lContext *ctx, void *self, Fmi2lValue *v, double t0) {
    Plant *p = (Plant *)self;
    (void)ctx;
    p->d[0] = read_profile(v, 0);
    p->d[1] = read_profile(v, 1);
    p->rk4 = strcmp(v[VR_method].s, "rk4") == 0;
    p->substeps = (int)v[VR_substeps].i;
    p->pose[0] = v[VR_x0].r;
    p->pose[1] = v[VR_y0].r;
    p->pose[2] = v[VR_theta0].r;
    publish(p, v, t0);
    return 0;
}

/* eq. (1) as (x', y', theta') (plant_model.kinematics.unicycle_rhs) */
static void rhs(double theta, double v, double omega, double d1, double d2, double out[3]) {
    double speed = (1.0 + d2) * v;
    out[0] = speed * cos(theta);
    out[1] = speed * sin(theta);
    out[2] = (1.0 + d1) * omega;
}

static int plant_step(Fmi2lContext *ctx, void *self, Fmi2lValue *v, double t, double dt) {
    Plant *p = (Plant *)self;
    const Profile *d1 = &p->d[0], *d2 = &p->d[1];
    double vel = v[VR_v].r, omega = v[VR_omega].r;
    double h = dt / (double)p->substeps;
    double x = p->pose[0], y = p->pose[1], th = p->pose[2];
    int k;
    (void)ctx;
    for (k = 0; k < p->substeps; k++) {
        double tk = t + (double)k * h;
        if (!p->rk4) {
            double f[3];
            rhs(th, vel, omega, profile_at(d1, tk), profile_at(d2, tk), f);
            x = x + h * f[0];
            y = y + h * f[1];
            th = th + h * f[2];
        } else {
            double tm = tk + 0.5 * h;
            double a1 = profile_at(d1, tk), a2 = profile_at(d2, tk);
            double m1 = profile_at(d1, tm), m2 = profile_at(d2, tm);
            double e1 = profile_at(d1, tk + h), e2 = profile_at(d2, tk + h);
            double k1[3], k2[3], k3[3], k4[3];
            rhs(th, vel, omega, a1, a2, k1);
            rhs(th + 0.5 * h * k1[2], vel, omega, m1, m2, k2);
            rhs(th + 0.5 * h * k2[2], vel, omega, m1, m2, k3);
            rhs(th + h * k3[2], vel, omega, e1, e2, k4);
            x += h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]);
            y += h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]);
            th += h / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2]);
        }
    }
    p->pose[0] = x;
    p->pose[1] = y;
    p->pose[2] = th;
    publish(p, v, t + dt);
    return 0;
}

static void plant_save(const void *self, unsigned char *buffer) {
    memcpy(buffer, ((const Plant *)self)->pose, sizeof ((const Plant *)self)->pose);
}

static int plant_restore(Fmi2lContext *ctx, void *self, const Fmi2lValue *v, const unsigned char *buffer) {
    Plant *p = (Plant *)self;
    double pose[3];
    (void)v;
    memcpy(pose, buffer, sizeof pose);
    if (!isfinite(pose[0]) || !isfinite(pose[1]) || !isfinite(pose[2])) {
        fmi2l_error(ctx, "the pose in the state is not three finite numbers");
        return 1;
    }
    memcpy(p->pose, pose, sizeof pose);
    return 0;
}

const Fmi2lModel fmi2l_model = {
    FMI2L_MODEL_IDENTIFIER, FMI2L_VARIABLES, FMI2L_N_VARIABLES, sizeof(Plant), 3 * sizeof(double), INFINITY,
    plant_validate, plant_setup, plant_step, plant_save, plant_restore, NULL,
};
