"""C shim put in front of pythonfmu's binary, and its compilation.

The FMU's ``binaries/linux64/<id>.so`` is this shim; pythonfmu's
``libpythonfmu-export.so`` (patched by patchelf to name libpython) ships
beside it as ``<id>_pythonfmu.so``.  The shim

1. dlopens the recorded ``libpython3.X.so.1.0`` with ``RTLD_GLOBAL``, so the
   ``Py_*`` symbols are visible to pythonfmu's binary *and* to extension
   modules (numpy, casadi) even when the host loaded the FMU with
   ``RTLD_LOCAL`` (NTNU-IHB/PythonFMU issue 202);
2. if no interpreter runs yet (non-Python host), starts one with an
   isolated ``PyConfig`` whose ``home`` is the build interpreter's base
   prefix -- otherwise ``Py_Initialize`` derives the prefix from the host
   executable or from ``python3`` on ``PATH`` and may load a different
   stdlib -- without ``site`` (the FMU's bootstrap adds the recorded
   site-packages) and without signal handlers.  That interpreter is never
   finalised: CPython/numpy do not support re-initialisation, and objects
   of extension modules (casadi) may crash in ``Py_Finalize``;
3. checks the GUID in ``fmi2Instantiate``, and right after pythonfmu's
   ``fmi2Instantiate`` calls its ``finalizePythonInterpreter()``, which only
   drops pythonfmu's *global* reference to its interpreter state: that
   global is otherwise released twice at process exit (C++ static
   destructor plus the same function registered as ELF destructor), a
   use-after-free that aborts the host with "free(): corrupted unsorted
   chunks"; each instance keeps its own reference;
4. after every call returns the worse of the wrapper's status and the
   pending status of the Python instance (pythonfmu itself can only return
   OK, Discard or Fatal).  Right after instantiation (and reset) it hands
   the instance the address of a per-instance C ``int`` through the hidden
   String value reference ``STATUS_CELL_VR``; the instance keeps its
   pending status there, so the shim reads it without another call into
   Python.  The (de)serialisation calls, whose Python hooks are static, and
   an instance that did not take the cell are asked through the hidden
   Integer value reference ``STATUS_VR`` instead (one more call);
5. before ``fmi2FreeInstance``/``fmi2Reset`` writes ``CONTROL_VR`` so the
   Python instance drops its run-time objects (casadi Functions) first;
6. wraps the host's logger: pythonfmu passes Python's text as the printf
   *format* and drops all messages, errors included, when ``loggingOn`` is
   false; the shim forwards the text as ``"%s"``, warnings and worse
   always, OK messages only with debug logging on.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

from .slave import CONTROL_RELEASE, CONTROL_VR, STATUS_CELL_VR, STATUS_VR

__all__ = ["SHIM_SOURCE", "compile_shim", "c_string"]

SHIM_SOURCE = r"""
#define _GNU_SOURCE
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <dlfcn.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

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

#define C fmi2Component c
#define VR const fmi2ValueReference vr[], size_t nvr
#define API(X) \
    X(fmi2Status, fmi2SetupExperiment, (C, fmi2Boolean a, fmi2Real t0, fmi2Boolean b, fmi2Real t1), (c, a, t0, b, t1)) \
    X(fmi2Status, fmi2EnterInitializationMode, (C), (c)) \
    X(fmi2Status, fmi2ExitInitializationMode, (C), (c)) \
    X(fmi2Status, fmi2Terminate, (C), (c)) \
    X(fmi2Status, fmi2GetReal, (C, VR, fmi2Real v[]), (c, vr, nvr, v)) \
    X(fmi2Status, fmi2GetInteger, (C, VR, fmi2Integer v[]), (c, vr, nvr, v)) \
    X(fmi2Status, fmi2GetBoolean, (C, VR, fmi2Boolean v[]), (c, vr, nvr, v)) \
    X(fmi2Status, fmi2GetString, (C, VR, fmi2String v[]), (c, vr, nvr, v)) \
    X(fmi2Status, fmi2SetReal, (C, VR, const fmi2Real v[]), (c, vr, nvr, v)) \
    X(fmi2Status, fmi2SetInteger, (C, VR, const fmi2Integer v[]), (c, vr, nvr, v)) \
    X(fmi2Status, fmi2SetBoolean, (C, VR, const fmi2Boolean v[]), (c, vr, nvr, v)) \
    X(fmi2Status, fmi2SetString, (C, VR, const fmi2String v[]), (c, vr, nvr, v)) \
    X(fmi2Status, fmi2GetFMUstate, (C, fmi2FMUstate *s), (c, s)) \
    X(fmi2Status, fmi2SetFMUstate, (C, fmi2FMUstate s), (c, s)) \
    X(fmi2Status, fmi2FreeFMUstate, (C, fmi2FMUstate *s), (c, s)) \
    X(fmi2Status, fmi2GetDirectionalDerivative, (C, const fmi2ValueReference u[], size_t nu, \
      const fmi2ValueReference z[], size_t nz, const fmi2Real dz[], fmi2Real dv[]), (c, u, nu, z, nz, dz, dv)) \
    X(fmi2Status, fmi2SetRealInputDerivatives, (C, VR, const fmi2Integer o[], const fmi2Real v[]), (c, vr, nvr, o, v)) \
    X(fmi2Status, fmi2GetRealOutputDerivatives, (C, VR, const fmi2Integer o[], fmi2Real v[]), (c, vr, nvr, o, v)) \
    X(fmi2Status, fmi2DoStep, (C, fmi2Real t, fmi2Real h, fmi2Boolean nop), (c, t, h, nop)) \
    X(fmi2Status, fmi2CancelStep, (C), (c)) \
    X(fmi2Status, fmi2GetStatus, (C, const fmi2StatusKind k, fmi2Status *v), (c, k, v)) \
    X(fmi2Status, fmi2GetRealStatus, (C, const fmi2StatusKind k, fmi2Real *v), (c, k, v)) \
    X(fmi2Status, fmi2GetIntegerStatus, (C, const fmi2StatusKind k, fmi2Integer *v), (c, k, v)) \
    X(fmi2Status, fmi2GetBooleanStatus, (C, const fmi2StatusKind k, fmi2Boolean *v), (c, k, v)) \
    X(fmi2Status, fmi2GetStringStatus, (C, const fmi2StatusKind k, fmi2String *v), (c, k, v))
/* Calls whose Python hooks are static (no instance at hand): their status is always queried. */
#define API_STATIC(X) \
    X(fmi2Status, fmi2SerializedFMUstateSize, (C, fmi2FMUstate s, size_t *n), (c, s, n)) \
    X(fmi2Status, fmi2SerializeFMUstate, (C, fmi2FMUstate s, fmi2Byte b[], size_t n), (c, s, b, n)) \
    X(fmi2Status, fmi2DeSerializeFMUstate, (C, const fmi2Byte b[], size_t n, fmi2FMUstate *s), (c, b, n, s))
#define API_ALL(X) API(X) API_STATIC(X)

typedef fmi2Component (*fmi2Instantiate_t)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                           const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef void (*fmi2FreeInstance_t)(fmi2Component);
typedef fmi2Status (*fmi2Reset_t)(fmi2Component);
#define DECLARE_T(ret, name, params, args) typedef ret(*name##_t) params;
API_ALL(DECLARE_T)

static struct {
    fmi2Instantiate_t fmi2Instantiate;
    fmi2FreeInstance_t fmi2FreeInstance;
    fmi2Reset_t fmi2Reset;
#define DECLARE_MEMBER(ret, name, params, args) name##_t name;
    API_ALL(DECLARE_MEMBER)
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
#define LOAD_MEMBER(ret, name, params, args) inner.name = (name##_t)must_sym(lib, #name);
    API_ALL(LOAD_MEMBER)
    inner_drop_global_state = (void (*)(void))dlsym(lib, "finalizePythonInterpreter");
    if (!load_error[0]) load_state = 1;
out:
    pthread_mutex_unlock(&load_lock);
    return load_state > 0 ? 0 : -1;
}

/* Worse of the wrapper's status and the Python instance's pending status, asked by a call. */
static fmi2Status merge(fmi2Component c, fmi2Status st) {
    const fmi2ValueReference vr = SHIM_STATUS_VR;
    fmi2Integer pending = 0;
    if (c == NULL) return fmi2Error;
    if (st == fmi2Fatal) return st;
    if (inner.fmi2GetInteger(c, &vr, 1, &pending) != fmi2OK) return fmi2Error;
    return pending > (fmi2Integer)st ? (fmi2Status)pending : st;
}

static void release(fmi2Component c) {
    const fmi2ValueReference vr = SHIM_CONTROL_VR;
    const fmi2Integer v = SHIM_CONTROL_RELEASE;
    inner.fmi2SetInteger(c, &vr, 1, &v);
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

/* Per-instance logger wrapper: pythonfmu passes the message as the printf
   format (a '%' in a Python message would be undefined behaviour in the
   host) and drops every message, errors included, if loggingOn is false.
   The inner instance therefore always logs, and this wrapper forwards the
   text as "%s": warnings and worse always, OK messages only while debug
   logging is on (fmi2Instantiate's loggingOn / fmi2SetDebugLogging). */
typedef struct shim_env {
    fmi2CallbackFunctions host;
    fmi2CallbackFunctions mine;
    fmi2Component component;
    int debug;
    volatile int pending; /* status cell written by the Python instance (fast != 0) */
    int fast;
    struct shim_env *next;
} shim_env;
static shim_env *envs = NULL;
static pthread_mutex_t envs_lock = PTHREAD_MUTEX_INITIALIZER;

/* Offer the instance the status cell; it answers by writing 0 into it. */
static void attach_cell(shim_env *env) {
    const fmi2ValueReference vr = SHIM_STATUS_CELL_VR;
    char text[32];
    fmi2String value = text;
    env->fast = 0;
    env->pending = -1;
    snprintf(text, sizeof text, "%llu", (unsigned long long)(uintptr_t)&env->pending);
    if (inner.fmi2SetString(env->component, &vr, 1, &value) <= fmi2Warning && env->pending == 0) env->fast = 1;
    else env->pending = 0;
}

/* merge() without a call into Python when the instance keeps its status in the cell. */
static fmi2Status merge_env(shim_env *env, fmi2Component c, fmi2Status st) {
    int pending;
    if (env == NULL || !env->fast) return merge(c, st);
    pending = env->pending;
    env->pending = 0;
    if (st == fmi2Fatal) return st;
    return pending > (int)st ? (fmi2Status)pending : st;
}

static void shim_logger(fmi2ComponentEnvironment e, fmi2String name, fmi2Status st, fmi2String cat,
                        fmi2String msg, ...) {
    shim_env *env = (shim_env *)e;
    if (!env || !env->host.logger || !msg) return;
    if (st == fmi2OK && !env->debug) return;
    env->host.logger(env->host.componentEnvironment, name, st, cat ? cat : "logAll", "%s", msg);
}

static shim_env *find_env(fmi2Component c, int unlink) {
    shim_env **p, *found = NULL;
    pthread_mutex_lock(&envs_lock);
    for (p = &envs; *p; p = &(*p)->next) {
        if ((*p)->component == c) {
            found = *p;
            if (unlink) *p = found->next;
            break;
        }
    }
    pthread_mutex_unlock(&envs_lock);
    return found;
}

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                                     const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    const char *why = NULL;
    fmi2Component c;
    shim_env *env;
    if (!cb || !cb->logger) return NULL; /* a logger is mandatory in FMI 2.0 */
    if (type != fmi2CoSimulation) why = "this FMU supports fmi2CoSimulation only";
    else if (!guid || strcmp(guid, SHIM_GUID) != 0) why = "GUID does not match modelDescription.xml (" SHIM_GUID ")";
    else if (!resources) why = "fmuResourceLocation is required";
    else if (load_inner() != 0) why = load_error;
    if (why) {
        cb->logger(cb->componentEnvironment, name, fmi2Error, "logStatusError", "%s", why);
        return NULL;
    }
    env = (shim_env *)calloc(1, sizeof *env);
    if (!env) return NULL;
    env->host = *cb;
    env->mine = *cb;
    env->mine.logger = shim_logger;
    env->mine.componentEnvironment = env;
    env->debug = logging != 0;
    pthread_mutex_lock(&instantiate_lock);
    c = inner.fmi2Instantiate(name, type, guid, resources, &env->mine, visible, 1);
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
    pthread_mutex_lock(&envs_lock);
    env->next = envs;
    envs = env;
    pthread_mutex_unlock(&envs_lock);
    return c;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    shim_env *env;
    if (c == NULL || load_state <= 0) return;
    release(c);
    inner.fmi2FreeInstance(c);
    env = find_env(c, 1);
    free(env);
}

EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    shim_env *env;
    fmi2Status st;
    if (c == NULL || load_state <= 0) return fmi2Error;
    env = find_env(c, 0);
    release(c);
    st = merge(c, inner.fmi2Reset(c)); /* a new Python instance: ask it, then offer it the cell */
    if (env) attach_cell(env);
    return st;
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    shim_env *env = find_env(c, 0);
    (void)n; (void)cat;
    if (c == NULL || load_state <= 0 || env == NULL) return fmi2Error;
    env->debug = on != 0;
    return fmi2OK;
}

#define DEFINE_EXPORT(ret, name, params, args) \
    EXPORT ret name params { \
        shim_env *env; \
        fmi2Status st; \
        if (c == NULL || load_state <= 0) return fmi2Error; \
        env = find_env(c, 0); \
        st = inner.name args; \
        return merge_env(env, c, st); \
    }
API(DEFINE_EXPORT)
#define DEFINE_EXPORT_STATIC(ret, name, params, args) \
    EXPORT ret name params { \
        if (c == NULL || load_state <= 0) return fmi2Error; \
        return merge(c, inner.name args); \
    }
API_STATIC(DEFINE_EXPORT_STATIC)
"""


def c_string(text: str) -> str:
    """Return ``text`` as a C string literal (UTF-8, octal escapes)."""
    out = []
    for byte in text.encode("utf-8"):
        ch = chr(byte)
        if 32 <= byte < 127 and ch not in '"\\?':
            out.append(ch)
        else:
            out.append(f"\\{byte:03o}")
    return '"' + "".join(out) + '"'


def compile_shim(out: Path, *, inner_name: str, guid: str, libpython: str, python_home: str,
                 python_exe: str, cc: str | None = None) -> Path:
    """Compile the shim into ``out``.

    Parameters
    ----------
    out : Path
        Shared object to write.
    inner_name : str
        File name of the pythonfmu binary next to the shim.
    guid : str
        GUID the shim accepts in ``fmi2Instantiate``.
    libpython : str
        Absolute path of the shared libpython to promote to ``RTLD_GLOBAL``.
    python_home, python_exe : str
        ``PyConfig.home`` and ``PyConfig.executable`` for a non-Python host.
    cc : str, optional
        C compiler; default ``$CC`` or ``cc``.

    Returns
    -------
    Path
        ``out``.
    """
    cc = cc or os.environ.get("CC") or "cc"
    if shutil.which(cc) is None:
        raise RuntimeError(f"building an FMU needs a C compiler: {cc!r} not found (set CC)")
    include = sysconfig.get_paths()["include"]
    libdir = sysconfig.get_config_var("LIBDIR")
    ldlib = sysconfig.get_config_var("LDLIBRARY")  # e.g. libpython3.11.so
    if not Path(include, "Python.h").is_file():
        raise RuntimeError(f"Python.h not found in {include}: install the Python development headers")
    config = "\n".join([
        f"#define SHIM_INNER {c_string(inner_name)}",
        f"#define SHIM_GUID {c_string(guid)}",
        f"#define SHIM_LIBPYTHON {c_string(libpython)}",
        f"#define SHIM_PYTHON_HOME {c_string(python_home)}",
        f"#define SHIM_PYTHON_EXE {c_string(python_exe)}",
        f"#define SHIM_PY_VERSION {c_string('%d.%d.' % sys.version_info[:2])}",
        f"#define SHIM_STATUS_VR {STATUS_VR}u",
        f"#define SHIM_CONTROL_VR {CONTROL_VR}u",
        f"#define SHIM_CONTROL_RELEASE {CONTROL_RELEASE}",
        f"#define SHIM_STATUS_CELL_VR {STATUS_CELL_VR}u",
        "",
    ])
    with tempfile.TemporaryDirectory(prefix="fmu_shim_") as tmp:
        src = Path(tmp) / "shim.c"
        src.write_text(config + SHIM_SOURCE, encoding="utf-8")
        lib = ldlib[3:].rsplit(".so", 1)[0] if ldlib.startswith("lib") else ldlib
        cmd = [cc, "-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-Wall", "-Wno-unused-function",
               "-I", include, "-o", str(out), str(src), "-L", libdir, f"-l{lib}",
               f"-Wl,-rpath,{libdir}", "-Wl,-z,nodelete", "-ldl", "-lpthread"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"compiling the FMU shim failed:\n{' '.join(cmd)}\n{proc.stderr}")
    return out
