/*
 * Per-step cost of a controller FMU in C (used by benchmarks/bench_native.py): no Python, no ctypes in the timed
 * path.  It loads an extracted FMU with dlopen (orchestrator/check/fmi_host.h), instantiates and initialises it,
 * then for each row of an input file sets the Real inputs, calls fmi2DoStep and reads two Integer outputs (the mode
 * and the MPC call counter), timing the fmi2DoStep call alone and the whole set + step + get with CLOCK_MONOTONIC.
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
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi_host.h"

#define MAX_IN 32

static void fail(const char *what) {
    fprintf(stderr, "native_step: %s\n", what);
    exit(1);
}

static long long ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

int main(int argc, char **argv) {
    HostFmu fmu;
    fmi2ValueReference in_vr[MAX_IN], out_vr[2];
    size_t n_in = 0;
    int have_mode = 0, have_calls = 0, a;
    double dt = 1e-3, values[MAX_IN];
    char *text, *p, *end;
    fmi2Component c;
    long k = 0;
    fmi2Integer last_calls = 0;

    if (argc < 3) fail("usage: native_step FMU_DIR INPUTS --in VR,... --mode VR --calls VR [--dt H]");
    for (a = 3; a + 1 < argc; a += 2) {
        if (!strcmp(argv[a], "--in")) n_in = host_value_references(argv[a + 1], in_vr, MAX_IN);
        else if (!strcmp(argv[a], "--mode")) out_vr[0] = (fmi2ValueReference)strtoul(argv[a + 1], NULL, 10), have_mode = 1;
        else if (!strcmp(argv[a], "--calls")) out_vr[1] = (fmi2ValueReference)strtoul(argv[a + 1], NULL, 10), have_calls = 1;
        else if (!strcmp(argv[a], "--dt")) dt = strtod(argv[a + 1], NULL);
        else fail("unknown option");
    }
    if (a != argc || !n_in || !have_mode || !have_calls || !(dt > 0.0)) fail("bad command line");
    if (host_load(&fmu, argv[1]) != HOST_LOADED) fail(fmu.error);
    text = host_read_text(argv[2]);
    if (!text) fail("cannot read the inputs");

    c = host_instantiate(&fmu, "controller", fmi2False);
    host_initialize(&fmu, c, NULL);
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
        host_check(fmu.setReal(c, in_vr, n_in, values), "fmi2SetReal", &fmu, (double)k * dt);
        t1 = ns();
        host_check(fmu.doStep(c, (double)k * dt, dt, fmi2True), "fmi2DoStep", &fmu, (double)k * dt);
        t2 = ns();
        host_check(fmu.getInteger(c, out_vr, 2, out), "fmi2GetInteger", &fmu, (double)(k + 1) * dt);
        t3 = ns();
        printf("%d %d %lld %lld\n", (int)out[0], out[1] != last_calls, t2 - t1, t3 - t0);
        last_calls = out[1];
        k++;
    }
    host_finish(&fmu, c, (double)k * dt);
    host_unload(&fmu);
    free(text);
    printf("DONE\n");
    return 0;
}
