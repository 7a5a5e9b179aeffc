/* The FMU state of the native layer (fmi2_layer.c): the blob a state handle holds, written and read back here.
 *
 * A state handle is a blob in the serialised format, so serialising is a copy and every way back in
 * (fmi2SetFMUstate, fmi2DeSerializeFMUstate) goes through one strict check, fmi2l_state_read.  Layout
 * (little-endian):
 *
 *     offset  size  field
 *     0       8     magic "UCNATST\0"
 *     8       4     format version (STATE_FORMAT)
 *     12      32    model identifier, NUL-padded
 *     44      40    GUID, NUL-padded
 *     84      8     payload length in bytes
 *     92      8     64-bit FNV-1a over bytes [0, 92) and the payload
 *     100     n     payload: phase, set-up flag, stop-time flag, number of variables (4 x uint32); time,
 *                   start time, stop time (3 x float64); every variable in value-reference order (Real float64,
 *                   Integer and Boolean int32, String uint32 length + bytes); the model's state (uint64 length +
 *                   bytes, length 0 unless set up)
 *
 * Internal to the layer (models include fmi2_layer.h only); the functions are hidden.
 */
#ifndef UNICYCLE_FMI2_STATE_H
#define UNICYCLE_FMI2_STATE_H

#include <stddef.h>

#include "fmi2_layer.h"

#define FMI2L_HIDDEN __attribute__((visibility("hidden")))

/* largest serialised state accepted (the product's states are a few kB): fmu_src.fmi.state.MAX_STATE_BYTES, the
 * pythonfmu kind's limit, given by the build (fmu_src.native.package.layer_defines) */
#ifndef FMI2L_MAX_STATE_BYTES
#error "FMI2L_MAX_STATE_BYTES (the largest serialised state, fmu_src.fmi.state.MAX_STATE_BYTES) must be defined"
#endif

/* the phases of the FMI 2.0 co-simulation state machine an instance is in (stored in a state by number) */
typedef enum { PHASE_INSTANTIATED, PHASE_INITIALIZATION, PHASE_STEP, PHASE_TERMINATED, PHASE_ERROR } Phase;
/* their names, by Phase */
extern FMI2L_HIDDEN const char *const fmi2l_phase_names[];

/* what a state holds of an instance besides the model's own state */
typedef struct {
    Phase phase;
    int set_up, has_stop;
    double time, start_time, stop_time;
    Fmi2lValue *values;                /* every variable, by value reference */
    const unsigned char *model_state;  /* read: the model's saved state inside the blob (when set up) */
} Fmi2lSnapshot;

/* why a Real value cannot be variable v's, or NULL (the layer's rule for every Real it is given); the text goes
 * into `why` (n bytes) */
typedef const char *Fmi2lRealRule(const Fmi2lVariable *v, double x, char *why, size_t n);

/* The blob of `snapshot` (its `model_state` unused), with the model's state saved from `self` when set up;
 * malloc'ed, its size in *size; NULL when memory is short. */
FMI2L_HIDDEN unsigned char *fmi2l_state_write(const Fmi2lSnapshot *snapshot, const void *self, size_t *size);

/* Check and decode `blob`: 0 when it is a state of this FMU whose every Real obeys `rule` (then free
 * out->values; out->model_state points into the blob), else 1 with the reason in `why` (n bytes). */
FMI2L_HIDDEN int fmi2l_state_read(const unsigned char *blob, size_t size, Fmi2lRealRule *rule, Fmi2lSnapshot *out,
                                  char *why, size_t n);

#endif /* UNICYCLE_FMI2_STATE_H */
