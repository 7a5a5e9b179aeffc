/*
 * The C host of `unicycle-cosim check --hosts`: loads an extracted FMI 2.0
 * co-simulation FMU the way a tool that is not a Python process does
 * (dlopen with RTLD_NOW | RTLD_LOCAL), initialises it at t = 0, makes N
 * steps of H and prints the final values of the outputs asked for.
 *
 * Usage: check_host FMU_DIR STEPS H [r:VR|i:VR|b:VR ...]
 *
 * Output: one line "VALUES v1 v2 ..." (Reals with 17 significant digits,
 * Integers and Booleans as integers), then "DONE".  Exit status 0 when
 * every call returned fmi2OK or fmi2Warning; 1 for bad arguments or an
 * unreadable model description, 2 for a failed FMI call (named on stderr),
 * 3 for a missing symbol.  The FMU's log goes to stderr.
 */
#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;

typedef void (*fmi2CallbackLogger)(void *, const char *, fmi2Status, const char *, const char *, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component (*fInstantiate)(const char *, int, const char *, const char *,
                                      const fmi2CallbackFunctions *, int, int);
typedef fmi2Status (*fSetup)(fmi2Component, int, double, double, int, double);
typedef fmi2Status (*fPlain)(fmi2Component);
typedef void (*fFree)(fmi2Component);
typedef fmi2Status (*fGetReal)(fmi2Component, const fmi2ValueReference *, size_t, double *);
typedef fmi2Status (*fGetInt)(fmi2Component, const fmi2ValueReference *, size_t, int *);
typedef fmi2Status (*fDoStep)(fmi2Component, double, double, int);

static void logger(void *env, const char *name, fmi2Status status, const char *category, const char *message, ...) {
    va_list ap;
    (void)env;
    fprintf(stderr, "[%s] status %d %s: ", name ? name : "?", (int)status, category ? category : "");
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fputc('\n', stderr);
}

static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void check(fmi2Status st, const char *what) {
    if (st > fmi2Warning) {
        fprintf(stderr, "%s returned status %d\n", what, (int)st);
        exit(2);
    }
}

static void *sym(void *lib, const char *name) {
    void *p = dlsym(lib, name);
    if (!p) { fprintf(stderr, "the binary has no symbol %s\n", name); exit(3); }
    return p;
}

/* The value of attribute `attr` of the first element that has it, into out. */
static int attribute(const char *xml, const char *attr, char *out, size_t n) {
    char key[64];
    const char *p, *q;
    snprintf(key, sizeof key, " %s=\"", attr);
    if (!(p = strstr(xml, key))) return -1;
    p += strlen(key);
    if (!(q = strchr(p, '"')) || (size_t)(q - p) >= n) return -1;
    memcpy(out, p, (size_t)(q - p));
    out[q - p] = '\0';
    return 0;
}

static char *slurp(const char *path) {
    FILE *f = fopen(path, "rb");
    long n;
    char *buf;
    if (!f) return NULL;
    if (fseek(f, 0, SEEK_END) || (n = ftell(f)) < 0 || fseek(f, 0, SEEK_SET)) { fclose(f); return NULL; }
    if (!(buf = malloc((size_t)n + 1)) || fread(buf, 1, (size_t)n, f) != (size_t)n) { fclose(f); free(buf); return NULL; }
    buf[n] = '\0';
    fclose(f);
    return buf;
}

int main(int argc, char **argv) {
    char dir[PATH_MAX], path[PATH_MAX + 512], uri[PATH_MAX + 32], id[256], guid[256], *xml, *end;
    long steps, k;
    double h;
    void *lib;
    fmi2Component c;
    fGetReal getReal;
    fGetInt getInteger, getBoolean;
    int a;

    if (argc < 4 || !realpath(argv[1], dir)) { fprintf(stderr, "usage: %s FMU_DIR STEPS H [r:VR ...]\n", argv[0]); return 1; }
    steps = strtol(argv[2], &end, 10);
    if (*end || steps < 0) return 1;
    h = strtod(argv[3], &end);
    if (*end || !(h > 0.0)) return 1;
    snprintf(path, sizeof path, "%s/modelDescription.xml", dir);
    if (!(xml = slurp(path)) || attribute(xml, "modelIdentifier", id, sizeof id) || attribute(xml, "guid", guid, sizeof guid)) {
        fprintf(stderr, "cannot read modelIdentifier and guid from %s\n", path);
        return 1;
    }
    free(xml);
    if (strchr(id, '/')) return 1;
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    if (!(lib = dlopen(path, RTLD_NOW | RTLD_LOCAL))) { fprintf(stderr, "dlopen failed: %s\n", dlerror()); return 2; }
    c = ((fInstantiate)sym(lib, "fmi2Instantiate"))("check", 1, guid, uri, &callbacks, 0, 0);
    if (!c) { fprintf(stderr, "fmi2Instantiate returned NULL\n"); return 2; }
    check(((fSetup)sym(lib, "fmi2SetupExperiment"))(c, 0, 0.0, 0.0, 0, 0.0), "fmi2SetupExperiment");
    check(((fPlain)sym(lib, "fmi2EnterInitializationMode"))(c), "fmi2EnterInitializationMode");
    check(((fPlain)sym(lib, "fmi2ExitInitializationMode"))(c), "fmi2ExitInitializationMode");
    for (k = 0; k < steps; k++) check(((fDoStep)sym(lib, "fmi2DoStep"))(c, k * h, h, 1), "fmi2DoStep");
    getReal = (fGetReal)sym(lib, "fmi2GetReal");
    getInteger = (fGetInt)sym(lib, "fmi2GetInteger");
    getBoolean = (fGetInt)sym(lib, "fmi2GetBoolean");
    printf("VALUES");
    for (a = 4; a < argc; a++) {
        fmi2ValueReference vr;
        double r;
        int n;
        if (strlen(argv[a]) < 3 || argv[a][1] != ':') return 1;
        vr = (fmi2ValueReference)strtoul(argv[a] + 2, &end, 10);
        if (*end) return 1;
        if (argv[a][0] == 'r') { check(getReal(c, &vr, 1, &r), "fmi2GetReal"); printf(" %.17g", r); }
        else if (argv[a][0] == 'i') { check(getInteger(c, &vr, 1, &n), "fmi2GetInteger"); printf(" %d", n); }
        else if (argv[a][0] == 'b') { check(getBoolean(c, &vr, 1, &n), "fmi2GetBoolean"); printf(" %d", n != 0); }
        else return 1;
    }
    printf("\n");
    check(((fPlain)sym(lib, "fmi2Terminate"))(c), "fmi2Terminate");
    ((fFree)sym(lib, "fmi2FreeInstance"))(c);
    printf("DONE\n");
    return 0;
}
