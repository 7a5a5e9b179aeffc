/* The FMI 2.0 hardening of both FMU kinds (see fmi2_guard.h). */
#define _POSIX_C_SOURCE 200809L
#include "fmi2_guard.h"

#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

int fmi2g_valid_utf8(const unsigned char *s, size_t n) {
    size_t i = 0;
    while (i < n) {
        unsigned char b = s[i];
        unsigned int cp, k, len;
        if (b == 0) return 0;
        if (b < 0x80) { i++; continue; }
        if ((b & 0xE0) == 0xC0) { len = 1; cp = b & 0x1Fu; }
        else if ((b & 0xF0) == 0xE0) { len = 2; cp = b & 0x0Fu; }
        else if ((b & 0xF8) == 0xF0) { len = 3; cp = b & 0x07u; }
        else return 0;
        for (k = 1; k <= len; k++) {
            if (i + k >= n || (s[i + k] & 0xC0) != 0x80) return 0;
            cp = (cp << 6) | (s[i + k] & 0x3Fu);
        }
        if ((len == 1 && cp < 0x80) || (len == 2 && cp < 0x800) || (len == 3 && cp < 0x10000) || cp > 0x10FFFF ||
            (cp >= 0xD800 && cp <= 0xDFFF))
            return 0;
        i += len + 1;
    }
    return 1;
}

static int hex_digit(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

const char *fmi2g_resource_path(const char *location, char path[FMI2G_PATH_BYTES]) {
    size_t n = 0;
    const char *p = location;
    if (strncmp(p, "file://localhost/", 17) == 0) p += 16;
    else if (strncmp(p, "file:///", 8) == 0) p += 7;
    else if (strncmp(p, "file:/", 6) == 0 && p[6] != '/') p += 5;
    else return "fmuResourceLocation must be a file URI (file:///...)";
    for (; *p; p++) {
        char c = *p;
        if (c == '%') {
            int hi = hex_digit(p[1]), lo = hi < 0 ? -1 : hex_digit(p[2]);
            if (lo < 0 || (hi == 0 && lo == 0)) return "fmuResourceLocation has an invalid %-escape";
            c = (char)(hi * 16 + lo);
            p += 2;
        }
        if (n + 1 >= FMI2G_PATH_BYTES) return "fmuResourceLocation is too long";
        path[n++] = c;
    }
    path[n] = '\0';
    return NULL;
}

const char *fmi2g_folder_problem(const char *path) {
    struct stat st;
    if (stat(path, &st) != 0 || !S_ISDIR(st.st_mode))
        return "fmuResourceLocation does not name an existing folder (the FMU's resources)";
    return NULL;
}

int fmi2g_handle_add(Fmi2gHandles *set, void *handle, void *owner) {
    Fmi2gHandle *e = (Fmi2gHandle *)malloc(sizeof *e);
    if (e == NULL) return -1;
    e->handle = handle;
    e->owner = owner;
    pthread_mutex_lock(&set->lock);
    e->next = set->first;
    set->first = e;
    pthread_mutex_unlock(&set->lock);
    return 0;
}

void *fmi2g_handle_owner(Fmi2gHandles *set, const void *handle) {
    Fmi2gHandle *e;
    void *owner = NULL;
    if (handle == NULL) return NULL;
    pthread_mutex_lock(&set->lock);
    for (e = set->first; e != NULL; e = e->next) {
        if (e->handle == handle) {
            owner = e->owner;
            break;
        }
    }
    pthread_mutex_unlock(&set->lock);
    return owner;
}

/* unlink and free the first entry whose handle (by_owner 0) or owner (by_owner 1) is `key`; its handle and owner */
static int take(Fmi2gHandles *set, const void *key, int by_owner, void **handle, void **owner) {
    Fmi2gHandle **p, *e;
    int found = 0;
    pthread_mutex_lock(&set->lock);
    for (p = &set->first; *p != NULL; p = &(*p)->next) {
        if ((by_owner ? (*p)->owner : (*p)->handle) == key) {
            e = *p;
            *p = e->next;
            *handle = e->handle;
            *owner = e->owner;
            free(e);
            found = 1;
            break;
        }
    }
    pthread_mutex_unlock(&set->lock);
    return found;
}

void *fmi2g_handle_remove(Fmi2gHandles *set, const void *handle) {
    void *h, *owner;
    if (handle == NULL || !take(set, handle, 0, &h, &owner)) return NULL;
    return owner;
}

void *fmi2g_handle_remove_owned(Fmi2gHandles *set, const void *owner) {
    void *h, *o;
    if (owner == NULL || !take(set, owner, 1, &h, &o)) return NULL;
    return h;
}
