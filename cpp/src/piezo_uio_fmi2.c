/* piezo_uio FMI 2.0 co-simulation interface over the C API (piezo_uio_c.h): the force observer of one
 * exported design as an FMU (piezo-uio export-fmu writes the FMU with this file, the C API, the
 * exported header and a binary built from them).
 *
 * Variables (value references, as in modelDescription.xml):
 *   0 Uy, 1 Uz [V], 2 y, 3 z [um]        inputs, sampled at the start of each communication step
 *   4 Fy_hat, 5 Fz_hat [mN], 6 y_hat, 7 z_hat [um]   outputs: the estimate of that sample
 *   8 status (Integer)                   the C API's status flags of that sample (0: ok)
 * One fmi2DoStep is one observer sample: the communication step must be the design's sample time
 * (piezo_uio_sample_time(); another step size is refused with fmi2Error). Outputs are 0 before the first
 * step. Memory comes from the environment's allocateMemory, the observer from the C API's static pool
 * (PIEZO_UIO_MAX_CONTEXTS instances at a time). FMU state get / set and directional derivatives are not
 * offered (canGetAndSetFMUstate = false).
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

/* PIEZO_UIO_FMU_GUID (the guid of modelDescription.xml) and PIEZO_UIO_DOUBLE for a double header:
 * written by export-fmu beside this file. */
#include "piezo_uio_fmu_config.h"

#include "fmi2Functions.h"
#include "piezo_uio_c.h"

enum { VR_UY, VR_UZ, VR_Y, VR_Z, VR_FY, VR_FZ, VR_YH, VR_ZH, VR_STATUS, N_REAL = 8 };

typedef struct {
  piezo_uio_ctx* obs;
  fmi2CallbackFunctions cb;
  char name[128];
  fmi2Real real[N_REAL]; /* inputs then outputs, by value reference */
  fmi2Integer status;
  fmi2Real time;
  int logging;
} Instance;

static void log_error(Instance* m, const char* msg) {
  if (m != NULL && m->cb.logger != NULL)
    m->cb.logger(m->cb.componentEnvironment, m->name, fmi2Error, "logError", "%s", msg);
}

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
  (void)nCategories;
  (void)categories;
  if (c == NULL) return fmi2Error;
  ((Instance*)c)->logging = loggingOn ? 1 : 0;
  return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
  Instance* m;
  (void)fmuResourceLocation;
  (void)visible;
  if (functions == NULL || functions->allocateMemory == NULL || functions->freeMemory == NULL) return NULL;
  if (fmuType != fmi2CoSimulation || fmuGUID == NULL || strcmp(fmuGUID, PIEZO_UIO_FMU_GUID) != 0) {
    if (functions->logger != NULL)
      functions->logger(functions->componentEnvironment, instanceName ? instanceName : "", fmi2Error, "logError",
                        fmuType != fmi2CoSimulation ? "this FMU is for co-simulation only"
                                                    : "the guid does not match this FMU's modelDescription.xml");
    return NULL;
  }
  m = (Instance*)functions->allocateMemory(1, sizeof(Instance));
  if (m == NULL) return NULL;
  memset(m, 0, sizeof(Instance));
  m->cb = *functions;
  m->logging = loggingOn ? 1 : 0;
  snprintf(m->name, sizeof m->name, "%s", instanceName ? instanceName : "");
  if (piezo_uio_init(&m->obs) != PIEZO_UIO_OK) {
    log_error(m, "no observer context left (PIEZO_UIO_MAX_CONTEXTS instances at a time) or parameters refused");
    functions->freeMemory(m);
    return NULL;
  }
  return m;
}

void fmi2FreeInstance(fmi2Component c) {
  Instance* m = (Instance*)c;
  if (m == NULL) return;
  piezo_uio_release(m->obs);
  m->cb.freeMemory(m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
  (void)toleranceDefined;
  (void)tolerance;
  (void)stopTimeDefined;
  (void)stopTime;
  if (c == NULL) return fmi2Error;
  ((Instance*)c)->time = startTime;
  return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return c == NULL ? fmi2Error : fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return c == NULL ? fmi2Error : fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { return c == NULL ? fmi2Error : fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c) {
  Instance* m = (Instance*)c;
  if (m == NULL || piezo_uio_reset(m->obs) != PIEZO_UIO_OK) return fmi2Error;
  memset(m->real, 0, sizeof m->real);
  m->status = 0;
  m->time = 0;
  return fmi2OK;
}

/* The value references vr[0..nvr) all in [lo, hi] (else the message is logged): 1, or 0. */
static int refs_in(Instance* m, const fmi2ValueReference vr[], size_t nvr, const void* value, unsigned lo,
                   unsigned hi, const char* msg) {
  size_t i;
  if (m == NULL || (nvr > 0 && (vr == NULL || value == NULL))) return 0;
  for (i = 0; i < nvr; ++i) {
    if (vr[i] < lo || vr[i] > hi) {
      log_error(m, msg);
      return 0;
    }
  }
  return 1;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
  Instance* m = (Instance*)c;
  size_t i;
  if (!refs_in(m, vr, nvr, value, VR_UY, VR_ZH, "fmi2GetReal: unknown value reference")) return fmi2Error;
  for (i = 0; i < nvr; ++i) value[i] = m->real[vr[i]];
  return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
  Instance* m = (Instance*)c;
  size_t i;
  if (!refs_in(m, vr, nvr, value, VR_UY, VR_Z,
               "fmi2SetReal: only the inputs Uy, Uz, y, z (value references 0 to 3) can be set"))
    return fmi2Error;
  for (i = 0; i < nvr; ++i) m->real[vr[i]] = value[i];
  return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
  Instance* m = (Instance*)c;
  size_t i;
  if (!refs_in(m, vr, nvr, value, VR_STATUS, VR_STATUS, "fmi2GetInteger: unknown value reference")) return fmi2Error;
  for (i = 0; i < nvr; ++i) value[i] = m->status;
  return fmi2OK;
}

/* No Boolean or String variables; the Integer status is an output only: only empty calls succeed. */
static fmi2Status no_variables(fmi2Component c, const void* vr, size_t nvr, const void* value) {
  (void)vr;
  (void)value;
  return c != NULL && nvr == 0 ? fmi2OK : fmi2Error;
}
#define PIEZO_UIO_NO_VARIABLES(name, T)                                                          \
  fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, T value[]) {       \
    return no_variables(c, vr, nvr, value);                                                      \
  }
PIEZO_UIO_NO_VARIABLES(fmi2SetInteger, const fmi2Integer)
PIEZO_UIO_NO_VARIABLES(fmi2GetBoolean, fmi2Boolean)
PIEZO_UIO_NO_VARIABLES(fmi2SetBoolean, const fmi2Boolean)
PIEZO_UIO_NO_VARIABLES(fmi2GetString, fmi2String)
PIEZO_UIO_NO_VARIABLES(fmi2SetString, const fmi2String)

/* Not offered (canGetAndSetFMUstate, canSerializeFMUstate, providesDirectionalDerivative are false):
 * every argument is ignored and the call fails. */
#define PIEZO_UIO_IGNORED(x) ((void)(x))
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* s) { return PIEZO_UIO_IGNORED(c), PIEZO_UIO_IGNORED(s), fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { return PIEZO_UIO_IGNORED(c), PIEZO_UIO_IGNORED(s), fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* s) { return PIEZO_UIO_IGNORED(c), PIEZO_UIO_IGNORED(s), fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t* n) {
  return PIEZO_UIO_IGNORED(c), PIEZO_UIO_IGNORED(s), PIEZO_UIO_IGNORED(n), fmi2Error;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
  return PIEZO_UIO_IGNORED(c), PIEZO_UIO_IGNORED(s), PIEZO_UIO_IGNORED(b), PIEZO_UIO_IGNORED(n), fmi2Error;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate* s) {
  return PIEZO_UIO_IGNORED(c), PIEZO_UIO_IGNORED(b), PIEZO_UIO_IGNORED(n), PIEZO_UIO_IGNORED(s), fmi2Error;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
  return PIEZO_UIO_IGNORED(c), PIEZO_UIO_IGNORED(u), PIEZO_UIO_IGNORED(nu), PIEZO_UIO_IGNORED(z),
         PIEZO_UIO_IGNORED(nz), PIEZO_UIO_IGNORED(dv), PIEZO_UIO_IGNORED(dz), fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
  return PIEZO_UIO_IGNORED(c), PIEZO_UIO_IGNORED(vr), PIEZO_UIO_IGNORED(nvr), PIEZO_UIO_IGNORED(order),
         PIEZO_UIO_IGNORED(value), fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
  return PIEZO_UIO_IGNORED(c), PIEZO_UIO_IGNORED(vr), PIEZO_UIO_IGNORED(nvr), PIEZO_UIO_IGNORED(order),
         PIEZO_UIO_IGNORED(value), fmi2Error;
}

/* One observer sample: the inputs set now are sample k; the outputs become its estimate F_hat[k]. */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
  Instance* m = (Instance*)c;
  const double ts = piezo_uio_sample_time();
  piezo_uio_real fy = 0, fz = 0, yh = 0, zh = 0;
  int st;
  (void)noSetFMUStatePriorToCurrentPoint;
  if (m == NULL) return fmi2Error;
  if (!(fabs(communicationStepSize - ts) <= 1e-9 * ts)) {
    char msg[160];
    snprintf(msg, sizeof msg, "fmi2DoStep: communication step %.17g s, expected the observer's sample time %.17g s",
             communicationStepSize, ts);
    log_error(m, msg);
    return fmi2Error;
  }
  st = piezo_uio_step(m->obs, (piezo_uio_real)m->real[VR_UY], (piezo_uio_real)m->real[VR_UZ],
                      (piezo_uio_real)m->real[VR_Y], (piezo_uio_real)m->real[VR_Z], &fy, &fz);
  if (st >= PIEZO_UIO_NOT_CONFIGURED) {
    log_error(m, piezo_uio_status_string(st));
    return fmi2Error;
  }
  piezo_uio_displacement(m->obs, &yh, &zh);
  m->real[VR_FY] = fy;
  m->real[VR_FZ] = fz;
  m->real[VR_YH] = yh;
  m->real[VR_ZH] = zh;
  m->status = st;
  m->time = currentCommunicationPoint + communicationStepSize;
  return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { return PIEZO_UIO_IGNORED(c), fmi2Error; }
/* Of the status queries only fmi2LastSuccessfulTime is answered (the step never runs asynchronously). */
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* value) {
  return PIEZO_UIO_IGNORED(c), PIEZO_UIO_IGNORED(s), PIEZO_UIO_IGNORED(value), fmi2Discard;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* value) {
  Instance* m = (Instance*)c;
  if (m == NULL || value == NULL || s != fmi2LastSuccessfulTime) return fmi2Discard;
  *value = m->time;
  return fmi2OK;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* value) {
  return PIEZO_UIO_IGNORED(c), PIEZO_UIO_IGNORED(s), PIEZO_UIO_IGNORED(value), fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* value) {
  return PIEZO_UIO_IGNORED(c), PIEZO_UIO_IGNORED(s), PIEZO_UIO_IGNORED(value), fmi2Discard;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* value) {
  return PIEZO_UIO_IGNORED(c), PIEZO_UIO_IGNORED(s), PIEZO_UIO_IGNORED(value), fmi2Discard;
}
