// piezo_uio: the 2-DoF piezoelectric cantilever model of paper Eq. 1, sampled (exact zero-order hold).
#pragma once

#include <Eigen/Core>

#include "detail/common.hpp"
#include "discrete_lti.hpp"
#include "hysteresis_matrix.hpp"

namespace piezo_uio {

//! The plant of Eq. 1 in discrete time:
//!   g[k] = Gamma(U[k]) [um],  v[k] = g[k] + E F[k],  E = [[-s_yy,0],[0,-s_yz],[-s_zy,0],[0,-s_zz]] [um/mN]
//!   delta[k] = C x[k] [um],  x[k+1] = Ad x[k] + Bd v[k]
//! with D_ij DC-normalised and realised block-diagonally (one block per transfer). NX states (a smaller
//! realisation is padded), NH hysterons per PI. FrontEndT computes g = Gamma(U) (see Observer): the
//! classical PI matrix by default, or a FrontEnd of model-file version 2 (front_end.hpp).
template <typename Scalar, int NX, int NH, typename FrontEndT = HysteresisMatrix<Scalar, NH>>
class Plant {
 public:
  using Dynamics = DiscreteStateSpace<Scalar, NX, 4, 2>;
  using Hysteresis = FrontEndT;
  using Vector2 = Eigen::Matrix<Scalar, 2, 1>;
  using Vector4 = Eigen::Matrix<Scalar, 4, 1>;
  using Matrix42 = Eigen::Matrix<Scalar, 4, 2>;

  //! Ad (n x n), Bd (n x 4), C (2 x n), E (4 x 2). The PIs are configured through hysteresis().
  template <typename DA, typename DB, typename DC, typename DE>
  ConfigStatus configure(const Eigen::MatrixBase<DA>& ad, const Eigen::MatrixBase<DB>& bd,
                         const Eigen::MatrixBase<DC>& c, const Eigen::MatrixBase<DE>& e) {
    if (e.rows() != 4 || e.cols() != 2) return ConfigStatus::SizeMismatch;
    if (!detail::all_finite(e)) return ConfigStatus::NonFinite;
    const ConfigStatus s = dyn_.configure(ad, bd, c, Eigen::Matrix<Scalar, 2, 4>::Zero());
    if (s != ConfigStatus::Ok) return s;
    e_ = e.template cast<Scalar>();
    reset();
    return ConfigStatus::Ok;
  }

  Hysteresis& hysteresis() noexcept { return gamma_; }
  const Hysteresis& hysteresis() const noexcept { return gamma_; }
  bool configured() const noexcept { return dyn_.configured() && gamma_.configured(); }

  //! One sample: U [V], F [mN] -> delta [um] (available as displacement()). A non-finite U or F is
  //! replaced by its last finite value, and the status says so. No allocation, no throw.
  StepStatus step(Scalar uy, Scalar uz, Scalar fy, Scalar fz) noexcept {
    StepStatus status = StepStatus::Ok;
    if (!configured()) return StepStatus::NotConfigured;
    if (detail::finite(uy) && detail::finite(uz)) {
      gamma_.step(uy, uz);
    } else {
      gamma_.hold();  // (no-op for the classical PI; creep modes advance on the held g)
      status |= StepStatus::VoltageHeld;
    }
    if (detail::finite(fy) && detail::finite(fz)) {
      f_ << fy, fz;
    } else {
      status |= StepStatus::ForceHeld;
    }
    v_.noalias() = e_ * f_;
    v_ += gamma_.output();
    delta_ = dyn_.step(v_);
    return status;
  }

  void reset() noexcept {
    gamma_.reset();
    dyn_.reset();
    f_.setZero();
    v_.setZero();
    delta_.setZero();
  }

  const Vector2& displacement() const noexcept { return delta_; }  //!< delta[k] = (y, z) [um]
  const Vector4& gamma() const noexcept { return gamma_.output(); }  //!< g[k] [um]
  const typename Dynamics::StateVector& state() const noexcept { return dyn_.state(); }  //!< x[k+1]
  const Dynamics& dynamics() const noexcept { return dyn_; }

 private:
  Hysteresis gamma_;
  Dynamics dyn_;
  Matrix42 e_{Matrix42::Zero()};
  Vector2 f_{Vector2::Zero()};
  Vector4 v_{Vector4::Zero()};
  Vector2 delta_{Vector2::Zero()};
};

}  // namespace piezo_uio
