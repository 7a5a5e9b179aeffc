/*
 * The C host of `unicycle-cosim check --hosts`: loads an extracted FMI 2.0
 * co-simulation FMU the way a tool that is not a Python process does
 * (fmi_host.h: dlopen with RTLD_NOW | RTLD_LOCAL), initialises it at t = 0,
 * makes N steps of H and prints the final values of the outputs asked for.
 *
 * Usage: check_host FMU_DIR STEPS H [r:VR|i:VR|b:VR ...]
 *
 * Output: one line "VALUES v1 v2 ..." (Reals with 17 significant digits,
 * Integers and Booleans as integers), then "DONE".  Exit status 0 when
 * every call returned fmi2OK or fmi2Warning; 1 for bad arguments or an
 * unreadable model description, 2 for a binary that does not load or a
 * failed FMI call (named on stderr), 3 for a missing symbol.  The FMU's log
 * goes to stderr.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi_host.h"

int main(int argc, char **argv) {
    HostFmu fmu;
    char *end;
    long steps, k;
    double h;
    fmi2Component c;
    int a;

    if (argc < 4) { fprintf(stderr, "usage: %s FMU_DIR STEPS H [r:VR ...]\n", argv[0]); return 1; }
    steps = strtol(argv[2], &end, 10);
    if (*end || steps < 0) return 1;
    h = strtod(argv[3], &end);
    if (*end || !(h > 0.0)) return 1;
    switch (host_load(&fmu, argv[1])) {
    case HOST_LOADED: break;
    case HOST_NO_FOLDER: fprintf(stderr, "usage: %s FMU_DIR STEPS H [r:VR ...]\n", argv[0]); return 1;
    case HOST_NO_DESCRIPTION: fprintf(stderr, "%s\n", fmu.error); return 1;
    case HOST_NO_LIBRARY: fprintf(stderr, "%s\n", fmu.error); return 2;
    case HOST_NO_SYMBOL: fprintf(stderr, "%s\n", fmu.error); return 3;
    }
    c = host_instantiate(&fmu, "check", 0);
    host_initialize(&fmu, c, NULL);
    for (k = 0; k < steps; k++) host_check(fmu.doStep(c, k * h, h, 1), "fmi2DoStep", &fmu, k * h);
    printf("VALUES");
    for (a = 4; a < argc; a++) {
        fmi2ValueReference vr;
        double r;
        int n;
        if (strlen(argv[a]) < 3 || argv[a][1] != ':') return 1;
        vr = (fmi2ValueReference)strtoul(argv[a] + 2, &end, 10);
        if (*end) return 1;
        if (argv[a][0] == 'r') {
            host_check(fmu.getReal(c, &vr, 1, &r), "fmi2GetReal", &fmu, steps * h);
            printf(" %.17g", r);
        } else if (argv[a][0] == 'i') {
            host_check(fmu.getInteger(c, &vr, 1, &n), "fmi2GetInteger", &fmu, steps * h);
            printf(" %d", n);
        } else if (argv[a][0] == 'b') {
            host_check(fmu.getBoolean(c, &vr, 1, &n), "fmi2GetBoolean", &fmu, steps * h);
            printf(" %d", n != 0);
        } else {
            return 1;
        }
    }
    printf("\n");
    host_finish(&fmu, c, steps * h);
    printf("DONE\n");
    return 0;
}
