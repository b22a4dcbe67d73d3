// piezo_uio: the asymmetric Prandtl-Ishlinskii operator (classical PI plus a memoryless polynomial of the
// input, docs/hysteresis.md "api").
#pragma once

#include <Eigen/Core>

#include "detail/common.hpp"
#include "prandtl_ishlinskii.hpp"

namespace piezo_uio {

//! Asymmetric PI with up to NH hysterons (docs/hysteresis.md, "api"):
//!   g[k] = sum_i w_i s_i[k] + a_2 u[k]^2 + a_3 u[k]^3 + a_4 u[k]^4   [um]
//! with s_i the play states of the classical PI (Eq. 6-7). poly = (a_2 .. a_P), P <= 4, any sign
//! [um/V^p]; missing coefficients are 0. The polynomial is evaluated as u^2 (a_2 + u (a_3 + u a_4)).
template <typename Scalar, int NH>
class AsymmetricPI {
 public:
  using PI = PrandtlIshlinskii<Scalar, NH>;
  using Poly = Eigen::Matrix<Scalar, 3, 1>;
  static constexpr int kMaxPoly = 3;  //!< a_2, a_3, a_4

  //! thresholds [V] and weights [um/V] as PrandtlIshlinskii::configure, poly (0..3 values) [um/V^p].
  template <typename D1, typename D2, typename D3>
  ConfigStatus configure(const Eigen::MatrixBase<D1>& thresholds, const Eigen::MatrixBase<D2>& weights,
                         const Eigen::MatrixBase<D3>& poly) {
    configured_ = false;
    if (poly.size() > kMaxPoly) return ConfigStatus::SizeMismatch;
    if (!detail::all_finite(poly)) return ConfigStatus::NonFinite;
    const ConfigStatus s = pi_.configure(thresholds, weights);
    if (s != ConfigStatus::Ok) return s;
    a_.setZero();
    for (Eigen::Index p = 0; p < poly.size(); ++p) a_(p) = static_cast<Scalar>(poly(p));
    np_ = poly.size();
    reset();
    configured_ = true;
    return ConfigStatus::Ok;
  }

  //! One sample [V] -> [um]; a non-finite u holds the plays and returns the previous output.
  Scalar step(Scalar u) noexcept {
    if (!detail::finite(u)) return out_;
    return step_finite(u);
  }

  EIGEN_ALWAYS_INLINE Scalar step_finite(Scalar u) noexcept {
    out_ = pi_.step_finite(u) + u * u * (a_(0) + u * (a_(1) + u * a_(2)));
    return out_;
  }

  void reset() noexcept {
    pi_.reset();
    out_ = Scalar(0);
  }

  bool configured() const noexcept { return configured_; }
  Scalar output() const noexcept { return out_; }
  const PI& pi() const noexcept { return pi_; }
  auto poly() const noexcept { return a_.head(np_); }

 private:
  PI pi_;
  Poly a_{Poly::Zero()};  //!< a_2, a_3, a_4
  Eigen::Index np_{0};
  Scalar out_{0};
  bool configured_{false};
};

}  // namespace piezo_uio
