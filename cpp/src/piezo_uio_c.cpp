// piezo_uio C API (see piezo_uio_c.h): a static pool of flash observers (flash_observer.hpp) running the
// exported header's design: SparseFlashObserver (the product over the nonzeros) when the header carries
// the sparsity structure (PIEZO_UIO_PARAMS_HAS_SPARSE), FlashObserver (dense) otherwise or when
// PIEZO_UIO_DENSE_STEP is defined.
#include "piezo_uio_c.h"

#include <piezo_uio/flash_observer.hpp>

#ifndef PIEZO_UIO_MAX_CONTEXTS
#define PIEZO_UIO_MAX_CONTEXTS 1
#endif

namespace pu = piezo_uio;
namespace ex = piezo_uio::exported;

static_assert(sizeof(piezo_uio_real) == sizeof(ex::Scalar),
              "piezo_uio_real (PIEZO_UIO_DOUBLE defined or not) must match the exported header's scalar");
static_assert(PIEZO_UIO_MAX_CONTEXTS >= 1, "at least one context");

#if defined(PIEZO_UIO_PARAMS_HAS_SPARSE) && !defined(PIEZO_UIO_DENSE_STEP)
using CObserver = ex::SparseFlashObserver;
#else
using CObserver = ex::FlashObserver;
#endif

struct piezo_uio_ctx {
  CObserver obs;  //!< matrices read in place from the exported arrays (flash)
  bool in_use;
};

namespace {

piezo_uio_ctx g_pool[PIEZO_UIO_MAX_CONTEXTS];

// the core's flags are the C API's, except Overflow (16 in the core, PIEZO_UIO_OVERFLOW = 4 here: 16 is an error)
constexpr int to_c(pu::StepStatus s) noexcept {
  return pu::has(s, pu::StepStatus::Overflow)
             ? (static_cast<int>(s) & ~static_cast<int>(pu::StepStatus::Overflow)) | PIEZO_UIO_OVERFLOW
             : static_cast<int>(s);
}
static_assert(to_c(pu::StepStatus::Overflow) == PIEZO_UIO_OVERFLOW, "status values");
static_assert(to_c(pu::StepStatus::VoltageHeld) == PIEZO_UIO_VOLTAGE_HELD, "status values");
static_assert(to_c(pu::StepStatus::MeasurementPredicted) == PIEZO_UIO_MEASUREMENT_PREDICTED, "status values");
static_assert(to_c(pu::StepStatus::NotConfigured) == PIEZO_UIO_NOT_CONFIGURED, "status values");

#if defined(PIEZO_UIO_PARAMS_HAS_INITIAL_STATE)
constexpr int kSettle = ex::params::kSettleSamples;
constexpr const double* kRange = ex::params::kVoltageRange;
#else
// (a header without the initial-state constants: 1 s of rest, the paper's +-10 V)
constexpr int kSettle = static_cast<int>(1.0 / ex::params::kTs + 0.5);
constexpr double kRange[4] = {-10.0, 10.0, -10.0, 10.0};
#endif
static_assert(kSettle >= 0, "settle samples");

int from_start(pu::StartStatus s) noexcept {
  switch (s) {
    case pu::StartStatus::Ok: return PIEZO_UIO_OK;
    case pu::StartStatus::NotConfigured: return PIEZO_UIO_NOT_CONFIGURED;
    case pu::StartStatus::Overflow: return PIEZO_UIO_OVERFLOW;
    default: return PIEZO_UIO_INVALID_ARGUMENT;
  }
}

bool valid(const piezo_uio_ctx* ctx) noexcept {
  return ctx != nullptr && ctx >= g_pool && ctx < g_pool + PIEZO_UIO_MAX_CONTEXTS && ctx->in_use;
}

}  // namespace

extern "C" {

int piezo_uio_init(piezo_uio_ctx** ctx) {
  if (ctx == nullptr) return PIEZO_UIO_INVALID_ARGUMENT;
  *ctx = nullptr;
  for (auto& slot : g_pool) {
    if (slot.in_use) continue;
    if (ex::configure_exported(slot.obs) != pu::ConfigStatus::Ok) return PIEZO_UIO_CONFIG_FAILED;
    slot.in_use = true;
    *ctx = &slot;
    return PIEZO_UIO_OK;
  }
  return PIEZO_UIO_NO_FREE_CONTEXT;
}

int piezo_uio_step(piezo_uio_ctx* ctx, piezo_uio_real Uy, piezo_uio_real Uz, piezo_uio_real y,
                   piezo_uio_real z, piezo_uio_real* Fy, piezo_uio_real* Fz) {
  if (Fy == nullptr || Fz == nullptr) {
    if (Fy != nullptr) *Fy = 0;
    if (Fz != nullptr) *Fz = 0;
    return PIEZO_UIO_INVALID_ARGUMENT;
  }
  if (!valid(ctx)) {
    *Fy = *Fz = 0;
    return ctx == nullptr ? PIEZO_UIO_INVALID_ARGUMENT : PIEZO_UIO_NOT_CONFIGURED;
  }
  const pu::StepStatus s = ctx->obs.step(Uy, Uz, y, z);
  if (pu::has(s, pu::StepStatus::NotConfigured)) {
    *Fy = *Fz = 0;
    return to_c(s);
  }
  const auto f = ctx->obs.force();
  *Fy = f(0);
  *Fz = f(1);
  return to_c(s);
}

int piezo_uio_displacement(const piezo_uio_ctx* ctx, piezo_uio_real* y, piezo_uio_real* z) {
  if (y == nullptr || z == nullptr || ctx == nullptr) return PIEZO_UIO_INVALID_ARGUMENT;
  if (!valid(ctx)) {
    *y = *z = 0;
    return PIEZO_UIO_NOT_CONFIGURED;
  }
  const auto d = ctx->obs.displacement();
  *y = d(0);
  *z = d(1);
  return PIEZO_UIO_OK;
}

int piezo_uio_reset(piezo_uio_ctx* ctx) {
  if (ctx == nullptr) return PIEZO_UIO_INVALID_ARGUMENT;
  if (!valid(ctx)) return PIEZO_UIO_NOT_CONFIGURED;
  ctx->obs.reset();
  return PIEZO_UIO_OK;
}

int piezo_uio_start_at_rest(piezo_uio_ctx* ctx, piezo_uio_real y_rest, piezo_uio_real z_rest,
                            piezo_uio_real* excursion, piezo_uio_real* remanent) {
  if (ctx == nullptr) return PIEZO_UIO_INVALID_ARGUMENT;
  if (!valid(ctx)) return PIEZO_UIO_NOT_CONFIGURED;
  const ex::Scalar lo[2] = {static_cast<ex::Scalar>(kRange[0]), static_cast<ex::Scalar>(kRange[2])};
  const ex::Scalar hi[2] = {static_cast<ex::Scalar>(kRange[1]), static_cast<ex::Scalar>(kRange[3])};
  ex::Scalar v[2] = {0, 0}, rem[2] = {0, 0};
  pu::StartStatus s = pu::find_rest_excursion(ctx->obs.hysteresis(), y_rest, z_rest, lo, hi, v, rem);
  if (s == pu::StartStatus::Ok) s = ctx->obs.start_at_rest(v[0], v[1], kSettle, y_rest, z_rest);
  if (s != pu::StartStatus::Ok && s != pu::StartStatus::Overflow) ctx->obs.reset();  // (the search's scratch)
  for (int j = 0; j < 2; ++j) {
    if (excursion != nullptr) excursion[j] = v[j];
    if (remanent != nullptr) remanent[j] = rem[j];
  }
  return from_start(s);
}

int piezo_uio_set_initial_state(piezo_uio_ctx* ctx, piezo_uio_real vy, piezo_uio_real vz) {
  if (ctx == nullptr) return PIEZO_UIO_INVALID_ARGUMENT;
  if (!valid(ctx)) return PIEZO_UIO_NOT_CONFIGURED;
  return from_start(ctx->obs.start_at_rest(vy, vz, kSettle));
}

int piezo_uio_settle_samples(void) { return kSettle; }

void piezo_uio_release(piezo_uio_ctx* ctx) {
  if (!valid(ctx)) return;
  ctx->obs.reset();
  ctx->in_use = false;
}

double piezo_uio_sample_time(void) { return ex::params::kTs; }
const char* piezo_uio_method(void) { return ex::params::kMethod; }
int piezo_uio_internal_states(void) { return ex::kNw; }

const char* piezo_uio_status_string(int status) {
  if (status & PIEZO_UIO_NO_FREE_CONTEXT) return "no free context";
  if (status & PIEZO_UIO_CONFIG_FAILED) return "compiled-in parameters refused";
  if (status & PIEZO_UIO_INVALID_ARGUMENT) return "invalid argument (null pointer)";
  if (status & PIEZO_UIO_NOT_CONFIGURED) return "not configured";
  if (status & PIEZO_UIO_OVERFLOW) return "update would overflow: measurement predicted";
  if (status & PIEZO_UIO_MEASUREMENT_PREDICTED) return "measurement not finite: predicted";
  if (status & PIEZO_UIO_VOLTAGE_HELD) return "voltage not finite: held";
  if (status == PIEZO_UIO_OK) return "ok";
  return "unknown status";
}

}  // extern "C"
