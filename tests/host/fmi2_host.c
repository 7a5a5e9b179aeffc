/*
 * Minimal FMI 2.0 co-simulation host used by the test-suite.
 *
 * It loads an *extracted* FMU the way a non-Python tool does it
 * (dlopen with RTLD_NOW | RTLD_LOCAL, no Python in the process), runs it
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
 * every FMI call returned fmi2OK (or fmi2Warning).
 */
#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component (*fInstantiate)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                      const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef void (*fFreeInstance)(fmi2Component);
typedef fmi2Status (*fSetupExperiment)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean,
                                       fmi2Real);
typedef fmi2Status (*fComponentOnly)(fmi2Component);
typedef fmi2Status (*fSetReal)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2Real *);
typedef fmi2Status (*fGetReal)(fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *);
typedef fmi2Status (*fGetInteger)(fmi2Component, const fmi2ValueReference *, size_t, fmi2Integer *);
typedef fmi2Status (*fDoStep)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);

static struct {
    fInstantiate instantiate;
    fFreeInstance freeInstance;
    fSetupExperiment setupExperiment;
    fComponentOnly enterInit, exitInit, terminate;
    fSetReal setReal;
    fGetReal getReal;
    fGetInteger getInteger, getBoolean;
    fDoStep doStep;
} api;

#define MAX_VARS 64
static fmi2ValueReference set_vr[MAX_VARS], get_vr[MAX_VARS], int_vr[MAX_VARS], bool_vr[MAX_VARS];
static double set_val[MAX_VARS];
static size_t n_set = 0, n_get = 0, n_int = 0, n_bool = 0;
/* --inputs: n_in value references, in_rows rows of values */
static fmi2ValueReference in_vr[MAX_VARS];
static double *in_val = NULL;
static size_t n_in = 0;
static long in_rows = 0;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list ap;
    (void)env;
    fprintf(stderr, "LOG [%s] status=%d category=%s: ", name ? name : "?", (int)status,
            category ? category : "");
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fputc('\n', stderr);
}

static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static int check(fmi2Status st, const char *what) {
    if (st > fmi2Warning) {
        fprintf(stderr, "HOST: %s returned status %d\n", what, (int)st);
        printf("FAILED %s %d\n", what, (int)st);
        exit(2);
    }
    return 0;
}

/* Copy the value of attribute `attr="..."` found in `xml` into out. */
static int xml_attr(const char *xml, const char *attr, char *out, size_t n) {
    char key[64];
    const char *p, *q;
    snprintf(key, sizeof key, "%s=\"", attr);
    p = strstr(xml, key);
    if (!p) return -1;
    p += strlen(key);
    q = strchr(p, '"');
    if (!q || (size_t)(q - p) >= n) return -1;
    memcpy(out, p, (size_t)(q - p));
    out[q - p] = '\0';
    return 0;
}

static char *read_file(const char *path) {
    FILE *f = fopen(path, "rb");
    long n;
    char *buf;
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    n = ftell(f);
    fseek(f, 0, SEEK_SET);
    buf = malloc((size_t)n + 1);
    if (fread(buf, 1, (size_t)n, f) != (size_t)n) { fclose(f); free(buf); return NULL; }
    buf[n] = '\0';
    fclose(f);
    return buf;
}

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

static void *sym(void *lib, const char *name) {
    void *p = dlsym(lib, name);
    if (!p) { fprintf(stderr, "HOST: missing symbol %s\n", name); exit(3); }
    return p;
}

static fmi2Component start(const char *name, const char *guid, const char *uri) {
    fmi2Component c = api.instantiate(name, fmi2CoSimulation, guid, uri, &callbacks, 0, 1);
    if (!c) { printf("FAILED fmi2Instantiate\n"); exit(2); }
    check(api.setupExperiment(c, 0, 0.0, 0.0, 0, 0.0), "fmi2SetupExperiment");
    check(api.enterInit(c), "fmi2EnterInitializationMode");
    if (n_set) check(api.setReal(c, set_vr, n_set, set_val), "fmi2SetReal");
    check(api.exitInit(c), "fmi2ExitInitializationMode");
    return c;
}

static void print_values(const char *prefix, fmi2Component c) {
    double v[MAX_VARS];
    fmi2Integer n[MAX_VARS];
    size_t i;
    if (!n_get && !n_int && !n_bool) return;
    printf("%s", prefix);
    if (n_get) {
        check(api.getReal(c, get_vr, n_get, v), "fmi2GetReal");
        for (i = 0; i < n_get; i++) printf(" %.17g", v[i]);
    }
    if (n_int) {
        check(api.getInteger(c, int_vr, n_int, n), "fmi2GetInteger");
        for (i = 0; i < n_int; i++) printf(" %d", n[i]);
    }
    if (n_bool) {
        check(api.getBoolean(c, bool_vr, n_bool, n), "fmi2GetBoolean");
        for (i = 0; i < n_bool; i++) printf(" %d", n[i] != 0);
    }
    printf("\n");
}

static size_t parse_vrs(char *text, fmi2ValueReference *out) {
    size_t n = 0;
    char *tok = strtok(text, ",");
    while (tok && n < MAX_VARS) {
        out[n++] = (fmi2ValueReference)strtoul(tok, NULL, 10);
        tok = strtok(NULL, ",");
    }
    return n;
}

/* Read an --inputs file (see the header); exits on a malformed file. */
static void read_inputs(const char *path) {
    char *text = read_file(path), *p, *end;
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
    const char *dir;
    char path[PATH_MAX + 512], absdir[PATH_MAX], uri[PATH_MAX + 32], id[256], guid[256];
    char *xml;
    long steps = 1000, cycles = 0, k, i;
    int instances = 1, no_free = 0, a;
    double dt = 1e-3;
    void *lib;
    fmi2Component comps[8];

    if (argc < 2) { fprintf(stderr, "usage: %s FMU_DIR [options]\n", argv[0]); return 1; }
    dir = argv[1];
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
        } else if (!strcmp(argv[a], "--get") && a + 1 < argc) n_get = parse_vrs(argv[++a], get_vr);
        else if (!strcmp(argv[a], "--get-int") && a + 1 < argc) n_int = parse_vrs(argv[++a], int_vr);
        else if (!strcmp(argv[a], "--get-bool") && a + 1 < argc) n_bool = parse_vrs(argv[++a], bool_vr);
        else if (!strcmp(argv[a], "--inputs") && a + 1 < argc) read_inputs(argv[++a]);
        else { fprintf(stderr, "unknown option %s\n", argv[a]); return 1; }
    }
    if (instances < 1 || instances > 8) return 1;

    if (!realpath(dir, absdir)) { perror("realpath"); return 1; }
    snprintf(path, sizeof path, "%s/modelDescription.xml", absdir);
    xml = read_file(path);
    if (!xml || xml_attr(xml, "modelIdentifier", id, sizeof id) || xml_attr(xml, "guid", guid, sizeof guid)) {
        fprintf(stderr, "HOST: cannot read %s\n", path);
        return 1;
    }
    free(xml);
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", absdir, id);
    snprintf(uri, sizeof uri, "file://%s/resources", absdir);

    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "HOST: dlopen failed: %s\n", dlerror()); printf("FAILED dlopen\n"); return 2; }
    api.instantiate = (fInstantiate)sym(lib, "fmi2Instantiate");
    api.freeInstance = (fFreeInstance)sym(lib, "fmi2FreeInstance");
    api.setupExperiment = (fSetupExperiment)sym(lib, "fmi2SetupExperiment");
    api.enterInit = (fComponentOnly)sym(lib, "fmi2EnterInitializationMode");
    api.exitInit = (fComponentOnly)sym(lib, "fmi2ExitInitializationMode");
    api.terminate = (fComponentOnly)sym(lib, "fmi2Terminate");
    api.setReal = (fSetReal)sym(lib, "fmi2SetReal");
    api.getReal = (fGetReal)sym(lib, "fmi2GetReal");
    api.getInteger = (fGetInteger)sym(lib, "fmi2GetInteger");
    api.getBoolean = (fGetInteger)sym(lib, "fmi2GetBoolean");
    api.doStep = (fDoStep)sym(lib, "fmi2DoStep");

    if (cycles > 0) {
        for (k = 0; k < cycles; k++) {
            fmi2Component c = start("cycle", guid, uri);
            for (i = 0; i < 10; i++) check(api.doStep(c, i * dt, dt, 1), "fmi2DoStep");
            check(api.terminate(c), "fmi2Terminate");
            api.freeInstance(c);
            if (k == 0) printf("RSS_FIRST_KB %ld\n", rss_kb());
        }
        printf("RSS_LAST_KB %ld\n", rss_kb());
    } else {
        for (k = 0; k < instances; k++) {
            char name[32];
            snprintf(name, sizeof name, "inst%ld", k);
            comps[k] = start(name, guid, uri);
        }
        for (i = 0; i < steps; i++) {
            for (k = 0; k < instances; k++) {
                if (i < in_rows) check(api.setReal(comps[k], in_vr, n_in, in_val + i * n_in), "fmi2SetReal");
                check(api.doStep(comps[k], i * dt, dt, 1), "fmi2DoStep");
            }
            if (n_get || n_int || n_bool) {
                char prefix[64];
                snprintf(prefix, sizeof prefix, "T %.17g", (i + 1) * dt);
                print_values(prefix, comps[0]);
            }
        }
        for (k = 0; k < instances; k++) {
            char prefix[16];
            snprintf(prefix, sizeof prefix, "I%ld", k);
            print_values(prefix, comps[k]);
            if (no_free) continue;
            check(api.terminate(comps[k]), "fmi2Terminate");
            api.freeInstance(comps[k]);
        }
    }
    fflush(stdout);
    if (!no_free) dlclose(lib);
    printf("DONE\n");
    fflush(stdout);
    return 0;
}
