/*
 * Per-step cost of a controller FMU in C (used by benchmarks/bench_native.py): no Python, no ctypes in the timed
 * path.  It loads an extracted FMU with dlopen, instantiates and initialises it, then for each row of an input
 * file sets the Real inputs, calls fmi2DoStep and reads two Integer outputs (the mode and the MPC call counter),
 * timing the fmi2DoStep call alone and the whole set + step + get with CLOCK_MONOTONIC.
 *
 * Usage:
 *   native_step FMU_DIR INPUTS --in VR,VR,... --mode VR --calls VR [--dt H]
 *
 *   INPUTS  one row per step: the values of the --in value references, separated by blanks
 *
 * Output, one line per step: "<mode> <1 if the MPC was called at this step, else 0> <ns of fmi2DoStep>
 * <ns of set + step + get>", then "DONE".  The exit status is 0 only if every FMI call returned fmi2OK or
 * fmi2Warning.
 */
#define _XOPEN_SOURCE 700
#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2FunctionTypes.h"

#define MAX_IN 32

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    va_list ap;
    (void)env;
    fprintf(stderr, "LOG [%s] status=%d category=%s: ", name ? name : "?", (int)status, category ? category : "");
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fputc('\n', stderr);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void fail(const char *what) {
    fprintf(stderr, "native_step: %s\n", what);
    exit(1);
}

static void check(fmi2Status st, const char *what) {
    if (st > fmi2Warning) {
        fprintf(stderr, "native_step: %s returned status %d\n", what, (int)st);
        exit(2);
    }
}

static char *read_text(const char *path) {
    FILE *fh = fopen(path, "rb");
    long n;
    char *buf;
    if (!fh) return NULL;
    if (fseek(fh, 0, SEEK_END) != 0 || (n = ftell(fh)) < 0 || fseek(fh, 0, SEEK_SET) != 0) {
        fclose(fh);
        return NULL;
    }
    buf = malloc((size_t)n + 1);
    if (!buf || fread(buf, 1, (size_t)n, fh) != (size_t)n) {
        fclose(fh);
        free(buf);
        return NULL;
    }
    buf[n] = '\0';
    fclose(fh);
    return buf;
}

static int xml_attr(const char *xml, const char *attr, char *out, size_t n) {
    char key[64];
    const char *p, *q;
    snprintf(key, sizeof key, " %s=\"", attr);
    p = strstr(xml, key);
    if (!p) return -1;
    p += strlen(key);
    q = strchr(p, '"');
    if (!q || (size_t)(q - p) >= n) return -1;
    memcpy(out, p, (size_t)(q - p));
    out[q - p] = '\0';
    return 0;
}

static void *sym(void *lib, const char *name) {
    void *p = dlsym(lib, name);
    if (!p) fail("a symbol of the FMI 2.0 API is missing");
    return p;
}

static long long ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static size_t parse_vrs(char *text, fmi2ValueReference *out) {
    size_t n = 0;
    char *tok = strtok(text, ",");
    while (tok && n < MAX_IN) {
        out[n++] = (fmi2ValueReference)strtoul(tok, NULL, 10);
        tok = strtok(NULL, ",");
    }
    return n;
}

int main(int argc, char **argv) {
    char dir[PATH_MAX], path[PATH_MAX + 512], uri[PATH_MAX + 32], id[256], guid[256];
    fmi2ValueReference in_vr[MAX_IN], out_vr[2];
    size_t n_in = 0;
    int have_mode = 0, have_calls = 0, a;
    double dt = 1e-3, values[MAX_IN];
    char *xml, *text, *p, *end;
    void *lib;
    fmi2Component c;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *freeInstance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2SetRealTYPE *setReal;
    fmi2GetIntegerTYPE *getInteger;
    fmi2DoStepTYPE *doStep;
    long k = 0;
    fmi2Integer last_calls = 0;

    if (argc < 3) fail("usage: native_step FMU_DIR INPUTS --in VR,... --mode VR --calls VR [--dt H]");
    for (a = 3; a + 1 < argc; a += 2) {
        if (!strcmp(argv[a], "--in")) n_in = parse_vrs(argv[a + 1], in_vr);
        else if (!strcmp(argv[a], "--mode")) out_vr[0] = (fmi2ValueReference)strtoul(argv[a + 1], NULL, 10), have_mode = 1;
        else if (!strcmp(argv[a], "--calls")) out_vr[1] = (fmi2ValueReference)strtoul(argv[a + 1], NULL, 10), have_calls = 1;
        else if (!strcmp(argv[a], "--dt")) dt = strtod(argv[a + 1], NULL);
        else fail("unknown option");
    }
    if (a != argc || !n_in || !have_mode || !have_calls || !(dt > 0.0)) fail("bad command line");
    if (!realpath(argv[1], dir)) fail("the FMU folder does not exist");
    snprintf(path, sizeof path, "%s/modelDescription.xml", dir);
    xml = read_text(path);
    if (!xml || xml_attr(xml, "modelIdentifier", id, sizeof id) || xml_attr(xml, "guid", guid, sizeof guid))
        fail("cannot read modelDescription.xml");
    free(xml);
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) fail(dlerror());
    *(void **)&instantiate = sym(lib, "fmi2Instantiate");
    *(void **)&freeInstance = sym(lib, "fmi2FreeInstance");
    *(void **)&setup = sym(lib, "fmi2SetupExperiment");
    *(void **)&enter = sym(lib, "fmi2EnterInitializationMode");
    *(void **)&exit_init = sym(lib, "fmi2ExitInitializationMode");
    *(void **)&terminate = sym(lib, "fmi2Terminate");
    *(void **)&setReal = sym(lib, "fmi2SetReal");
    *(void **)&getInteger = sym(lib, "fmi2GetInteger");
    *(void **)&doStep = sym(lib, "fmi2DoStep");
    text = read_text(argv[2]);
    if (!text) fail("cannot read the inputs");

    c = instantiate("controller", fmi2CoSimulation, guid, uri, &callbacks, fmi2False, fmi2False);
    if (!c) fail("fmi2Instantiate failed");
    check(setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment");
    check(enter(c), "fmi2EnterInitializationMode");
    check(exit_init(c), "fmi2ExitInitializationMode");
    p = text;
    for (;;) {
        fmi2Integer out[2];
        long long t0, t1, t2, t3;
        size_t i;
        while (*p == ' ' || *p == '\n' || *p == '\r' || *p == '\t') p++;
        if (!*p) break;
        for (i = 0; i < n_in; i++) {
            values[i] = strtod(p, &end);
            if (end == p) fail("a bad number in the inputs");
            p = end;
        }
        t0 = ns();
        check(setReal(c, in_vr, n_in, values), "fmi2SetReal");
        t1 = ns();
        check(doStep(c, (double)k * dt, dt, fmi2True), "fmi2DoStep");
        t2 = ns();
        check(getInteger(c, out_vr, 2, out), "fmi2GetInteger");
        t3 = ns();
        printf("%d %d %lld %lld\n", (int)out[0], out[1] != last_calls, t2 - t1, t3 - t0);
        last_calls = out[1];
        k++;
    }
    check(terminate(c), "fmi2Terminate");
    freeInstance(c);
    dlclose(lib);
    free(text);
    printf("DONE\n");
    return 0;
}
