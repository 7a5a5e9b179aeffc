/*
 * A closed-loop FMI 2.0 co-simulation master in C, used by the test-suite (tests/c_loop.py builds its command line
 * from fmu_src.interface) and the benchmarks.
 *
 * It loads several *extracted* FMUs the way a non-Python tool does (orchestrator/check/fmi_host.h: dlopen with
 * RTLD_NOW | RTLD_LOCAL), connects outputs to inputs by value reference as told on the command line, steps them at
 * a fixed communication step in the order given (sequential, Gauss-Seidel: each FMU reads the outputs its sources
 * have when it steps) and writes the recorded variables as a CSV in the fmi-cross-check layout.  Nothing in it
 * knows the product's models.
 *
 * Usage:
 *   fmi2_loop --fmu DIR ... [--set T:I.VR=VALUE ...] --connect T:I.VR>J.VR ... --record T:I.VR=COLUMN ...
 *             [--steps N] [--dt H] [--out F]
 *
 *   --fmu DIR              an extracted FMU; the FMUs are numbered 0, 1, ... in the order of the --fmu options,
 *                          which is the stepping order (at most 8)
 *   --set T:I.VR=VALUE     variable VR of FMU I is set to VALUE after fmi2Instantiate, before
 *                          fmi2SetupExperiment and initialisation: a parameter or start value (the case of a
 *                          campaign); T is r Real, i Integer (32 bits), b Boolean (0, 1, false or true) or
 *                          s String (VALUE as written, to the end of the argument); in the order given
 *   --connect T:I.VR>J.VR  output VR of FMU I feeds input VR of FMU J; T is the type: r Real, i Integer, b Boolean
 *   --record T:I.VR=COLUMN a CSV column: variable VR of FMU I, of type T
 *   --steps N, --dt H      N communication steps of H (defaults 1000 and 1e-3)
 *   --out FILE             the CSV (default: none)
 *
 * The loop, for k = 0 .. N with t_k = k * H: FMU 0 gets its inputs and steps over [t_k, t_k + H); a row (t_k and
 * every recorded variable) is taken; for k < N the other FMUs follow in order, each getting its inputs just before
 * its step.  So FMU 0, a sampled controller, is evaluated at every point t_0 .. t_N (N + 1 rows) and a row holds
 * the other FMUs' outputs at t_k with FMU 0's outputs computed from them: the rows of orchestrator.cosim's
 * Gauss-Seidel master when the controller comes first.
 *
 * Every I of an option names an --fmu given before it.
 *
 * Output on stdout: "STEPS <N>", "WALL_S <seconds of the loop, CSV writing excluded>", "WORST_STEP_S <seconds>"
 * and "WORST_STEP_AT <t>" (the slowest fmi2DoStep of FMU 0, the controller, timed alone with CLOCK_MONOTONIC, and
 * the communication point t_k it started from: the worst case of its execution time seen in this run, against the
 * communication step), "DONE".  Log messages of the FMUs go to stderr.  Exit status: 0 when every FMI call
 * returned fmi2OK or fmi2Warning, 2 when one did not (the call, the FMU and the time on stderr), 1 for a bad
 * command line or an unreadable FMU.
 */
#define _XOPEN_SOURCE 700
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi_host.h"

#define MAX_FMUS 8
#define MAX_LINKS 256
#define MAX_COLUMNS 256
#define MAX_SETS 256

/* an FMU of the loop: its folder as given, then loaded (fmi_host.h), and its instance */
typedef struct {
    const char *dir;
    HostFmu api;
    fmi2Component c;
} Fmu;

/* a connection (output of FMU `from` -> input of FMU `to`) or a recorded column (`to` unused) */
typedef struct {
    char type; /* r, i or b */
    int from, to;
    fmi2ValueReference from_vr, to_vr;
    char label[128];
} Port;

/* a --set: variable `vr` of FMU `fmu` gets a value of its type before initialisation */
typedef struct {
    char type; /* r, i, b or s */
    int fmu;
    fmi2ValueReference vr;
    fmi2Real real;
    fmi2Integer integer; /* Integer, or Boolean as 0 / 1 */
    const char *string;  /* in argv */
} Setting;

static Fmu fmus[MAX_FMUS];
static int n_fmus = 0;
static Port links[MAX_LINKS], columns[MAX_COLUMNS];
static size_t n_links = 0, n_columns = 0;
static Setting settings[MAX_SETS];
static size_t n_settings = 0;

static void usage(const char *why) {
    fprintf(stderr, "fmi2_loop: %s (see the header of tests/host/fmi2_loop.c for the usage)\n", why);
    exit(1);
}

/* "I.VR" -> (FMU index, vr); returns the character after the number */
static const char *parse_port(const char *text, int *fmu, fmi2ValueReference *vr) {
    char *end;
    long i;
    unsigned long v;
    if (*text < '0' || *text > '9') usage("expected I.VR");
    i = strtol(text, &end, 10);
    if (*end != '.' || i < 0 || i >= n_fmus) usage("expected I.VR with I the index of an --fmu given before");
    text = end + 1;
    if (*text < '0' || *text > '9') usage("expected I.VR");
    v = strtoul(text, &end, 10);
    if (v > 0xffffffffUL) usage("value reference out of range");
    *fmu = (int)i;
    *vr = (fmi2ValueReference)v;
    return end;
}

/* "T:" -> T, one of `types` (r, i, b; s for --set); returns the text after the colon */
static const char *parse_type(const char *text, const char *types, char *type) {
    if (!text[0] || !strchr(types, text[0]) || text[1] != ':')
        usage(strchr(types, 's') ? "expected a type r, i, b or s and ':'" : "expected a type r, i or b and ':'");
    *type = text[0];
    return text + 2;
}

/* "--set T:I.VR=VALUE" -> a Setting, VALUE checked against the type */
static void parse_setting(const char *arg, Setting *s) {
    const char *p = parse_port(parse_type(arg, "ribs", &s->type), &s->fmu, &s->vr);
    char *end;
    long i;
    if (*p != '=') usage("expected --set T:I.VR=VALUE");
    p++;
    switch (s->type) {
    case 'r':
        s->real = strtod(p, &end);
        if (!*p || *end) usage("--set r:I.VR=VALUE takes a number");
        break;
    case 'i':
        i = strtol(p, &end, 10);
        if (!*p || *end || i < INT_MIN || i > INT_MAX) usage("--set i:I.VR=VALUE takes a 32-bit integer");
        s->integer = (fmi2Integer)i;
        break;
    case 'b':
        if (!strcmp(p, "1") || !strcmp(p, "true")) s->integer = 1;
        else if (!strcmp(p, "0") || !strcmp(p, "false")) s->integer = 0;
        else usage("--set b:I.VR=VALUE takes 0, 1, false or true");
        break;
    default:
        s->string = p;
    }
}

/* a --set applied to its (instantiated) FMU */
static void apply_setting(const Setting *s) {
    Fmu *f = &fmus[s->fmu];
    switch (s->type) {
    case 'r':
        host_check(f->api.setReal(f->c, &s->vr, 1, &s->real), "fmi2SetReal (--set)", &f->api, 0.0);
        break;
    case 'i':
        host_check(f->api.setInteger(f->c, &s->vr, 1, &s->integer), "fmi2SetInteger (--set)", &f->api, 0.0);
        break;
    case 'b':
        host_check(f->api.setBoolean(f->c, &s->vr, 1, &s->integer), "fmi2SetBoolean (--set)", &f->api, 0.0);
        break;
    default:
        host_check(f->api.setString(f->c, &s->vr, 1, &s->string), "fmi2SetString (--set)", &f->api, 0.0);
    }
}

/* load, instantiate, apply the --set options of this FMU, initialise */
static void start(Fmu *f) {
    size_t k;
    if (host_load(&f->api, f->dir) != HOST_LOADED) {
        fprintf(stderr, "fmi2_loop: %s\n", f->api.error);
        exit(1);
    }
    f->c = host_instantiate(&f->api, f->api.id, 0);
    for (k = 0; k < n_settings; k++)
        if (&fmus[settings[k].fmu] == f) apply_setting(&settings[k]);
    host_initialize(&f->api, f->c, NULL);
}

/* the value of a variable as a double (Integer and Boolean converted) */
static double get(Fmu *f, char type, fmi2ValueReference vr, double t) {
    fmi2Real r;
    fmi2Integer i;
    if (type == 'r') {
        host_check(f->api.getReal(f->c, &vr, 1, &r), "fmi2GetReal", &f->api, t);
        return r;
    }
    host_check(type == 'i' ? f->api.getInteger(f->c, &vr, 1, &i) : f->api.getBoolean(f->c, &vr, 1, &i),
               type == 'i' ? "fmi2GetInteger" : "fmi2GetBoolean", &f->api, t);
    return type == 'b' ? (double)(i != 0) : (double)i;
}

static double seconds(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* the inputs of FMU `to` from the current outputs of their sources, then its step; returns the seconds of the
 * fmi2DoStep call alone */
static double step(int to, double t, double h) {
    Fmu *f = &fmus[to];
    size_t k;
    double t0, elapsed;
    fmi2Status st;
    for (k = 0; k < n_links; k++) {
        const Port *l = &links[k];
        Fmu *src = &fmus[l->from];
        if (l->to != to) continue;
        if (l->type == 'r') {
            fmi2Real v = get(src, 'r', l->from_vr, t);
            host_check(f->api.setReal(f->c, &l->to_vr, 1, &v), "fmi2SetReal", &f->api, t);
        } else {
            fmi2Integer v = (fmi2Integer)get(src, l->type, l->from_vr, t);
            host_check(l->type == 'i' ? f->api.setInteger(f->c, &l->to_vr, 1, &v)
                                      : f->api.setBoolean(f->c, &l->to_vr, 1, &v),
                       l->type == 'i' ? "fmi2SetInteger" : "fmi2SetBoolean", &f->api, t);
        }
    }
    t0 = seconds();
    st = f->api.doStep(f->c, t, h, 1);
    elapsed = seconds() - t0;
    host_check(st, "fmi2DoStep", &f->api, t);
    return elapsed;
}

static void write_csv(const char *path, const double *rows, long n_rows) {
    FILE *fh = fopen(path, "w");
    long k;
    size_t j;
    if (!fh) {
        fprintf(stderr, "fmi2_loop: cannot write %s\n", path);
        exit(1);
    }
    fprintf(fh, "\"time\"");
    for (j = 0; j < n_columns; j++) fprintf(fh, ",\"%s\"", columns[j].label);
    fputc('\n', fh);
    for (k = 0; k < n_rows; k++) {
        const double *row = rows + (size_t)k * (n_columns + 1);
        fprintf(fh, "%.17g", row[0]);
        for (j = 0; j < n_columns; j++) {
            if (columns[j].type == 'r') fprintf(fh, ",%.17g", row[j + 1]);
            else fprintf(fh, ",%d", (int)row[j + 1]);
        }
        fputc('\n', fh);
    }
    if (fclose(fh) != 0) {
        fprintf(stderr, "fmi2_loop: cannot write %s\n", path);
        exit(1);
    }
}

int main(int argc, char **argv) {
    const char *out = NULL;
    double h = 1e-3, t0, wall, worst = 0.0, worst_at = 0.0;
    double *rows;
    long n = 1000, k;
    int a, i;

    for (a = 1; a < argc; a++) {
        const char *opt = argv[a], *arg = a + 1 < argc ? argv[a + 1] : NULL;
        char *end;
        if (!arg) usage("an option lacks its value");
        a++;
        if (!strcmp(opt, "--fmu")) {
            if (n_fmus == MAX_FMUS) usage("too many FMUs");
            fmus[n_fmus++].dir = arg;
        } else if (!strcmp(opt, "--set")) {
            if (n_settings == MAX_SETS) usage("too many --set options");
            parse_setting(arg, &settings[n_settings++]);
        } else if (!strcmp(opt, "--connect")) {
            Port *l;
            const char *p;
            if (n_links == MAX_LINKS) usage("too many connections");
            l = &links[n_links];
            p = parse_port(parse_type(arg, "rib", &l->type), &l->from, &l->from_vr);
            if (*p != '>') usage("expected --connect T:I.VR>J.VR");
            p = parse_port(p + 1, &l->to, &l->to_vr);
            if (*p) usage("expected --connect T:I.VR>J.VR");
            n_links++;
        } else if (!strcmp(opt, "--record")) {
            Port *col;
            const char *p;
            if (n_columns == MAX_COLUMNS) usage("too many columns");
            col = &columns[n_columns];
            p = parse_port(parse_type(arg, "rib", &col->type), &col->from, &col->from_vr);
            if (*p != '=' || !p[1] || strlen(p + 1) >= sizeof col->label || strchr(p + 1, '"'))
                usage("expected --record T:I.VR=COLUMN (a column name without quotes)");
            strcpy(col->label, p + 1);
            n_columns++;
        } else if (!strcmp(opt, "--steps")) {
            n = strtol(arg, &end, 10);
            if (*end || n < 0 || n > 100000000L) usage("--steps takes a number of steps, 0 to 1e8");
        } else if (!strcmp(opt, "--dt")) {
            h = strtod(arg, &end);
            if (*end || !(h > 0.0) || h > 1e300) usage("--dt takes a positive number");
        } else if (!strcmp(opt, "--out")) {
            out = arg;
        } else {
            usage("unknown option");
        }
    }
    if (n_fmus == 0) usage("no --fmu");
    rows = malloc((size_t)(n + 1) * (n_columns + 1) * sizeof *rows);
    if (!rows) usage("out of memory for the rows");
    for (i = 0; i < n_fmus; i++) start(&fmus[i]);

    t0 = seconds();
    for (k = 0; k <= n; k++) {
        double t = (double)k * h, *row = rows + (size_t)k * (n_columns + 1);
        size_t j;
        double elapsed = step(0, t, h);
        if (elapsed > worst) {
            worst = elapsed;
            worst_at = t;
        }
        row[0] = t;
        for (j = 0; j < n_columns; j++) row[j + 1] = get(&fmus[columns[j].from], columns[j].type, columns[j].from_vr, t);
        if (k < n)
            for (i = 1; i < n_fmus; i++) step(i, t, h);
    }
    wall = seconds() - t0;

    for (i = 0; i < n_fmus; i++) {
        host_finish(&fmus[i].api, fmus[i].c, (double)n * h);
        host_unload(&fmus[i].api);
    }
    if (out) write_csv(out, rows, n + 1);
    free(rows);
    printf("STEPS %ld\nWALL_S %.9f\nWORST_STEP_S %.9f\nWORST_STEP_AT %.17g\nDONE\n", n, wall, worst, worst_at);
    return 0;
}
