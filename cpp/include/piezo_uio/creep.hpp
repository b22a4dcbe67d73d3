// piezo_uio: the creep filter (slow first-order modes after any hysteresis operator, docs/hysteresis.md).
#pragma once

#include <Eigen/Core>

#include <cmath>

#include "detail/common.hpp"

namespace piezo_uio {

//! Creep of up to NC first-order modes (docs/hysteresis.md, "creep"), on the hysteresis output h [um]:
//!   z_m[k] = a_m z_m[k-1] + (1 - a_m) h[k],   z_m[-1] = 0,   a_m = exp(-Ts / tau_m)
//!   g[k]   = h[k] + sum_m c_m z_m[k]   [um]
//! Static gain (1 + sum c_m) times that of h. Unused modes have a = 1 - a = c = 0 (they stay 0), so a
//! step is one fixed-size multiply-add per mode. No modes (m = 0) is the identity g = h.
template <typename Scalar, int NC>
class Creep {
 public:
  static_assert(NC >= 1 && NC <= 4, "creep: 1..4 modes of storage (docs/hysteresis.md: at most 4 modes)");
  using Vector = Eigen::Matrix<Scalar, NC, 1>;

  //! Validate and take time constants tau_m [s] (> 0) and relative gains c_m (any sign) with the sample
  //! time Ts [s] (design time). Zero modes (empty vectors) is allowed: the identity.
  template <typename D1, typename D2>
  ConfigStatus configure(const Eigen::MatrixBase<D1>& time_constants, const Eigen::MatrixBase<D2>& gains,
                         double ts) {
    configured_ = false;
    const Eigen::Index m = time_constants.size();
    if (gains.size() != m) return ConfigStatus::SizeMismatch;
    if (m > NC) return ConfigStatus::TooManyModes;
    if (!detail::all_finite(time_constants) || !detail::all_finite(gains) || !std::isfinite(ts))
      return ConfigStatus::NonFinite;
    if (!(ts > 0)) return ConfigStatus::BadTimeConstants;
    for (Eigen::Index i = 0; i < m; ++i)
      if (!(time_constants(i) > 0)) return ConfigStatus::BadTimeConstants;
    Eigen::Matrix<double, NC, 1> poles = Eigen::Matrix<double, NC, 1>::Zero();
    for (Eigen::Index i = 0; i < m; ++i) poles(i) = std::exp(-ts / static_cast<double>(time_constants(i)));
    return configure_poles(poles.head(m), gains);
  }

  //! As configure() with the discrete poles a_m = exp(-Ts / tau_m) in [0, 1) given (e.g. computed offline
  //! by piezo-uio export-header, so that a firmware build needs no exp()).
  template <typename D1, typename D2>
  ConfigStatus configure_poles(const Eigen::MatrixBase<D1>& poles, const Eigen::MatrixBase<D2>& gains) {
    configured_ = false;
    const Eigen::Index m = poles.size();
    if (gains.size() != m) return ConfigStatus::SizeMismatch;
    if (m > NC) return ConfigStatus::TooManyModes;
    if (!detail::all_finite(poles) || !detail::all_finite(gains)) return ConfigStatus::NonFinite;
    for (Eigen::Index i = 0; i < m; ++i)
      if (!(poles(i) >= 0 && poles(i) < 1)) return ConfigStatus::BadTimeConstants;
    a_.setZero();
    b_.setZero();
    c_.setZero();
    for (Eigen::Index i = 0; i < m; ++i) {
      a_(i) = static_cast<Scalar>(poles(i));
      b_(i) = static_cast<Scalar>(1 - poles(i));  // (1 - a_m) in the parameters' precision
      c_(i) = static_cast<Scalar>(gains(i));
    }
    m_ = m;
    reset();
    configured_ = true;
    return ConfigStatus::Ok;
  }

  //! One sample: hysteresis output h[k] [um] -> g[k] [um]. The caller passes a finite h (the held one
  //! when the input was not finite: the modes keep running on it).
  Scalar step(Scalar h) noexcept {
    z_ = (a_.array() * z_.array() + b_.array() * h).matrix();
    return h + c_.dot(z_);
  }

  void reset() noexcept { z_.setZero(); }

  Eigen::Index size() const noexcept { return m_; }  //!< modes in use
  bool configured() const noexcept { return configured_; }
  bool active() const noexcept { return m_ > 0; }
  auto poles() const noexcept { return a_.head(m_); }
  auto gains() const noexcept { return c_.head(m_); }
  auto state() const noexcept { return z_.head(m_); }

 private:
  Vector a_{Vector::Zero()};  //!< a_m = exp(-Ts / tau_m)
  Vector b_{Vector::Zero()};  //!< 1 - a_m
  Vector c_{Vector::Zero()};  //!< relative gains c_m
  Vector z_{Vector::Zero()};  //!< mode states z_m[k] [um]
  Eigen::Index m_{0};
  bool configured_{true};     //!< (no modes: the identity, valid without configure())
};

}  // namespace piezo_uio
