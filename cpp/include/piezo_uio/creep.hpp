// piezo_uio: the creep filter (slow first-order modes after any hysteresis operator, docs/hysteresis.md).
#pragma once

#include <Eigen/Core>

#include <cmath>

#include "detail/common.hpp"

namespace piezo_uio {

//! Creep of up to NC first-order modes (docs/hysteresis.md, "creep"), on the hysteresis output h [um]:
//!   z_m[k] = a_m z_m[k-1] + (1 - a_m) h[k],   z_m[-1] = 0,   a_m = exp(-Ts / tau_m)
//!   g[k]   = h[k] + sum_m c_m z_m[k]   [um]
//! computed as z_m += b_m (h - z_m) with the rate b_m = 1 - a_m = -expm1(-Ts / tau_m): the same
//! recursion, but its fixed point is exactly z = h in any precision (in float, a_m = 0.99995 for
//! tau = 1 s at 50 us would carry a 1e-3 relative error into 1 - a_m and the static gain).
//! Static gain (1 + sum c_m) times that of h. Unused modes have b = c = 0 (they stay 0), so a step is
//! a fixed-size multiply-add per mode. No modes (m = 0) is the identity g = h.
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
    Eigen::Matrix<double, NC, 1> rates = Eigen::Matrix<double, NC, 1>::Zero();
    for (Eigen::Index i = 0; i < m; ++i) rates(i) = -std::expm1(-ts / static_cast<double>(time_constants(i)));
    return configure_rates(rates.head(m), gains);
  }

  //! As configure() with the rates b_m = 1 - exp(-Ts / tau_m) in (0, 1] given (computed offline by
  //! piezo-uio export-header, so that a firmware build needs no exp()).
  template <typename D1, typename D2>
  ConfigStatus configure_rates(const Eigen::MatrixBase<D1>& rates, const Eigen::MatrixBase<D2>& gains) {
    configured_ = false;
    const Eigen::Index m = rates.size();
    if (gains.size() != m) return ConfigStatus::SizeMismatch;
    if (m > NC) return ConfigStatus::TooManyModes;
    if (!detail::all_finite(rates) || !detail::all_finite(gains)) return ConfigStatus::NonFinite;
    for (Eigen::Index i = 0; i < m; ++i)
      if (!(rates(i) > 0 && rates(i) <= 1)) return ConfigStatus::BadTimeConstants;
    b_.setZero();
    c_.setZero();
    for (Eigen::Index i = 0; i < m; ++i) {
      b_(i) = static_cast<Scalar>(rates(i));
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
    z_.array() += b_.array() * (h - z_.array());
    return h + c_.dot(z_);
  }

  void reset() noexcept { z_.setZero(); }

  //! The modes at their fixed point on a held h [um] (z_m = h: the creep of a long rest has ended).
  void settle(Scalar h) noexcept { z_.setConstant(h); }

  Eigen::Index size() const noexcept { return m_; }  //!< modes in use
  bool configured() const noexcept { return configured_; }
  bool active() const noexcept { return m_ > 0; }
  auto rates() const noexcept { return b_.head(m_); }
  auto gains() const noexcept { return c_.head(m_); }
  auto state() const noexcept { return z_.head(m_); }

 private:
  Vector b_{Vector::Zero()};  //!< rates b_m = 1 - a_m = 1 - exp(-Ts / tau_m)
  Vector c_{Vector::Zero()};  //!< relative gains c_m
  Vector z_{Vector::Zero()};  //!< mode states z_m[k] [um]
  Eigen::Index m_{0};
  bool configured_{true};     //!< (no modes: the identity, valid without configure())
};

}  // namespace piezo_uio
