// piezo_uio: the 2x2 hysteresis matrix Gamma of paper Eq. 4, one classical PI per transfer.
#pragma once

#include <Eigen/Core>

#include "prandtl_ishlinskii.hpp"

namespace piezo_uio {

//! Transfer order used everywhere: g = [Gamma_yy(Uy), Gamma_yz(Uz), Gamma_zy(Uy), Gamma_zz(Uz)].
//! Key ij is output i driven by input U_j.
enum Transfer : int { kYY = 0, kYZ = 1, kZY = 2, kZZ = 3 };

//! Input index j of transfer t (0 for Uy, 1 for Uz).
constexpr int input_of(int t) noexcept { return t % 2; }

//! Gamma(U) (Eq. 4): four classical PI operators of up to NH hysterons each [V] -> [um].
template <typename Scalar, int NH>
class HysteresisMatrix {
 public:
  using PI = PrandtlIshlinskii<Scalar, NH>;
  using Vector4 = Eigen::Matrix<Scalar, 4, 1>;

  //! Configure transfer t (kYY..kZZ) from its thresholds [V] and weights [um/V].
  template <typename D1, typename D2>
  ConfigStatus configure(int t, const Eigen::MatrixBase<D1>& thresholds, const Eigen::MatrixBase<D2>& weights) {
    if (t < 0 || t > 3) return ConfigStatus::SizeMismatch;
    return pi_[t].configure(thresholds, weights);
  }

  bool configured() const noexcept {
    return pi_[0].configured() && pi_[1].configured() && pi_[2].configured() && pi_[3].configured();
  }

  //! One sample: U = (Uy, Uz) [V] -> g [um]. The caller checks finiteness (a non-finite U holds).
  const Vector4& step(Scalar uy, Scalar uz) noexcept {
    // Same as pi_[t].step(U_j) for each t: one finiteness check per input, not per transfer.
    if (detail::finite(uy)) {
      g_(0) = pi_[0].step_finite(uy);
      g_(2) = pi_[2].step_finite(uy);
    }
    if (detail::finite(uz)) {
      g_(1) = pi_[1].step_finite(uz);
      g_(3) = pi_[3].step_finite(uz);
    }
    return g_;
  }

  //! A sample with U held (the last finite U used): a classical PI does not change (rate independent).
  const Vector4& hold() noexcept { return g_; }

  //! A long rest: nothing to settle for a classical PI (no creep).
  const Vector4& settle() noexcept { return g_; }

  void reset() noexcept {
    for (auto& p : pi_) p.reset();
    g_.setZero();
  }

  const Vector4& output() const noexcept { return g_; }
  const PI& operator[](int t) const noexcept { return pi_[t]; }

 private:
  PI pi_[4];
  Vector4 g_{Vector4::Zero()};
};

}  // namespace piezo_uio
