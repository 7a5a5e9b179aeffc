/* The FMI 2.0 host helper (see fmi_host.h). */
#define _XOPEN_SOURCE 700
#include "fmi_host.h"

#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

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

const fmi2CallbackFunctions host_callbacks = {logger, calloc, free, NULL, NULL};

char *host_read_text(const char *path) {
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

/* the value of the first attribute `attr="..."` in xml, into out (n bytes); 0, or -1 if there is none */
static int xml_attribute(const char *xml, const char *attr, char *out, size_t n) {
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

/* the function `name` of the FMU's binary into *slot; 0, or -1 with the reason in f->error */
static int function(HostFmu *f, const char *name, void **slot) {
    *slot = dlsym(f->lib, name);
    if (*slot != NULL) return 0;
    snprintf(f->error, sizeof f->error, "the binary has no symbol %s", name);
    return -1;
}

HostLoad host_load(HostFmu *f, const char *dir) {
    char path[PATH_MAX + 512];
    char *xml;
    int missing;
    memset(f, 0, sizeof *f);
    if (!realpath(dir, f->dir)) {
        snprintf(f->error, sizeof f->error, "the FMU folder %s does not exist", dir);
        return HOST_NO_FOLDER;
    }
    snprintf(path, sizeof path, "%s/modelDescription.xml", f->dir);
    xml = host_read_text(path);
    if (!xml || xml_attribute(xml, "modelIdentifier", f->id, sizeof f->id) ||
        xml_attribute(xml, "guid", f->guid, sizeof f->guid) || strchr(f->id, '/')) {
        free(xml);
        snprintf(f->error, sizeof f->error, "cannot read modelIdentifier and guid from %s", path);
        return HOST_NO_DESCRIPTION;
    }
    free(xml);
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", f->dir, f->id);
    snprintf(f->resources, sizeof f->resources, "file://%s/resources", f->dir);
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) {
        snprintf(f->error, sizeof f->error, "dlopen failed: %s", dlerror());
        return HOST_NO_LIBRARY;
    }
    /* dlsym returns void *; POSIX guarantees the conversion to a function pointer */
    missing = function(f, "fmi2Instantiate", (void **)&f->instantiate) ||
              function(f, "fmi2FreeInstance", (void **)&f->freeInstance) ||
              function(f, "fmi2SetupExperiment", (void **)&f->setupExperiment) ||
              function(f, "fmi2EnterInitializationMode", (void **)&f->enterInitializationMode) ||
              function(f, "fmi2ExitInitializationMode", (void **)&f->exitInitializationMode) ||
              function(f, "fmi2Terminate", (void **)&f->terminate) ||
              function(f, "fmi2GetReal", (void **)&f->getReal) ||
              function(f, "fmi2SetReal", (void **)&f->setReal) ||
              function(f, "fmi2GetInteger", (void **)&f->getInteger) ||
              function(f, "fmi2SetInteger", (void **)&f->setInteger) ||
              function(f, "fmi2GetBoolean", (void **)&f->getBoolean) ||
              function(f, "fmi2SetBoolean", (void **)&f->setBoolean) ||
              function(f, "fmi2SetString", (void **)&f->setString) ||
              function(f, "fmi2DoStep", (void **)&f->doStep);
    return missing ? HOST_NO_SYMBOL : HOST_LOADED;
}

void host_check(fmi2Status st, const char *call, const HostFmu *f, double t) {
    if (st <= fmi2Warning) return;
    fprintf(stderr, "%s of %s at t = %.17g returned status %d\n", call, f->id, t, (int)st);
    printf("FAILED %s %d %s\n", call, (int)st, f->id);
    exit(2);
}

fmi2Component host_instantiate(const HostFmu *f, const char *name, fmi2Boolean logging) {
    fmi2Component c = f->instantiate(name, fmi2CoSimulation, f->guid, f->resources, &host_callbacks, 0, logging);
    if (c == NULL) {
        fprintf(stderr, "fmi2Instantiate of %s returned NULL\n", f->id);
        printf("FAILED fmi2Instantiate %s\n", f->id);
        exit(2);
    }
    return c;
}

void host_initialize(const HostFmu *f, fmi2Component c, void (*initial)(const HostFmu *, fmi2Component)) {
    host_check(f->setupExperiment(c, 0, 0.0, 0.0, 0, 0.0), "fmi2SetupExperiment", f, 0.0);
    host_check(f->enterInitializationMode(c), "fmi2EnterInitializationMode", f, 0.0);
    if (initial != NULL) initial(f, c);
    host_check(f->exitInitializationMode(c), "fmi2ExitInitializationMode", f, 0.0);
}

void host_finish(const HostFmu *f, fmi2Component c, double t) {
    host_check(f->terminate(c), "fmi2Terminate", f, t);
    f->freeInstance(c);
}

void host_unload(HostFmu *f) {
    dlclose(f->lib);
    f->lib = NULL;
}

size_t host_value_references(char *text, fmi2ValueReference *out, size_t max) {
    size_t n = 0;
    char *tok = strtok(text, ",");
    while (tok && n < max) {
        out[n++] = (fmi2ValueReference)strtoul(tok, NULL, 10);
        tok = strtok(NULL, ",");
    }
    return n;
}
