/*
 * Minimal FMI 2.0 co-simulation host used by the test-suite.
 *
 * It loads an *extracted* FMU the way a non-Python tool does it
 * (fmi_host.h: dlopen with RTLD_NOW | RTLD_LOCAL, no Python in the process), runs it
 * and prints results on stdout so the tests can compare them with FMPy.
 *
 * Usage:
 *   fmi2_host FMU_DIR [options]
 *
 * Options:
 *   --steps N        number of doStep calls (default 1000)
 *   --dt H           communication step size (default 1e-3)
 *   --set VR=VALUE   set a Real before exitInitializationMode (repeatable)
 *   --get VR,VR,...  Real value references to print after every step
 *   --get-int VR,... Integer value references printed after the Reals
 *   --get-bool VR,.. Boolean value references printed after the Integers (0/1)
 *   --inputs FILE    per-step Real inputs: the first line lists value references,
 *                    line k + 1 the values set before the k-th doStep (k = 0, 1, ...);
 *                    after the last line the inputs keep their values
 *   --cycles N       instantiate/initialise/step/free N times and print
 *                    the resident set size after the first and last cycle
 *   --instances K    run K instances side by side (default 1)
 *   --no-free        leave the instances alive (no fmi2Terminate/FreeInstance,
 *                    no dlclose) and exit: the FMU must not crash the exit
 *
 * Output lines:
 *   "T <time> <v1> <v2> ..."  after every step of instance 0 (with --get)
 *   "I<k> <v1> <v2> ..."      final values of instance k
 *   "RSS_FIRST_KB <n>" / "RSS_LAST_KB <n>"   with --cycles
 *   "DONE"                    after the library was unloaded
 * Log messages of the FMU go to stderr.  The exit status is 0 only if
 * every FMI call returned fmi2OK (or fmi2Warning); a failed call is exit 2
 * with "FAILED <call> <status> <model>" on stdout (orchestrator/check/
 * fmi_host.h, the helper of every C host), a binary that does not load 2,
 * a missing symbol 3, a bad command line or model description 1.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi_host.h"

#define MAX_VARS 64
static HostFmu fmu;
static fmi2ValueReference set_vr[MAX_VARS], get_vr[MAX_VARS], int_vr[MAX_VARS], bool_vr[MAX_VARS];
static double set_val[MAX_VARS];
static size_t n_set = 0, n_get = 0, n_int = 0, n_bool = 0;
/* --inputs: n_in value references, in_rows rows of values */
static fmi2ValueReference in_vr[MAX_VARS];
static double *in_val = NULL;
static size_t n_in = 0;
static long in_rows = 0;

static long rss_kb(void) {
    char line[256];
    long kb = -1;
    FILE *f = fopen("/proc/self/status", "r");
    if (!f) return -1;
    while (fgets(line, sizeof line, f))
        if (strncmp(line, "VmRSS:", 6) == 0) kb = strtol(line + 6, NULL, 10);
    fclose(f);
    return kb;
}

/* the --set values, in initialization mode */
static void set_start_values(const HostFmu *f, fmi2Component c) {
    if (n_set) host_check(f->setReal(c, set_vr, n_set, set_val), "fmi2SetReal", f, 0.0);
}

static fmi2Component start(const char *name) {
    fmi2Component c = host_instantiate(&fmu, name, 1);
    host_initialize(&fmu, c, set_start_values);
    return c;
}

static void print_values(const char *prefix, fmi2Component c, double t) {
    double v[MAX_VARS];
    fmi2Integer n[MAX_VARS];
    size_t i;
    if (!n_get && !n_int && !n_bool) return;
    printf("%s", prefix);
    if (n_get) {
        host_check(fmu.getReal(c, get_vr, n_get, v), "fmi2GetReal", &fmu, t);
        for (i = 0; i < n_get; i++) printf(" %.17g", v[i]);
    }
    if (n_int) {
        host_check(fmu.getInteger(c, int_vr, n_int, n), "fmi2GetInteger", &fmu, t);
        for (i = 0; i < n_int; i++) printf(" %d", n[i]);
    }
    if (n_bool) {
        host_check(fmu.getBoolean(c, bool_vr, n_bool, n), "fmi2GetBoolean", &fmu, t);
        for (i = 0; i < n_bool; i++) printf(" %d", n[i] != 0);
    }
    printf("\n");
}

/* Read an --inputs file (see the header); exits on a malformed file. */
static void read_inputs(const char *path) {
    char *text = host_read_text(path), *p, *end;
    long cap = 0;
    size_t i;
    if (!text) { fprintf(stderr, "HOST: cannot read %s\n", path); exit(1); }
    p = text;
    while (*p && *p != '\n') {
        unsigned long vr = strtoul(p, &end, 10);
        if (end == p) break;
        if (n_in < MAX_VARS) in_vr[n_in++] = (fmi2ValueReference)vr;
        p = end;
        while (*p == ' ' || *p == '\t' || *p == '\r') p++;
    }
    while (*p) {
        while (*p == '\n' || *p == '\r' || *p == ' ') p++;
        if (!*p) break;
        if (in_rows == cap) {
            cap = cap ? 2 * cap : 1024;
            in_val = realloc(in_val, (size_t)cap * n_in * sizeof *in_val);
            if (!in_val) exit(1);
        }
        for (i = 0; i < n_in; i++) {
            in_val[in_rows * n_in + i] = strtod(p, &end);
            if (end == p) { fprintf(stderr, "HOST: bad value in %s row %ld\n", path, in_rows + 1); exit(1); }
            p = end;
        }
        in_rows++;
    }
    free(text);
}

int main(int argc, char **argv) {
    long steps = 1000, cycles = 0, k, i;
    int instances = 1, no_free = 0, a;
    double dt = 1e-3;
    fmi2Component comps[8];

    if (argc < 2) { fprintf(stderr, "usage: %s FMU_DIR [options]\n", argv[0]); return 1; }
    for (a = 2; a < argc; a++) {
        if (!strcmp(argv[a], "--steps") && a + 1 < argc) steps = atol(argv[++a]);
        else if (!strcmp(argv[a], "--dt") && a + 1 < argc) dt = atof(argv[++a]);
        else if (!strcmp(argv[a], "--cycles") && a + 1 < argc) cycles = atol(argv[++a]);
        else if (!strcmp(argv[a], "--instances") && a + 1 < argc) instances = atoi(argv[++a]);
        else if (!strcmp(argv[a], "--no-free")) no_free = 1;
        else if (!strcmp(argv[a], "--set") && a + 1 < argc && n_set < MAX_VARS) {
            char *eq = strchr(argv[++a], '=');
            if (!eq) return 1;
            set_vr[n_set] = (fmi2ValueReference)strtoul(argv[a], NULL, 10);
            set_val[n_set++] = strtod(eq + 1, NULL);
        } else if (!strcmp(argv[a], "--get") && a + 1 < argc)
            n_get = host_value_references(argv[++a], get_vr, MAX_VARS);
        else if (!strcmp(argv[a], "--get-int") && a + 1 < argc)
            n_int = host_value_references(argv[++a], int_vr, MAX_VARS);
        else if (!strcmp(argv[a], "--get-bool") && a + 1 < argc)
            n_bool = host_value_references(argv[++a], bool_vr, MAX_VARS);
        else if (!strcmp(argv[a], "--inputs") && a + 1 < argc) read_inputs(argv[++a]);
        else { fprintf(stderr, "unknown option %s\n", argv[a]); return 1; }
    }
    if (instances < 1 || instances > 8) return 1;

    switch (host_load(&fmu, argv[1])) {
    case HOST_LOADED: break;
    case HOST_NO_FOLDER:
    case HOST_NO_DESCRIPTION: fprintf(stderr, "HOST: %s\n", fmu.error); return 1;
    case HOST_NO_LIBRARY: fprintf(stderr, "HOST: %s\n", fmu.error); printf("FAILED dlopen\n"); return 2;
    case HOST_NO_SYMBOL: fprintf(stderr, "HOST: %s\n", fmu.error); return 3;
    }

    if (cycles > 0) {
        for (k = 0; k < cycles; k++) {
            fmi2Component c = start("cycle");
            for (i = 0; i < 10; i++) host_check(fmu.doStep(c, i * dt, dt, 1), "fmi2DoStep", &fmu, i * dt);
            host_finish(&fmu, c, 10 * dt);
            if (k == 0) printf("RSS_FIRST_KB %ld\n", rss_kb());
        }
        printf("RSS_LAST_KB %ld\n", rss_kb());
    } else {
        for (k = 0; k < instances; k++) {
            char name[32];
            snprintf(name, sizeof name, "inst%ld", k);
            comps[k] = start(name);
        }
        for (i = 0; i < steps; i++) {
            for (k = 0; k < instances; k++) {
                if (i < in_rows)
                    host_check(fmu.setReal(comps[k], in_vr, n_in, in_val + i * n_in), "fmi2SetReal", &fmu, i * dt);
                host_check(fmu.doStep(comps[k], i * dt, dt, 1), "fmi2DoStep", &fmu, i * dt);
            }
            if (n_get || n_int || n_bool) {
                char prefix[64];
                snprintf(prefix, sizeof prefix, "T %.17g", (i + 1) * dt);
                print_values(prefix, comps[0], (i + 1) * dt);
            }
        }
        for (k = 0; k < instances; k++) {
            char prefix[16];
            snprintf(prefix, sizeof prefix, "I%ld", k);
            print_values(prefix, comps[k], steps * dt);
            if (!no_free) host_finish(&fmu, comps[k], steps * dt);
        }
    }
    fflush(stdout);
    if (!no_free) host_unload(&fmu);
    printf("DONE\n");
    fflush(stdout);
    return 0;
}
