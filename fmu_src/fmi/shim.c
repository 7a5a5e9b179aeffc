/* The FMU's binary: a C shim in front of pythonfmu's binary (see shim.py for what it does and why).
 *
 * shim.py compiles this file with a generated "shim_config.h" that defines, as C literals:
 *   SHIM_INNER            file name of pythonfmu's binary beside this one
 *   SHIM_GUID             the GUID of modelDescription.xml
 *   SHIM_LIBPYTHON        absolute path of the shared libpython to load with RTLD_GLOBAL
 *   SHIM_PYTHON_HOME      PyConfig.home for a host that runs no Python
 *   SHIM_PYTHON_EXE       PyConfig.executable for such a host
 *   SHIM_PY_VERSION       "3.X." of the building interpreter
 *   SHIM_STATUS_VR        hidden Integer: read the instance's pending status
 *   SHIM_CONTROL_VR       hidden Integer: write SHIM_CONTROL_RELEASE to drop the run-time objects
 *   SHIM_CONTROL_RELEASE
 *   SHIM_STATUS_CELL_VR   hidden String, read-only: address of the instance's own status cell
 *   SHIM_HIDDEN_VR_MIN    value references from here up are refused in every call a host makes
 *   SHIM_MAX_STATE_BYTES  largest serialized FMU state accepted
 *
 * and with fmi2_guard.c, the checks the native FMUs make too (UTF-8, the resource URI, the lists of the instances
 * and FMU states this binary gave out).
 */
#define _GNU_SOURCE
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_guard.h"
#include "shim_config.h"

#define EXPORT __attribute__((visibility("default")))

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

/* ------------------------------------------------------------------ pythonfmu's binary */
#define C fmi2Component c
#define VR const fmi2ValueReference vr[], size_t nvr
/* X(name, parameters, arguments): the calls forwarded as they are (after the shim's checks). */
#define API(X) \
    X(fmi2SetupExperiment, (C, fmi2Boolean a, fmi2Real t0, fmi2Boolean b, fmi2Real t1), (c, a, t0, b, t1)) \
    X(fmi2EnterInitializationMode, (C), (c)) \
    X(fmi2ExitInitializationMode, (C), (c)) \
    X(fmi2Terminate, (C), (c)) \
    X(fmi2GetReal, (C, VR, fmi2Real v[]), (c, vr, nvr, v)) \
    X(fmi2GetInteger, (C, VR, fmi2Integer v[]), (c, vr, nvr, v)) \
    X(fmi2GetBoolean, (C, VR, fmi2Boolean v[]), (c, vr, nvr, v)) \
    X(fmi2GetString, (C, VR, fmi2String v[]), (c, vr, nvr, v)) \
    X(fmi2SetReal, (C, VR, const fmi2Real v[]), (c, vr, nvr, v)) \
    X(fmi2SetInteger, (C, VR, const fmi2Integer v[]), (c, vr, nvr, v)) \
    X(fmi2SetBoolean, (C, VR, const fmi2Boolean v[]), (c, vr, nvr, v)) \
    X(fmi2SetString, (C, VR, const fmi2String v[]), (c, vr, nvr, v)) \
    X(fmi2GetFMUstate, (C, fmi2FMUstate *s), (c, s)) \
    X(fmi2SetFMUstate, (C, fmi2FMUstate s), (c, s)) \
    X(fmi2FreeFMUstate, (C, fmi2FMUstate *s), (c, s)) \
    X(fmi2SerializedFMUstateSize, (C, fmi2FMUstate s, size_t *n), (c, s, n)) \
    X(fmi2SerializeFMUstate, (C, fmi2FMUstate s, fmi2Byte b[], size_t n), (c, s, b, n)) \
    X(fmi2DeSerializeFMUstate, (C, const fmi2Byte b[], size_t n, fmi2FMUstate *s), (c, b, n, s)) \
    X(fmi2DoStep, (C, fmi2Real t, fmi2Real h, fmi2Boolean nop), (c, t, h, nop)) \
    X(fmi2GetStatus, (C, const fmi2StatusKind k, fmi2Status *v), (c, k, v)) \
    X(fmi2GetRealStatus, (C, const fmi2StatusKind k, fmi2Real *v), (c, k, v)) \
    X(fmi2GetIntegerStatus, (C, const fmi2StatusKind k, fmi2Integer *v), (c, k, v)) \
    X(fmi2GetBooleanStatus, (C, const fmi2StatusKind k, fmi2Boolean *v), (c, k, v)) \
    X(fmi2GetStringStatus, (C, const fmi2StatusKind k, fmi2String *v), (c, k, v))

typedef fmi2Component (*fmi2Instantiate_t)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                           const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef void (*fmi2FreeInstance_t)(fmi2Component);
typedef fmi2Status (*fmi2Reset_t)(fmi2Component);
#define DECLARE_T(name, params, args) typedef fmi2Status(*name##_t) params;
API(DECLARE_T)

static struct {
    fmi2Instantiate_t fmi2Instantiate;
    fmi2FreeInstance_t fmi2FreeInstance;
    fmi2Reset_t fmi2Reset;
#define DECLARE_MEMBER(name, params, args) name##_t name;
    API(DECLARE_MEMBER)
} inner;

static void (*inner_drop_global_state)(void);
static pthread_mutex_t load_lock = PTHREAD_MUTEX_INITIALIZER;
static pthread_mutex_t instantiate_lock = PTHREAD_MUTEX_INITIALIZER;
static int load_state = 0; /* 0 not tried, 1 loaded, -1 failed */
static char load_error[2048];

static void *must_sym(void *lib, const char *name) {
    void *p = dlsym(lib, name);
    if (!p && !load_error[0]) snprintf(load_error, sizeof load_error, "symbol %s missing in %s", name, SHIM_INNER);
    return p;
}

static int start_python(void) {
    PyStatus st;
    PyConfig cfg;
    if (Py_IsInitialized()) return 0; /* Python host, e.g. FMPy: use its interpreter */
    PyConfig_InitIsolatedConfig(&cfg);
    cfg.site_import = 0;
    cfg.install_signal_handlers = 0;
    cfg.write_bytecode = 0;
    st = PyConfig_SetBytesString(&cfg, &cfg.home, SHIM_PYTHON_HOME);
    if (!PyStatus_Exception(st)) st = PyConfig_SetBytesString(&cfg, &cfg.executable, SHIM_PYTHON_EXE);
    if (!PyStatus_Exception(st)) st = Py_InitializeFromConfig(&cfg);
    PyConfig_Clear(&cfg);
    if (PyStatus_Exception(st)) {
        snprintf(load_error, sizeof load_error, "cannot start Python (home %s): %s", SHIM_PYTHON_HOME,
                 st.err_msg ? st.err_msg : "unknown error");
        return -1;
    }
    PyEval_SaveThread(); /* release the GIL; pythonfmu takes it with PyGILState_Ensure */
    return 0;
}

static int load_inner(void) {
    Dl_info info;
    char path[4096];
    char *slash;
    void *lib;
    pthread_mutex_lock(&load_lock);
    if (load_state != 0) { pthread_mutex_unlock(&load_lock); return load_state > 0 ? 0 : -1; }
    load_state = -1;
    {
        /* A Python host of another version would get a second, incompatible runtime. */
        const char *(*host_version)(void) = (const char *(*)(void))dlsym(RTLD_DEFAULT, "Py_GetVersion");
        if (host_version && strncmp(host_version(), SHIM_PY_VERSION, strlen(SHIM_PY_VERSION)) != 0) {
            snprintf(load_error, sizeof load_error, "FMU built for Python %s cannot run in a Python %.16s host",
                     SHIM_PY_VERSION, host_version());
            goto out;
        }
    }
    if (!dlopen(SHIM_LIBPYTHON, RTLD_NOW | RTLD_GLOBAL | RTLD_NODELETE)) {
        snprintf(load_error, sizeof load_error, "cannot load %s: %s", SHIM_LIBPYTHON, dlerror());
        goto out;
    }
    if (start_python() != 0) goto out;
    if (!dladdr((void *)&load_inner, &info) || !info.dli_fname) {
        snprintf(load_error, sizeof load_error, "dladdr failed");
        goto out;
    }
    snprintf(path, sizeof path, "%s", info.dli_fname);
    slash = strrchr(path, '/');
    if (slash) slash[1] = '\0'; else path[0] = '\0';
    strncat(path, SHIM_INNER, sizeof path - strlen(path) - 1);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL | RTLD_NODELETE);
    if (!lib) {
        snprintf(load_error, sizeof load_error, "cannot load %s: %s", path, dlerror());
        goto out;
    }
    inner.fmi2Instantiate = (fmi2Instantiate_t)must_sym(lib, "fmi2Instantiate");
    inner.fmi2FreeInstance = (fmi2FreeInstance_t)must_sym(lib, "fmi2FreeInstance");
    inner.fmi2Reset = (fmi2Reset_t)must_sym(lib, "fmi2Reset");
#define LOAD_MEMBER(name, params, args) inner.name = (name##_t)must_sym(lib, #name);
    API(LOAD_MEMBER)
    inner_drop_global_state = (void (*)(void))dlsym(lib, "finalizePythonInterpreter");
    if (!load_error[0]) load_state = 1;
out:
    pthread_mutex_unlock(&load_lock);
    return load_state > 0 ? 0 : -1;
}

/* ------------------------------------------------------------------ instances */
/* Per instance: the host's callbacks, the logger wrapper handed to pythonfmu, and the status cell.
   pythonfmu passes the message as the printf *format* (a '%' in a Python message would be undefined
   behaviour in the host) and drops every message, errors included, if loggingOn is false.  The inner
   instance therefore always logs, and shim_logger forwards the text as "%s": warnings and worse always, OK
   messages only while debug logging is on (fmi2Instantiate's loggingOn / fmi2SetDebugLogging). */
typedef struct shim_env {
    fmi2CallbackFunctions host;
    fmi2CallbackFunctions mine;
    fmi2Component component;
    char name[256];
    int debug;
    /* The Python instance's own status cell (memory it owns), or NULL: then the status is asked by a call. */
    volatile int *cell;
} shim_env;
/* Every instance this binary gave out, with its shim_env; any other pointer a host passes is refused. */
static Fmi2gHandles envs = FMI2G_HANDLES_INIT;

/* The instance's shim_env (taken out of the list with `unlink`), or NULL if c is not a live instance. */
static shim_env *find_env(fmi2Component c, int unlink) {
    if (load_state <= 0) return NULL;
    return (shim_env *)(unlink ? fmi2g_handle_remove(&envs, c) : fmi2g_handle_owner(&envs, c));
}

/* Log an error of the shim's own to the host. */
static void shim_error(shim_env *env, const char *fmt, ...) {
    char text[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    env->host.logger(env->host.componentEnvironment, env->name, fmi2Error, "logStatusError", "%s", text);
}

static void shim_logger(fmi2ComponentEnvironment e, fmi2String name, fmi2Status st, fmi2String cat,
                        fmi2String msg, ...) {
    shim_env *env = (shim_env *)e;
    if (!env || !env->host.logger || !msg) return;
    if (st == fmi2OK && !env->debug) return;
    env->host.logger(env->host.componentEnvironment, name, st, cat ? cat : "logAll", "%s", msg);
}

/* Worse of the wrapper's status and the Python instance's pending status, asked by a call. */
static fmi2Status merge(fmi2Component c, fmi2Status st) {
    const fmi2ValueReference vr = SHIM_STATUS_VR;
    fmi2Integer pending = 0;
    if (st == fmi2Fatal) return st;
    if (inner.fmi2GetInteger(c, &vr, 1, &pending) != fmi2OK) return fmi2Error;
    return pending > (fmi2Integer)st ? (fmi2Status)pending : st;
}

/* merge() without a call into Python when the instance keeps its status in its cell. */
static fmi2Status merge_env(shim_env *env, fmi2Status st) {
    int pending;
    if (env->cell == NULL) return merge(env->component, st);
    pending = *env->cell;
    *env->cell = 0;
    if (st == fmi2Fatal) return st;
    return pending > (int)st ? (fmi2Status)pending : st;
}

/* Ask the (new) Python instance where it keeps its status.  The address comes from the instance itself,
   through a reference no host can write (the shim refuses hidden references from hosts, and the instance
   refuses to set it); a host's value is never taken for an address. */
static void attach_cell(shim_env *env) {
    const fmi2ValueReference vr = SHIM_STATUS_CELL_VR;
    fmi2String text = NULL;
    char *end = NULL;
    unsigned long long address;
    env->cell = NULL;
    if (inner.fmi2GetString(env->component, &vr, 1, &text) > fmi2Warning || text == NULL || !text[0]) return;
    address = strtoull(text, &end, 10);
    if (end == text || *end != '\0' || address == 0) return;
    env->cell = (volatile int *)(uintptr_t)address;
}

/* Tell the Python instance to drop its run-time objects (casadi Functions) before it goes. */
static void release(shim_env *env) {
    const fmi2ValueReference vr = SHIM_CONTROL_VR;
    const fmi2Integer v = SHIM_CONTROL_RELEASE;
    env->cell = NULL; /* from now on the instance keeps its status itself */
    inner.fmi2SetInteger(env->component, &vr, 1, &v);
}

/* ------------------------------------------------------------------ FMU states */
/* Every state handle this binary gave out (fmi2GetFMUstate, fmi2DeSerializeFMUstate), with the instance that
   made it; a handle not in the list (never given, freed, of another FMU, of a freed instance) is refused. */
static Fmi2gHandles states = FMI2G_HANDLES_INIT;

static int unknown_state(shim_env *env, const char *fn, fmi2FMUstate s) {
    if (fmi2g_handle_owner(&states, s) != NULL) return 0;
    shim_error(env, "%s: unknown FMU state %p (not made by fmi2GetFMUstate or fmi2DeSerializeFMUstate of this FMU, "
               "or already freed)", fn, s);
    return 1;
}

/* ------------------------------------------------------------------ argument checks */
static int null_argument(shim_env *env, const char *fn, const void *p, const char *what) {
    if (p != NULL) return 0;
    shim_error(env, "%s: %s must not be NULL", fn, what);
    return 1;
}

/* The references a host passes: arrays present, and none of the shim's hidden ones. */
static int bad_references(shim_env *env, const char *fn, const fmi2ValueReference vr[], size_t nvr,
                          const void *values) {
    size_t i;
    if (nvr == 0) return 0;
    if (null_argument(env, fn, vr, "the value reference array")) return 1;
    if (null_argument(env, fn, values, "the value array")) return 1;
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= SHIM_HIDDEN_VR_MIN) {
            shim_error(env, "%s: unknown value reference %u", fn, vr[i]);
            return 1;
        }
    }
    return 0;
}

/* Whether the NUL-terminated s is valid UTF-8. */
static int valid_text(const char *s) {
    return fmi2g_valid_utf8((const unsigned char *)s, strlen(s));
}

static int bad_strings(shim_env *env, const fmi2ValueReference vr[], size_t nvr, const fmi2String v[]) {
    size_t i;
    for (i = 0; i < nvr; i++) {
        if (v[i] == NULL) {
            shim_error(env, "fmi2SetString: the value for reference %u is NULL", vr[i]);
            return 1;
        }
        if (!valid_text(v[i])) {
            shim_error(env, "fmi2SetString: the value for reference %u is not valid UTF-8", vr[i]);
            return 1;
        }
    }
    return 0;
}

/* fmuResourceLocation as pythonfmu 0.7.0 can read it.  pythonfmu strips "file://" and decodes only "%20", so a
   URI with other escapes (a host that encodes '@', '%', '+' or non-ASCII letters, as fmpy does) would name a
   folder that does not exist, and pythonfmu crashes on it.  Decode the URI here, check that the folder exists,
   and hand pythonfmu "file://" + the path with spaces as "%20".  Returns NULL (and why) if that is impossible. */
static const char *resource_uri(const char *location, char *out, size_t size, const char **why) {
    char path[FMI2G_PATH_BYTES];
    size_t used;
    const char *p;
    if ((*why = fmi2g_resource_path(location, path)) != NULL) return NULL;
    if (strstr(path, "%20") != NULL) {
        *why = "the FMU's folder name contains \"%20\", which pythonfmu would read as a space: move it elsewhere";
        return NULL;
    }
    if ((*why = fmi2g_folder_problem(path)) != NULL) return NULL;
    used = (size_t)snprintf(out, size, "file://");
    for (p = path; *p; p++) {
        const char *piece = *p == ' ' ? "%20" : NULL;
        size_t len = piece ? 3 : 1;
        if (used + len >= size) { *why = "fmuResourceLocation is too long"; return NULL; }
        if (piece) memcpy(out + used, piece, 3); else out[used] = *p;
        used += len;
    }
    out[used] = '\0';
    return out;
}

/* ------------------------------------------------------------------ exported API */
EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                                     const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    const char *why = NULL;
    char location[8192];
    fmi2Component c;
    shim_env *env;
    if (!cb || !cb->logger) return NULL; /* a logger is mandatory in FMI 2.0 */
    if (!name || !name[0]) why = "instanceName must be a non-empty string";
    else if (!valid_text(name)) why = "instanceName must be valid UTF-8";
    else if (!cb->allocateMemory || !cb->freeMemory) why = "allocateMemory and freeMemory callbacks are required";
    else if (type != fmi2CoSimulation) why = "this FMU supports fmi2CoSimulation only";
    else if (!guid || strcmp(guid, SHIM_GUID) != 0) why = "GUID does not match modelDescription.xml (" SHIM_GUID ")";
    else if (!resources || !resources[0]) why = "fmuResourceLocation is required";
    else if (!valid_text(resources)) why = "fmuResourceLocation must be valid UTF-8";
    else if (!resource_uri(resources, location, sizeof location, &why)) {}
    else if (load_inner() != 0) why = load_error;
    if (why) {
        cb->logger(cb->componentEnvironment, name ? name : "", fmi2Error, "logStatusError", "%s", why);
        return NULL;
    }
    env = (shim_env *)calloc(1, sizeof *env);
    if (!env) return NULL;
    env->host = *cb;
    env->mine = *cb;
    env->mine.logger = shim_logger;
    env->mine.componentEnvironment = env;
    env->debug = logging != 0;
    snprintf(env->name, sizeof env->name, "%s", name);
    pthread_mutex_lock(&instantiate_lock);
    c = inner.fmi2Instantiate(name, type, guid, location, &env->mine, visible, 1);
    /* pythonfmu keeps a global shared_ptr to its interpreter state that is
       released twice at process exit (static destructor and the
       finalizePythonInterpreter fini function): a use-after-free that
       corrupts the heap.  Every instance holds its own reference, so drop
       the global one now; both exit-time releases then see null. */
    if (inner_drop_global_state) inner_drop_global_state();
    pthread_mutex_unlock(&instantiate_lock);
    if (!c) { free(env); return NULL; }
    env->component = c;
    attach_cell(env);
    if (fmi2g_handle_add(&envs, c, env) != 0) {
        shim_error(env, "fmi2Instantiate: out of memory");
        release(env);
        inner.fmi2FreeInstance(c);
        free(env);
        return NULL;
    }
    return c;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    shim_env *env = find_env(c, 1);
    fmi2FMUstate s;
    if (env == NULL) return; /* not an instance of this FMU, or freed already */
    while ((s = fmi2g_handle_remove_owned(&states, c)) != NULL) inner.fmi2FreeFMUstate(c, &s);
    release(env);
    inner.fmi2FreeInstance(c);
    free(env);
}

EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    shim_env *env = find_env(c, 0);
    fmi2Status st;
    if (env == NULL) return fmi2Error;
    release(env);
    st = merge(c, inner.fmi2Reset(c)); /* a new Python instance: ask it, then ask for its cell */
    attach_cell(env);
    return st;
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    shim_env *env = find_env(c, 0);
    (void)cat;
    if (env == NULL) return fmi2Error;
    if (n > 0 && null_argument(env, "fmi2SetDebugLogging", cat, "categories")) return fmi2Error;
    env->debug = on != 0;
    return fmi2OK;
}

/* The life-cycle calls go through as they are; the Python instance checks their arguments. */
#define FORWARD(name, params, args) \
    EXPORT fmi2Status name params { \
        shim_env *env = find_env(c, 0); \
        if (env == NULL) return fmi2Error; \
        return merge_env(env, inner.name args); \
    }
FORWARD(fmi2SetupExperiment, (C, fmi2Boolean a, fmi2Real t0, fmi2Boolean b, fmi2Real t1), (c, a, t0, b, t1))
FORWARD(fmi2EnterInitializationMode, (C), (c))
FORWARD(fmi2ExitInitializationMode, (C), (c))
FORWARD(fmi2Terminate, (C), (c))
FORWARD(fmi2DoStep, (C, fmi2Real t, fmi2Real h, fmi2Boolean nop), (c, t, h, nop))

/* Get and set: the arrays are there and no reference is one of the shim's own. */
#define GETSET(name, type, extra) \
    EXPORT fmi2Status name(C, VR, type v[]) { \
        shim_env *env = find_env(c, 0); \
        if (env == NULL) return fmi2Error; \
        if (bad_references(env, #name, vr, nvr, v)) return fmi2Error; \
        extra \
        return merge_env(env, inner.name(c, vr, nvr, v)); \
    }
GETSET(fmi2GetReal, fmi2Real, )
GETSET(fmi2GetInteger, fmi2Integer, )
GETSET(fmi2GetBoolean, fmi2Boolean, )
GETSET(fmi2GetString, fmi2String, )
GETSET(fmi2SetReal, const fmi2Real, )
GETSET(fmi2SetInteger, const fmi2Integer, )
GETSET(fmi2SetBoolean, const fmi2Boolean, )
GETSET(fmi2SetString, const fmi2String, if (bad_strings(env, vr, nvr, v)) return fmi2Error;)

/* Status queries: the result pointer must be there. */
#define STATUS(name, type) \
    EXPORT fmi2Status name(C, const fmi2StatusKind k, type *v) { \
        shim_env *env = find_env(c, 0); \
        if (env == NULL) return fmi2Error; \
        if (null_argument(env, #name, v, "the result pointer")) return fmi2Error; \
        return merge_env(env, inner.name(c, k, v)); \
    }
STATUS(fmi2GetStatus, fmi2Status)
STATUS(fmi2GetRealStatus, fmi2Real)
STATUS(fmi2GetIntegerStatus, fmi2Integer)
STATUS(fmi2GetBooleanStatus, fmi2Boolean)
STATUS(fmi2GetStringStatus, fmi2String)

/* Capabilities the model description does not declare. */
#define UNSUPPORTED(name, params) \
    EXPORT fmi2Status name params { \
        shim_env *env = find_env(c, 0); \
        if (env == NULL) return fmi2Error; \
        shim_error(env, "%s is not supported by this FMU", #name); \
        return fmi2Error; \
    }
UNSUPPORTED(fmi2GetDirectionalDerivative, (C, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[],
                                           size_t nz, const fmi2Real dz[], fmi2Real dv[]))
UNSUPPORTED(fmi2SetRealInputDerivatives, (C, VR, const fmi2Integer o[], const fmi2Real v[]))
UNSUPPORTED(fmi2GetRealOutputDerivatives, (C, VR, const fmi2Integer o[], fmi2Real v[]))
UNSUPPORTED(fmi2CancelStep, (C))

/* FMU states: only handles this binary gave out, buffers of the right size, blobs of a bounded size. */
EXPORT fmi2Status fmi2GetFMUstate(C, fmi2FMUstate *s) {
    shim_env *env = find_env(c, 0);
    fmi2FMUstate fresh = NULL, old;
    fmi2Status st;
    if (env == NULL) return fmi2Error;
    if (null_argument(env, "fmi2GetFMUstate", s, "the state pointer")) return fmi2Error;
    st = merge_env(env, inner.fmi2GetFMUstate(c, &fresh));
    if (st > fmi2Warning || fresh == NULL || fmi2g_handle_add(&states, fresh, c) != 0) {
        if (fresh != NULL) inner.fmi2FreeFMUstate(c, &fresh);
        return st > fmi2Warning ? st : fmi2Error;
    }
    old = *s;
    if (old != NULL && fmi2g_handle_remove(&states, old) != NULL) inner.fmi2FreeFMUstate(c, &old); /* replaced */
    *s = fresh;
    return st;
}

EXPORT fmi2Status fmi2SetFMUstate(C, fmi2FMUstate s) {
    shim_env *env = find_env(c, 0);
    if (env == NULL) return fmi2Error;
    if (unknown_state(env, "fmi2SetFMUstate", s)) return fmi2Error;
    return merge_env(env, inner.fmi2SetFMUstate(c, s));
}

EXPORT fmi2Status fmi2FreeFMUstate(C, fmi2FMUstate *s) {
    shim_env *env = find_env(c, 0);
    fmi2FMUstate taken;
    if (env == NULL) return fmi2Error;
    if (null_argument(env, "fmi2FreeFMUstate", s, "the state pointer")) return fmi2Error;
    if (*s == NULL) return fmi2OK; /* the standard: a NULL state is ignored */
    if (unknown_state(env, "fmi2FreeFMUstate", *s)) return fmi2Error;
    taken = *s;
    fmi2g_handle_remove(&states, taken);
    *s = NULL;
    return merge_env(env, inner.fmi2FreeFMUstate(c, &taken));
}

/* The (de)serialisation hooks of the Python side are static: their status is always asked by a call. */
EXPORT fmi2Status fmi2SerializedFMUstateSize(C, fmi2FMUstate s, size_t *n) {
    shim_env *env = find_env(c, 0);
    if (env == NULL) return fmi2Error;
    if (null_argument(env, "fmi2SerializedFMUstateSize", n, "the size pointer")) return fmi2Error;
    if (unknown_state(env, "fmi2SerializedFMUstateSize", s)) return fmi2Error;
    return merge(c, inner.fmi2SerializedFMUstateSize(c, s, n));
}

EXPORT fmi2Status fmi2SerializeFMUstate(C, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    shim_env *env = find_env(c, 0);
    size_t size = 0;
    fmi2Status st;
    if (env == NULL) return fmi2Error;
    if (unknown_state(env, "fmi2SerializeFMUstate", s)) return fmi2Error;
    if (null_argument(env, "fmi2SerializeFMUstate", b, "the byte buffer")) return fmi2Error;
    st = merge(c, inner.fmi2SerializedFMUstateSize(c, s, &size));
    if (st > fmi2Warning) return st;
    if (n < size) {
        shim_error(env, "fmi2SerializeFMUstate: the buffer holds %zu bytes, the state needs %zu "
                   "(fmi2SerializedFMUstateSize)", n, size);
        return fmi2Error;
    }
    return merge(c, inner.fmi2SerializeFMUstate(c, s, b, size)); /* pythonfmu copies exactly the size given */
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(C, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    shim_env *env = find_env(c, 0);
    fmi2FMUstate fresh = NULL;
    fmi2Status st;
    if (env == NULL) return fmi2Error;
    if (null_argument(env, "fmi2DeSerializeFMUstate", s, "the state pointer")) return fmi2Error;
    if (n > 0 && null_argument(env, "fmi2DeSerializeFMUstate", b, "the byte buffer")) return fmi2Error;
    if (n > (size_t)SHIM_MAX_STATE_BYTES) {
        shim_error(env, "fmi2DeSerializeFMUstate: %zu bytes is more than a state of this FMU may take (%zu)", n,
                   (size_t)SHIM_MAX_STATE_BYTES);
        return fmi2Error;
    }
    st = merge(c, inner.fmi2DeSerializeFMUstate(c, n > 0 ? b : "", n, &fresh));
    if (st > fmi2Warning || fresh == NULL || fmi2g_handle_add(&states, fresh, c) != 0) {
        if (fresh != NULL) inner.fmi2FreeFMUstate(c, &fresh);
        return st > fmi2Warning ? st : fmi2Error;
    }
    *s = fresh;
    return st;
}
