/* The FMU state blob of the native layer: its layout (fmi2_state.h), writing it and reading it back. */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_guard.h"
#include "fmi2_state.h"

#ifndef FMI2L_GUID
#error "FMI2L_GUID (the GUID of modelDescription.xml, a string literal) must be defined"
#endif

#define STATE_MAGIC "UCNATST"
#define STATE_FORMAT 1u
#define STATE_ID_BYTES 32
#define STATE_GUID_BYTES 40
#define STATE_HEADER 100
#define STATE_CHECKSUM_AT 92

#define MODEL fmi2l_model
#define NVARS (MODEL.n_variables)

const char *const fmi2l_phase_names[] = {"instantiated", "initialization", "step", "terminated", "error"};

/* ------------------------------------------------------------------ FNV-1a */
static uint64_t fnv1a(uint64_t h, const unsigned char *p, size_t n) {
    size_t i;
    for (i = 0; i < n; i++) {
        h ^= p[i];
        h *= 0x100000001b3ull;
    }
    return h;
}
#define FNV_OFFSET 0xcbf29ce484222325ull

static uint64_t blob_checksum(const unsigned char *blob, size_t payload) {
    uint64_t h = fnv1a(FNV_OFFSET, blob, STATE_CHECKSUM_AT);
    return fnv1a(h, blob + STATE_HEADER, payload);
}

/* ------------------------------------------------------------------ writing */
typedef struct {
    unsigned char *p;
    size_t n, cap;
    int out_of_memory;
} Writer;

static void put(Writer *w, const void *data, size_t n) {
    if (w->out_of_memory) return;
    if (w->n + n > w->cap) {
        size_t cap = w->cap ? w->cap : 1024;
        unsigned char *p;
        while (cap < w->n + n) cap *= 2;
        p = (unsigned char *)realloc(w->p, cap);
        if (p == NULL) { w->out_of_memory = 1; return; }
        w->p = p;
        w->cap = cap;
    }
    memcpy(w->p + w->n, data, n);
    w->n += n;
}

static void put_u64(Writer *w, uint64_t x) {
    unsigned char b[8];
    int k;
    for (k = 0; k < 8; k++) b[k] = (unsigned char)(x >> (8 * k));
    put(w, b, 8);
}

static void put_u32(Writer *w, uint32_t x) {
    unsigned char b[4];
    int k;
    for (k = 0; k < 4; k++) b[k] = (unsigned char)(x >> (8 * k));
    put(w, b, 4);
}

static void put_f64(Writer *w, double x) {
    uint64_t bits;
    memcpy(&bits, &x, 8);
    put_u64(w, bits);
}

static void store_u64(unsigned char *p, uint64_t x) {
    int k;
    for (k = 0; k < 8; k++) p[k] = (unsigned char)(x >> (8 * k));
}

unsigned char *fmi2l_state_write(const Fmi2lSnapshot *snapshot, const void *self, size_t *size) {
    Writer w = {NULL, 0, 0, 0};
    unsigned char header[STATE_HEADER];
    size_t k;
    memset(header, 0, sizeof header);
    memcpy(header, STATE_MAGIC, sizeof STATE_MAGIC);
    header[8] = (unsigned char)STATE_FORMAT;
    memcpy(header + 12, MODEL.model_identifier, strnlen(MODEL.model_identifier, STATE_ID_BYTES - 1));
    memcpy(header + 44, FMI2L_GUID, strnlen(FMI2L_GUID, STATE_GUID_BYTES - 1));
    put(&w, header, sizeof header);
    put_u32(&w, (uint32_t)snapshot->phase);
    put_u32(&w, (uint32_t)snapshot->set_up);
    put_u32(&w, (uint32_t)snapshot->has_stop);
    put_u32(&w, (uint32_t)NVARS);
    put_f64(&w, snapshot->time);
    put_f64(&w, snapshot->start_time);
    put_f64(&w, snapshot->stop_time);
    for (k = 0; k < NVARS; k++) {
        const Fmi2lValue *x = &snapshot->values[k];
        switch (MODEL.variables[k].type) {
        case FMI2L_REAL: put_f64(&w, x->r); break;
        case FMI2L_INTEGER:
        case FMI2L_BOOLEAN: put_u32(&w, (uint32_t)x->i); break;
        case FMI2L_STRING: {
            size_t len = strlen(x->s);
            put_u32(&w, (uint32_t)len);
            put(&w, x->s, len);
            break;
        }
        }
    }
    if (snapshot->set_up) {
        unsigned char *buffer = (unsigned char *)calloc(1, MODEL.state_size ? MODEL.state_size : 1);
        if (buffer == NULL) { free(w.p); return NULL; }
        MODEL.save(self, buffer);
        put_u64(&w, (uint64_t)MODEL.state_size);
        put(&w, buffer, MODEL.state_size);
        free(buffer);
    } else {
        put_u64(&w, 0);
    }
    if (w.out_of_memory) { free(w.p); return NULL; }
    store_u64(w.p + 84, (uint64_t)(w.n - STATE_HEADER));
    store_u64(w.p + STATE_CHECKSUM_AT, blob_checksum(w.p, w.n - STATE_HEADER));
    *size = w.n;
    return w.p;
}

/* ------------------------------------------------------------------ reading */
typedef struct {
    const unsigned char *p;
    size_t n, at;
} Reader;

static int take(Reader *r, void *out, size_t n) {
    if (n > r->n - r->at) return 1;
    memcpy(out, r->p + r->at, n);
    r->at += n;
    return 0;
}

static int take_u64(Reader *r, uint64_t *x) {
    unsigned char b[8];
    int k;
    if (take(r, b, 8)) return 1;
    *x = 0;
    for (k = 7; k >= 0; k--) *x = (*x << 8) | b[k];
    return 0;
}

static int take_u32(Reader *r, uint32_t *x) {
    unsigned char b[4];
    int k;
    if (take(r, b, 4)) return 1;
    *x = 0;
    for (k = 3; k >= 0; k--) *x = (*x << 8) | b[k];
    return 0;
}

static int take_f64(Reader *r, double *x) {
    uint64_t bits;
    if (take_u64(r, &bits)) return 1;
    memcpy(x, &bits, 8);
    return 0;
}

static uint64_t load_u64(const unsigned char *p) {
    uint64_t x = 0;
    int k;
    for (k = 7; k >= 0; k--) x = (x << 8) | p[k];
    return x;
}

int fmi2l_state_read(const unsigned char *blob, size_t size, Fmi2lRealRule *rule, Fmi2lSnapshot *d, char *why,
                     size_t wn) {
    char id[STATE_ID_BYTES + 1], guid[STATE_GUID_BYTES + 1];
    uint32_t version, phase, set_up, has_stop, nvars;
    uint64_t payload, state_size;
    Reader r;
    size_t k;
    d->values = NULL;
    if (size < STATE_HEADER) {
        snprintf(why, wn, "truncated: %zu bytes, the header alone takes %d", size, STATE_HEADER);
        return 1;
    }
    if (memcmp(blob, STATE_MAGIC, sizeof STATE_MAGIC) != 0) {
        snprintf(why, wn, "not an FMU state of this product (wrong magic number)");
        return 1;
    }
    version = (uint32_t)blob[8] | (uint32_t)blob[9] << 8 | (uint32_t)blob[10] << 16 | (uint32_t)blob[11] << 24;
    if (version != STATE_FORMAT) {
        snprintf(why, wn, "state format %u is not supported (this FMU reads format %u)", version, STATE_FORMAT);
        return 1;
    }
    memcpy(id, blob + 12, STATE_ID_BYTES);
    id[STATE_ID_BYTES] = '\0';
    memcpy(guid, blob + 44, STATE_GUID_BYTES);
    guid[STATE_GUID_BYTES] = '\0';
    payload = load_u64(blob + 84);
    if (payload != size - STATE_HEADER) {
        snprintf(why, wn, "the header announces %llu bytes of payload, the blob holds %zu",
                 (unsigned long long)payload, size - STATE_HEADER);
        return 1;
    }
    if (load_u64(blob + STATE_CHECKSUM_AT) != blob_checksum(blob, size - STATE_HEADER)) {
        snprintf(why, wn, "checksum mismatch: the state is corrupt");
        return 1;
    }
    if (memchr(id, '\0', STATE_ID_BYTES) == NULL || strcmp(id, MODEL.model_identifier) != 0) {
        snprintf(why, wn, "the state belongs to another model, not %s", MODEL.model_identifier);
        return 1;
    }
    if (strcmp(guid, FMI2L_GUID) != 0) {
        snprintf(why, wn, "it belongs to another FMU (GUID %.40s), not %s",
                 fmi2g_valid_utf8((unsigned char *)guid, strlen(guid)) ? guid : "not text", FMI2L_GUID);
        return 1;
    }
    r.p = blob + STATE_HEADER;
    r.n = size - STATE_HEADER;
    r.at = 0;
    if (take_u32(&r, &phase) || take_u32(&r, &set_up) || take_u32(&r, &has_stop) || take_u32(&r, &nvars) ||
        take_f64(&r, &d->time) || take_f64(&r, &d->start_time) || take_f64(&r, &d->stop_time)) {
        snprintf(why, wn, "the payload is too short");
        return 1;
    }
    if (phase > PHASE_ERROR || set_up > 1 || has_stop > 1) {
        snprintf(why, wn, "phase %u, set-up flag %u or stop-time flag %u is out of range", phase, set_up, has_stop);
        return 1;
    }
    if (nvars != NVARS) {
        snprintf(why, wn, "the state has %u variables, this model %zu", nvars, NVARS);
        return 1;
    }
    if (!isfinite(d->time) || !isfinite(d->start_time) || (has_stop && isnan(d->stop_time)) ||
        fabs(d->start_time) > MODEL.max_time || fabs(d->time) > MODEL.max_time) {
        snprintf(why, wn, "time %g, start time %g or stop time %g is not a valid time", d->time, d->start_time,
                 d->stop_time);
        return 1;
    }
    if (set_up != (phase == PHASE_STEP || phase == PHASE_TERMINATED ||
                   (phase == PHASE_ERROR && set_up))) {
        snprintf(why, wn, "a state in phase '%s' %s a model state", fmi2l_phase_names[phase],
                 set_up ? "cannot hold" : "must hold");
        return 1;
    }
    d->phase = (Phase)phase;
    d->set_up = (int)set_up;
    d->has_stop = (int)has_stop;
    d->values = (Fmi2lValue *)calloc(NVARS ? NVARS : 1, sizeof *d->values);
    if (d->values == NULL) {
        snprintf(why, wn, "out of memory");
        return 1;
    }
    for (k = 0; k < NVARS; k++) {
        const Fmi2lVariable *v = &MODEL.variables[k];
        Fmi2lValue *x = &d->values[k];
        uint32_t u, len;
        int bad = 0;
        switch (v->type) {
        case FMI2L_REAL:
            bad = take_f64(&r, &x->r);
            if (!bad && rule(v, x->r, why, wn)) goto refused;
            break;
        case FMI2L_INTEGER:
            bad = take_u32(&r, &u);
            x->i = (int32_t)u;
            break;
        case FMI2L_BOOLEAN:
            bad = take_u32(&r, &u);
            if (!bad && u > 1) {
                snprintf(why, wn, "variable '%s' must be 0 or 1, not %u", v->name, u);
                goto refused;
            }
            x->i = (int32_t)u;
            break;
        case FMI2L_STRING:
            bad = take_u32(&r, &len);
            if (!bad && len >= FMI2L_MAX_STRING) {
                snprintf(why, wn, "variable '%s' must be a string of fewer than %d bytes", v->name, FMI2L_MAX_STRING);
                goto refused;
            }
            if (!bad) bad = take(&r, x->s, len);
            if (!bad && !fmi2g_valid_utf8((const unsigned char *)x->s, len)) {
                snprintf(why, wn, "variable '%s' is not valid UTF-8 text", v->name);
                goto refused;
            }
            x->s[bad ? 0 : len] = '\0';
            break;
        }
        if (bad) {
            snprintf(why, wn, "the payload ends inside variable '%s'", v->name);
            goto refused;
        }
    }
    if (take_u64(&r, &state_size) || state_size != (set_up ? MODEL.state_size : 0) ||
        state_size != r.n - r.at) {
        snprintf(why, wn, "the model state must take %zu bytes and end the payload",
                 set_up ? MODEL.state_size : (size_t)0);
        goto refused;
    }
    d->model_state = r.p + r.at;
    return 0;
refused:
    free(d->values);
    d->values = NULL;
    return 1;
}
