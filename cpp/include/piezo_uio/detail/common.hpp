// piezo_uio: common definitions of the header-only core (status codes, finiteness checks).
#pragma once

#include <Eigen/Core>

#include <cmath>
#include <cstdint>

namespace piezo_uio {

//! Result of configuring a block (design time). Anything but Ok leaves the block unconfigured.
enum class ConfigStatus : std::uint8_t {
  Ok = 0,
  SizeMismatch,        //!< a parameter has the wrong number of rows or columns
  NonFinite,           //!< a parameter holds NaN or inf
  BadThresholds,       //!< PI thresholds negative or not strictly increasing
  NotInvertible,       //!< PI cannot be inverted (needs threshold 0 first, with a nonzero weight)
  TooManyHysterons,    //!< more hysterons than the fixed size holds (or a build without PI storage)
  TooManyCells,        //!< more Preisach cells than the fixed size holds (or a build without Preisach)
  TooManyModes,        //!< more creep modes than the fixed size holds (at most 4)
  BadEdges,            //!< Preisach edges not strictly increasing
  BadTimeConstants,    //!< creep time constants (or sample time) not > 0, or poles not in [0, 1)
};

//! Status of one real-time step, as bit flags: Ok, or which inputs were not finite and what was done.
enum class StepStatus : std::uint8_t {
  Ok = 0,
  VoltageHeld = 1,          //!< U was not finite: the last finite U was used (PI states unchanged)
  MeasurementPredicted = 2, //!< delta was not finite: replaced by the observer's own prediction
  ForceHeld = 4,            //!< F was not finite (plant only): the last finite F was used
  NotConfigured = 8,        //!< step() called before a successful configure(): outputs are zero
  Overflow = 16,            //!< observer: the update would overflow (a non-finite new state or output from
                            //!< finite inputs): the measurement was predicted instead (if that overflowed
                            //!< too, the observer state was reset to zero); the state stays finite
};

//! Result of starting an observer from an initial hysteresis memory state (Observer::start_at_rest,
//! find_rest_excursion): the initial state of a log that begins at rest (docs/calibration.md, "The initial state").
enum class StartStatus : std::uint8_t {
  Ok = 0,
  NotConfigured,   //!< called before a successful configure(): nothing changed
  BadExcursion,    //!< an excursion or voltage bound not finite, beyond kInputLimit, or lo > hi: nothing changed
  BadMeasurement,  //!< the displacement at rest to explain is not finite (search): nothing changed
  BadSettle,       //!< settle_samples < 0: nothing changed
  Overflow,        //!< the settling overflowed (an unstable prediction): the state was reset to zero
};

//! |U| [V] or |y|, |z| [um] beyond this is no measurement of a piezo actuator (stroke +-50 um, drive
//! +-10 V.. a few 100 V): the observer treats such a finite sample as it treats a non-finite one (voltage
//! held, displacement predicted), so that one corrupt sample (1e308, 3e38) cannot overflow its state.
inline constexpr double kInputLimit = 1e6;

constexpr StepStatus operator|(StepStatus a, StepStatus b) noexcept {
  return static_cast<StepStatus>(static_cast<std::uint8_t>(a) | static_cast<std::uint8_t>(b));
}
constexpr StepStatus& operator|=(StepStatus& a, StepStatus b) noexcept { return a = a | b; }
constexpr bool any(StepStatus s) noexcept { return s != StepStatus::Ok; }
constexpr bool has(StepStatus s, StepStatus flag) noexcept {
  return (static_cast<std::uint8_t>(s) & static_cast<std::uint8_t>(flag)) != 0;
}

//! Human-readable name of a configuration status (static storage, never null).
constexpr const char* to_string(ConfigStatus s) noexcept {
  switch (s) {
    case ConfigStatus::Ok: return "ok";
    case ConfigStatus::SizeMismatch: return "size mismatch";
    case ConfigStatus::NonFinite: return "non-finite parameter";
    case ConfigStatus::BadThresholds: return "thresholds must be >= 0 and strictly increasing";
    case ConfigStatus::NotInvertible: return "not invertible (needs a first threshold 0 and a strictly monotone loading curve)";
    case ConfigStatus::TooManyHysterons: return "more hysterons than the fixed size holds";
    case ConfigStatus::TooManyCells: return "more Preisach cells than the fixed size holds";
    case ConfigStatus::TooManyModes: return "more creep modes than the fixed size holds (at most 4)";
    case ConfigStatus::BadEdges: return "Preisach edges must be strictly increasing";
    case ConfigStatus::BadTimeConstants: return "creep time constants and the sample time must be > 0";
  }
  return "unknown";
}

//! Human-readable name of a start status (static storage, never null).
constexpr const char* to_string(StartStatus s) noexcept {
  switch (s) {
    case StartStatus::Ok: return "ok";
    case StartStatus::NotConfigured: return "not configured";
    case StartStatus::BadExcursion: return "excursion or voltage range not finite, beyond the input limit, or empty";
    case StartStatus::BadMeasurement: return "displacement at rest not finite";
    case StartStatus::BadSettle: return "settle samples must be >= 0";
    case StartStatus::Overflow: return "the settling overflowed: state reset to zero";
  }
  return "unknown";
}

namespace detail {

template <typename Scalar>
inline bool finite(Scalar v) noexcept {
  return std::isfinite(v);
}

//! |v| <= kInputLimit (false for NaN and inf): an input the observer takes as a measurement.
template <typename Scalar>
inline bool usable(Scalar v) noexcept {
  return std::abs(v) <= static_cast<Scalar>(kInputLimit);
}

//! The step's overflow check, one reduction: false when an entry is NaN or inf, or when the entries
//! are so large that their sum overflows (a state near the largest float is treated as overflowing).
template <typename Derived>
inline bool sum_finite(const Eigen::MatrixBase<Derived>& m) noexcept {
  return std::isfinite(m.derived().sum());
}

template <typename Derived>
inline bool all_finite(const Eigen::MatrixBase<Derived>& m) noexcept {
  // (m - m) is 0 for finite entries and NaN otherwise; avoids a branch per entry.
  return ((m.derived().array() - m.derived().array()) == 0).all();
}

//! The checks a cell grid (preisach, everett) shares: N + 1 = edges.size() >= 2 edges, at most NP cells
//! (NP = Eigen::Dynamic: any), N (N + 1) / 2 weights, every number finite, strictly increasing edges.
template <int NP, typename D1, typename D2>
inline ConfigStatus check_cell_grid(const Eigen::MatrixBase<D1>& edges, const Eigen::MatrixBase<D2>& weights,
                                    double linear) noexcept {
  const Eigen::Index n = edges.size() - 1;
  if (n < 1) return ConfigStatus::SizeMismatch;
  if (NP != Eigen::Dynamic && n > NP) return ConfigStatus::TooManyCells;
  if (weights.size() != n * (n + 1) / 2) return ConfigStatus::SizeMismatch;
  if (!all_finite(edges) || !all_finite(weights) || !finite(linear)) return ConfigStatus::NonFinite;
  for (Eigen::Index i = 1; i <= n; ++i)
    if (!(edges(i) > edges(i - 1))) return ConfigStatus::BadEdges;
  return ConfigStatus::Ok;
}

//! v(i) of an Eigen vector expression as v[i], cast to T: the table builders (preisach_tables,
//! everett_tables) take it or a plain array (the tables the compiler builds for flash).
template <typename D, typename T>
struct Indexed {
  const D& v;
  constexpr T operator[](int i) const { return static_cast<T>(v(i)); }
};

//! Resize a dynamic matrix (design time only); a fixed-size one must already have the size.
template <typename M>
inline bool fit(M& m, Eigen::Index rows, Eigen::Index cols) {
  if (M::RowsAtCompileTime != Eigen::Dynamic && M::RowsAtCompileTime != rows) return false;
  if (M::ColsAtCompileTime != Eigen::Dynamic && M::ColsAtCompileTime != cols) return false;
  m.resize(rows, cols);
  return true;
}

}  // namespace detail
}  // namespace piezo_uio
