/* piezo_uio C API: the force observer of one exported design, for C firmware.
 *
 *   piezo_uio_ctx* obs;
 *   if (piezo_uio_init(&obs) != PIEZO_UIO_OK) fail();
 *   once, after ~20 ms at rest at 0 V (y_mean, z_mean: the mean displacement over them):
 *     piezo_uio_start_at_rest(obs, y_mean, z_mean, NULL, NULL);   // the remanent state, not zero
 *   every Ts (piezo_uio_sample_time(), 50 us for the paper's model):
 *     int st = piezo_uio_step(obs, Uy, Uz, y, z, &Fy, &Fz);   // V, V, um, um -> mN, mN
 *
 * The parameters are compiled in: piezo_uio_c.cpp includes the header written by
 * `piezo-uio export-header OBS.json -o observer_params.hpp --scalar float|double`
 * (-DPIEZO_UIO_PARAMS_HEADER='"file.hpp"' picks another name). piezo_uio_real is float, or double when
 * PIEZO_UIO_DOUBLE is defined (it must match the header's --scalar: checked when piezo_uio_c.cpp is
 * compiled).
 *
 * No heap, no exceptions, no RTTI: contexts come from a static pool of PIEZO_UIO_MAX_CONTEXTS (default 1,
 * set when compiling piezo_uio_c.cpp). Each call is O(1) with a fixed operation count. A context is not
 * thread-safe: step it from one place (e.g. the sample interrupt).
 */
#ifndef PIEZO_UIO_C_H
#define PIEZO_UIO_C_H

#ifdef __cplusplus
extern "C" {
#endif

#ifdef PIEZO_UIO_DOUBLE
typedef double piezo_uio_real;
#else
typedef float piezo_uio_real;
#endif

/* Status codes, bit flags. |U| [V] or |y|, |z| [um] beyond 1e6 counts as not finite (no measurement
 * of a piezo actuator; one corrupt sample cannot overflow the state). 1, 2 and 4 are warnings (the outputs are valid estimates); 8 and above are
 * errors (the outputs, where the pointers allow, are set to 0). */
enum piezo_uio_status {
  PIEZO_UIO_OK = 0,
  PIEZO_UIO_VOLTAGE_HELD = 1,          /* Uy or Uz not finite: the last finite voltages were used   */
  PIEZO_UIO_MEASUREMENT_PREDICTED = 2, /* y or z not finite: replaced by the observer's prediction  */
  PIEZO_UIO_OVERFLOW = 4,              /* the update would overflow: predicted instead (state finite) */
  PIEZO_UIO_NOT_CONFIGURED = 8,        /* context not initialised (or released)                     */
  PIEZO_UIO_INVALID_ARGUMENT = 16,     /* a null pointer                                            */
  PIEZO_UIO_CONFIG_FAILED = 32,        /* init: the compiled-in parameters were refused             */
  PIEZO_UIO_NO_FREE_CONTEXT = 64       /* init: all PIEZO_UIO_MAX_CONTEXTS contexts are in use      */
};

typedef struct piezo_uio_ctx piezo_uio_ctx; /* opaque */

/* Take a context from the static pool, configure it from the compiled-in parameters and reset it.
 * *ctx is set on success, NULL otherwise. Returns PIEZO_UIO_OK or an error code. */
int piezo_uio_init(piezo_uio_ctx** ctx);

/* One sample k: voltages Uy, Uz [V] and measured displacements y, z [um] -> force estimate Fy, Fz
 * [mN] (F_hat[k], which estimates F[k-1] for the inverse-dynamics designs). Returns the status flags. */
int piezo_uio_step(piezo_uio_ctx* ctx, piezo_uio_real Uy, piezo_uio_real Uz, piezo_uio_real y,
                   piezo_uio_real z, piezo_uio_real* Fy, piezo_uio_real* Fz);

/* Displacement estimate [um] of the last step. Returns PIEZO_UIO_OK or an error code. */
int piezo_uio_displacement(const piezo_uio_ctx* ctx, piezo_uio_real* y, piezo_uio_real* z);

/* Back to the initial state (PI states and observer state zero), parameters kept. */
int piezo_uio_reset(piezo_uio_ctx* ctx);

/* Start from the remanent state of a stack that sits at rest with no contact (a real stack is never
 * demagnetised): y_rest, z_rest [um] the mean displacement over the first samples at 0 V (e.g. the
 * first 20 ms after power-up). Searches the earlier excursion (vy, vz) within the compiled-in voltage
 * range whose remanent displacement explains it, sets the hysteresis memory to its state and settles
 * the observer at rest on (y_rest, z_rest): a fixed number of steps (piezo_uio_settle_samples()), no
 * heap. excursion [V] and remanent [um] (2 values each, either may be NULL) receive what was found:
 * a remanent far from (y_rest, z_rest) means the start is not explained (in contact, a sensor offset).
 * Returns PIEZO_UIO_OK or an error code (INVALID_ARGUMENT: a non-finite displacement). */
int piezo_uio_start_at_rest(piezo_uio_ctx* ctx, piezo_uio_real y_rest, piezo_uio_real z_rest,
                            piezo_uio_real* excursion, piezo_uio_real* remanent);

/* Start from the state of a known earlier excursion (vy, vz) [V] at rest, settled on its own remanent
 * displacement ((0, 0) is the demagnetised state of piezo_uio_reset). Returns PIEZO_UIO_OK or an error
 * code (INVALID_ARGUMENT: vy, vz not finite or beyond 1e6). */
int piezo_uio_set_initial_state(piezo_uio_ctx* ctx, piezo_uio_real vy, piezo_uio_real vz);

/* Steps the two calls above take to settle the observer at rest. */
int piezo_uio_settle_samples(void);

/* Return the context to the pool (ctx may be NULL). */
void piezo_uio_release(piezo_uio_ctx* ctx);

/* The compiled-in design: sample time [s], method ("uio", "inverse", "kalman"), internal states. */
double piezo_uio_sample_time(void);
const char* piezo_uio_method(void);
int piezo_uio_internal_states(void);

/* A static string naming the most severe flag of a status (never NULL). */
const char* piezo_uio_status_string(int status);

#ifdef __cplusplus
} /* extern "C" */
#endif

#endif /* PIEZO_UIO_C_H */
