/* Native reference FMU: the reference unicycle (3) of fmu_src.reference, computed exactly as there.
 *
 * The position p(t) (figure-eight x_d = cx + ax cos(wx t), y_d = cy + ay sin(wy t), or a circle) and its derivatives
 * give v_d = ||p'||, w_d = (x'y'' - y'x'') / ||p'||^2 and the heading of p', made continuous (unwrapped) from a
 * cached point in increments of at most UNICYCLE_REFERENCE_UNWRAP_STEP seconds: each increment adds to the raw
 * heading the multiple of 2 pi nearest the previous heading; a jump of more than UNICYCLE_REFERENCE_VECTOR_FROM
 * increments runs them in chunks the way numpy.unwrap does (fmu_src.reference._Reference._unwrapped_heading).  The
 * cached point is the model's state.  The "table" kind of the Python reference is not available here.
 * Variables: fmu_src.interface.REFERENCE_MODEL, generated into model_variables.h; its kinds: unicycle_interface.h. */
#include <math.h>
#include <string.h>

#include "fmi2_layer.h"
#include "model_variables.h"
#include "unicycle_interface.h"

#define PI 3.141592653589793
#define TWO_PI (2.0 * PI)

enum { FIGURE_EIGHT, CIRCLE };

typedef struct {
    int kind;
    double ax, ay, wx, wy, cx, cy, radius, omega, phase;
    double cache[2]; /* (t, theta_d) last unwrapped: the state */
} Reference;

/* position and first two derivatives at t: x, y, x', y', x'', y'' */
static void derivatives(const Reference *r, double t, double out[6]) {
    if (r->kind == FIGURE_EIGHT) {
        double ax = r->ax, ay = r->ay, wx = r->wx, wy = r->wy;
        double cxt = cos(wx * t), sxt = sin(wx * t), cyt = cos(wy * t), syt = sin(wy * t);
        out[0] = r->cx + ax * cxt;
        out[1] = r->cy + ay * syt;
        out[2] = -ax * wx * sxt;
        out[3] = ay * wy * cyt;
        out[4] = -ax * wx * wx * cxt;
        out[5] = -ay * wy * wy * syt;
    } else {
        double rr = r->radius, w = r->omega;
        double c = cos(w * t + r->phase), s = sin(w * t + r->phase);
        out[0] = r->cx + rr * c;
        out[1] = r->cy + rr * s;
        out[2] = -rr * w * s;
        out[3] = rr * w * c;
        out[4] = -rr * w * w * c;
        out[5] = -rr * w * w * s;
    }
}

static double heading_at(const Reference *r, double t) {
    double d[6];
    derivatives(r, t, d);
    return atan2(d[3], d[2]);
}

/* numpy.mod for floats: the remainder with the sign of the divisor */
static double py_mod(double a, double b) {
    double m = fmod(a, b);
    if (m != 0.0) {
        if ((b < 0.0) != (m < 0.0)) m += b;
    } else {
        m = copysign(0.0, b);
    }
    return m;
}

/* theta_d(t) on the branch continuous from the cached point (see the file comment) */
static double unwrapped_heading(Reference *r, double t) {
    double t_c = r->cache[0], th_c = r->cache[1];
    double span = ceil(fabs(t - t_c) / UNICYCLE_REFERENCE_UNWRAP_STEP);
    long n = span > 1.0 ? (long)span : 1, first = 1, k;
    if (n > UNICYCLE_REFERENCE_VECTOR_FROM) {
        long start;
        for (start = 1; start < n; start += UNICYCLE_REFERENCE_CHUNK) {
            long end = start + UNICYCLE_REFERENCE_CHUNK < n ? start + UNICYCLE_REFERENCE_CHUNK : n;
            double previous = th_c, correction = 0.0, last = th_c;
            for (k = start; k < end; k++) { /* numpy.unwrap of (th_c, raw headings), period 2 pi */
                double raw = heading_at(r, t_c + (t - t_c) * (double)k / (double)n);
                double dd = raw - previous, ddmod = py_mod(dd + PI, TWO_PI) - PI, step;
                if (ddmod == -PI && dd > 0.0) ddmod = PI;
                step = fabs(dd) < PI ? 0.0 : ddmod - dd;
                correction += step;
                last = raw + correction;
                previous = raw;
            }
            th_c = last;
        }
        first = n;
    }
    for (k = first; k <= n; k++) {
        double raw = heading_at(r, t_c + (t - t_c) * (double)k / (double)n);
        th_c = raw + TWO_PI * nearbyint((th_c - raw) / TWO_PI); /* Python's round: half to even */
    }
    r->cache[0] = t;
    r->cache[1] = th_c;
    return th_c;
}

static void publish(Reference *r, Fmi2lValue *v, double t) {
    double d[6], speed2;
    derivatives(r, t, d);
    speed2 = d[2] * d[2] + d[3] * d[3];
    v[VR_x_d].r = d[0];
    v[VR_y_d].r = d[1];
    v[VR_theta_d].r = unwrapped_heading(r, t);
    v[VR_v_d].r = sqrt(speed2);
    v[VR_omega_d].r = (d[2] * d[5] - d[3] * d[4]) / speed2;
}

/* the rules of fmu_src.reference.reference_from_dict */
static int reference_validate(Fmi2lContext *ctx, const Fmi2lValue *v) {
    const char *kind = v[VR_kind].s;
    if (strcmp(kind, UNICYCLE_REFERENCE_KIND_FIGURE_EIGHT) == 0) {
        if ((v[VR_ax].r == 0.0 || v[VR_wx].r == 0.0) && (v[VR_ay].r == 0.0 || v[VR_wy].r == 0.0)) {
            fmi2l_error(ctx, "reference: a figure_eight with ax*wx = ay*wy = 0 stands still (v_d = 0 for all t); "
                        "needs reference.wx != 0 and reference.ax != 0, or reference.wy != 0 and reference.ay != 0");
            return 1;
        }
        return 0;
    }
    if (strcmp(kind, UNICYCLE_REFERENCE_KIND_CIRCLE) == 0) {
        if (!(v[VR_radius].r > 0.0)) {
            fmi2l_error(ctx, "reference.radius must be > 0 so that v_d = radius |omega| > 0, got %g", v[VR_radius].r);
            return 1;
        }
        if (v[VR_omega].r == 0.0) {
            fmi2l_error(ctx, "reference.omega must be != 0 so that v_d = radius |omega| > 0");
            return 1;
        }
        return 0;
    }
    if (strcmp(kind, UNICYCLE_REFERENCE_KIND_TABLE) == 0) {
        fmi2l_error(ctx, "parameter 'kind' = 'table' is not supported by the native reference FMU (build the "
                    "python kind for a tabulated reference)");
        return 1;
    }
    fmi2l_error(ctx, "parameter 'kind' = '%s' must be one of " UNICYCLE_REFERENCE_NATIVE_KIND_LIST, kind);
    return 1;
}

static int reference_setup(Fmi2lContext *ctx, void *self, Fmi2lValue *v, double t0) {
    Reference *r = (Reference *)self;
    (void)ctx;
    r->kind = strcmp(v[VR_kind].s, UNICYCLE_REFERENCE_KIND_CIRCLE) == 0 ? CIRCLE : FIGURE_EIGHT;
    r->ax = v[VR_ax].r;
    r->ay = v[VR_ay].r;
    r->wx = v[VR_wx].r;
    r->wy = v[VR_wy].r;
    r->cx = v[VR_cx].r;
    r->cy = v[VR_cy].r;
    r->radius = v[VR_radius].r;
    r->omega = v[VR_omega].r;
    r->phase = v[VR_phase].r;
    r->cache[0] = 0.0;
    r->cache[1] = heading_at(r, 0.0);
    publish(r, v, t0);
    return 0;
}

static int reference_step(Fmi2lContext *ctx, void *self, Fmi2lValue *v, double t, double dt) {
    (void)ctx;
    publish((Reference *)self, v, t + dt);
    return 0;
}

static void reference_save(const void *self, unsigned char *buffer) {
    memcpy(buffer, ((const Reference *)self)->cache, sizeof ((const Reference *)self)->cache);
}

static int reference_restore(Fmi2lContext *ctx, void *self, const Fmi2lValue *v, const unsigned char *buffer) {
    double cache[2];
    (void)v;
    memcpy(cache, buffer, sizeof cache);
    if (!isfinite(cache[0]) || !isfinite(cache[1]) || fabs(cache[0]) > UNICYCLE_REFERENCE_MAX_TIME) {
        fmi2l_error(ctx, "the unwrapping point in the state is not a finite time and heading");
        return 1;
    }
    memcpy(((Reference *)self)->cache, cache, sizeof cache);
    return 0;
}

const Fmi2lModel fmi2l_model = {
    FMI2L_MODEL_IDENTIFIER, FMI2L_VARIABLES, FMI2L_N_VARIABLES, sizeof(Reference), 2 * sizeof(double),
    UNICYCLE_REFERENCE_MAX_TIME, reference_validate, reference_setup, reference_step, reference_save,
    reference_restore, NULL,
};
