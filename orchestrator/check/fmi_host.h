/* The FMI 2.0 host helper: what every C host of this project does to run an extracted co-simulation FMU the way
 * a tool that is not a Python process does it, written once.  Its hosts: check_host.c beside it (`unicycle-cosim
 * check --hosts`), the test hosts tests/host/fmi2_host.c and tests/host/fmi2_loop.c, and the benchmark
 * benchmarks/native_step.c; each is compiled with this helper by orchestrator.check.hosts.compile_command.
 *
 * host_load reads the FMU's modelDescription.xml (modelIdentifier, guid), dlopens its binary with RTLD_NOW |
 * RTLD_LOCAL and looks up the functions below; host_callbacks logs the FMU's messages to stderr ("LOG [instance]
 * status=N category=C: message") and gives it calloc and free; host_check ends the host with exit status 2 when a
 * call returned worse than fmi2Warning, naming the call, the FMU and the time on stderr and "FAILED <call>
 * <status> <model>" on stdout.
 *
 * The FMI types are declared here as the FMI 2.0 standard's fmi2TypesPlatform.h and fmi2FunctionTypes.h declare
 * them, so that a host compiles with nothing but a C compiler and libc.
 */
#ifndef UNICYCLE_FMI_HOST_H
#define UNICYCLE_FMI_HOST_H

#include <limits.h>
#include <stddef.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
#define fmi2True 1
#define fmi2False 0
typedef const char *fmi2String;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String,
                                   ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component HostInstantiate(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,
                                      fmi2Boolean, fmi2Boolean);
typedef void HostFreeInstance(fmi2Component);
typedef fmi2Status HostSetupExperiment(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
typedef fmi2Status HostComponentOnly(fmi2Component);
typedef fmi2Status HostGetReal(fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *);
typedef fmi2Status HostSetReal(fmi2Component, const fmi2ValueReference *, size_t, const fmi2Real *);
typedef fmi2Status HostGetInteger(fmi2Component, const fmi2ValueReference *, size_t, fmi2Integer *);
typedef fmi2Status HostSetInteger(fmi2Component, const fmi2ValueReference *, size_t, const fmi2Integer *);
typedef fmi2Status HostSetString(fmi2Component, const fmi2ValueReference *, size_t, const fmi2String *);
typedef fmi2Status HostDoStep(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);

/* an extracted FMU, loaded */
typedef struct {
    char dir[PATH_MAX];               /* its folder, absolute */
    char id[256];                     /* modelIdentifier: the binary is binaries/linux64/<id>.so */
    char guid[256];
    char resources[PATH_MAX + 32];    /* fmuResourceLocation: file://<dir>/resources */
    void *lib;
    HostInstantiate *instantiate;
    HostFreeInstance *freeInstance;
    HostSetupExperiment *setupExperiment;
    HostComponentOnly *enterInitializationMode, *exitInitializationMode, *terminate;
    HostGetReal *getReal;
    HostSetReal *setReal;
    HostGetInteger *getInteger, *getBoolean;
    HostSetInteger *setInteger, *setBoolean;
    HostSetString *setString;
    HostDoStep *doStep;
    char error[2 * PATH_MAX];         /* why host_load failed */
} HostFmu;

/* what host_load found */
typedef enum {
    HOST_LOADED,          /* every function looked up */
    HOST_NO_FOLDER,       /* the folder does not exist */
    HOST_NO_DESCRIPTION,  /* modelDescription.xml unreadable, or without modelIdentifier and guid */
    HOST_NO_LIBRARY,      /* dlopen failed ("dlopen failed: <dlerror>" in error) */
    HOST_NO_SYMBOL        /* a function is missing ("the binary has no symbol <name>" in error) */
} HostLoad;

/* the callbacks every host instantiates with */
extern const fmi2CallbackFunctions host_callbacks;

/* Load the extracted FMU in the folder `dir` into *f; HOST_LOADED, else the reason in f->error. */
HostLoad host_load(HostFmu *f, const char *dir);

/* Return when st is fmi2OK or fmi2Warning; else end the process with exit status 2 (see the header). */
void host_check(fmi2Status st, const char *call, const HostFmu *f, double t);

/* A new instance named `name` (logging on or off); a failure ends the process as host_check does. */
fmi2Component host_instantiate(const HostFmu *f, const char *name, fmi2Boolean logging);

/* fmi2SetupExperiment (from t = 0, no tolerance, no stop time), fmi2EnterInitializationMode, then `initial`
 * (unless NULL: the values a host sets in initialization mode), then fmi2ExitInitializationMode, each checked. */
void host_initialize(const HostFmu *f, fmi2Component c, void (*initial)(const HostFmu *, fmi2Component));

/* fmi2Terminate (checked, at time t) and fmi2FreeInstance. */
void host_finish(const HostFmu *f, fmi2Component c, double t);

/* Unload the FMU's binary (after every instance was freed). */
void host_unload(HostFmu *f);

/* The whole file at `path`, NUL-terminated, malloc'ed; NULL if it cannot be read. */
char *host_read_text(const char *path);

/* The comma-separated value references of `text` (changed by strtok) into out, at most `max`; their number. */
size_t host_value_references(char *text, fmi2ValueReference *out, size_t max);

#endif /* UNICYCLE_FMI_HOST_H */
