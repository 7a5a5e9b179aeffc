/* The FMI 2.0 hardening both FMU kinds compile in: the checks of what a host passes that do not depend on the
 * model (the C shim of the pythonfmu FMUs, fmu_src/fmi/shim.c, and the native FMUs' layer,
 * fmu_src/native/fmi2_layer.c).
 *
 * - fmi2g_valid_utf8: whether a string a host passes (instance name, resource location, String value) or a state
 *   holds is UTF-8, as FMI 2.0 requires of every string;
 * - fmi2g_resource_path, fmi2g_folder_problem: fmuResourceLocation decoded from its file URI (RFC 8089, the forms
 *   hosts send: file:///p, file://localhost/p, file:/p; %-escapes decoded, %00 refused) and checked to name a folder;
 * - Fmi2gHandles: the handles this binary gave out (instances, FMU states), each with its owner, under a mutex, so
 *   that a pointer a host passes is looked up before it is used and never followed when it is not one of them.
 *
 * The functions are hidden: each FMU's binary keeps its own, whatever the host loads beside it.
 */
#ifndef UNICYCLE_FMI2_GUARD_H
#define UNICYCLE_FMI2_GUARD_H

#include <pthread.h>
#include <stddef.h>

#define FMI2G_HIDDEN __attribute__((visibility("hidden")))

/* the longest path fmi2g_resource_path writes, NUL included */
#define FMI2G_PATH_BYTES 4096

/* Whether the n bytes at s are valid UTF-8 without NUL (no overlong forms, no surrogates, nothing above
 * U+10FFFF). */
FMI2G_HIDDEN int fmi2g_valid_utf8(const unsigned char *s, size_t n);

/* The local path that the file URI `location` names, decoded into path (FMI2G_PATH_BYTES); NULL when it is one,
 * else why it is not (a sentence about fmuResourceLocation). */
FMI2G_HIDDEN const char *fmi2g_resource_path(const char *location, char path[FMI2G_PATH_BYTES]);

/* NULL when `path` is an existing folder, else why fmuResourceLocation is refused. */
FMI2G_HIDDEN const char *fmi2g_folder_problem(const char *path);

typedef struct Fmi2gHandle {
    void *handle;
    void *owner;
    struct Fmi2gHandle *next;
} Fmi2gHandle;

/* a set of handles given out, each with its owner (never NULL); initialise with FMI2G_HANDLES_INIT */
typedef struct {
    pthread_mutex_t lock;
    Fmi2gHandle *first;
} Fmi2gHandles;
#define FMI2G_HANDLES_INIT {PTHREAD_MUTEX_INITIALIZER, NULL}

/* Record `handle` as given out to `owner` (not NULL); 0, or -1 when memory is short. */
FMI2G_HIDDEN int fmi2g_handle_add(Fmi2gHandles *set, void *handle, void *owner);
/* The owner of `handle` if it was given out and not taken back since, else NULL; `handle` is only compared. */
FMI2G_HIDDEN void *fmi2g_handle_owner(Fmi2gHandles *set, const void *handle);
/* Take `handle` back: its owner, or NULL if it was not given out. */
FMI2G_HIDDEN void *fmi2g_handle_remove(Fmi2gHandles *set, const void *handle);
/* Take back one of the handles of `owner` and return it; NULL when it has none left. */
FMI2G_HIDDEN void *fmi2g_handle_remove_owned(Fmi2gHandles *set, const void *owner);

#endif /* UNICYCLE_FMI2_GUARD_H */
