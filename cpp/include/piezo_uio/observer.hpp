// piezo_uio: the run-time force and state observer (paper Eq. 9-12 and the alternatives), one form for
// every method: the PI front end Gamma(U) followed by a fixed-size discrete linear update.
#pragma once

#include <Eigen/Core>

#include <limits>

#include "detail/common.hpp"
#include "detail/gemv.hpp"
#include "hysteresis_matrix.hpp"
#include "initial_state.hpp"

namespace piezo_uio {

//! The matrices of an Observer held in the object (RAM), set at design time by configure(): the stacked
//! [Ao Bo; Co(0:4) Do(0:4)] (column-major, so that a step is one product), [Cx Dx] for x_hat, Cp, Dp,
//! zero-padded to NW x NX. The interface an Observer storage provides (flash_observer.hpp has
//! the one over constexpr arrays in flash):
//!   kRows = nw + 4, kCols = nw + 6 (compile-time, or Eigen::Dynamic), padded_size() (nw after padding),
//!   internal_size(), model_order() (nw, nx in use), cp(), dp(),
//!   product(wu, res): res = [Ao Bo; Cf Df] wu,   state(wu, x): x = [Cx Dx] wu   (noexcept, no heap),
//!   configure(...) -> ConfigStatus (design time; the arguments are the storage's).
template <typename Scalar, int NW, int NX>
class OwnedMatrices {
 public:
  static constexpr int kInputs = 6;
  static constexpr int kRows = NW == Eigen::Dynamic ? Eigen::Dynamic : NW + 4;
  static constexpr int kCols = NW == Eigen::Dynamic ? Eigen::Dynamic : NW + kInputs;

  OwnedMatrices() { resize(NW == Eigen::Dynamic ? 0 : NW, NX == Eigen::Dynamic ? 0 : NX); }

  //! Ao (nw x nw), Bo (nw x 6), Co (4+nx x nw), Do (4+nx x 6), Cp (2 x nw), Dp (2 x 4). Design time;
  //! a refused set leaves the matrices unchanged.
  template <typename DA, typename DB, typename DC, typename DD, typename DCP, typename DDP>
  ConfigStatus configure(const Eigen::MatrixBase<DA>& ao, const Eigen::MatrixBase<DB>& bo,
                         const Eigen::MatrixBase<DC>& co, const Eigen::MatrixBase<DD>& d_o,
                         const Eigen::MatrixBase<DCP>& cp, const Eigen::MatrixBase<DDP>& dp) {
    const Eigen::Index nw = ao.rows();
    const Eigen::Index nx = co.rows() - 4;
    if (ao.cols() != nw || bo.rows() != nw || bo.cols() != kInputs || nx < 0 || co.cols() != nw ||
        d_o.rows() != nx + 4 || d_o.cols() != kInputs || cp.rows() != 2 || cp.cols() != nw ||
        dp.rows() != 2 || dp.cols() != 4)
      return ConfigStatus::SizeMismatch;
    if ((NW != Eigen::Dynamic && nw > NW) || (NX != Eigen::Dynamic && nx > NX)) return ConfigStatus::SizeMismatch;
    if (!detail::all_finite(ao) || !detail::all_finite(bo) || !detail::all_finite(co) ||
        !detail::all_finite(d_o) || !detail::all_finite(cp) || !detail::all_finite(dp))
      return ConfigStatus::NonFinite;
    resize(NW == Eigen::Dynamic ? nw : NW, NX == Eigen::Dynamic ? nx : NX);
    const Eigen::Index n = padded_size();
    // rows: w[k+1], then F_hat, delta_hat
    m_.block(0, 0, nw, nw) = ao.template cast<Scalar>();
    m_.block(0, n, nw, kInputs) = bo.template cast<Scalar>();
    m_.block(n, 0, 4, nw) = co.topRows(4).template cast<Scalar>();
    m_.block(n, n, 4, kInputs) = d_o.topRows(4).template cast<Scalar>();
    mx_.block(0, 0, nx, nw) = co.bottomRows(nx).template cast<Scalar>();
    mx_.block(0, n, nx, kInputs) = d_o.bottomRows(nx).template cast<Scalar>();
    cp_.leftCols(nw) = cp.template cast<Scalar>();
    dp_ = dp.template cast<Scalar>();
    nw_ = nw;
    nx_ = nx;
    return ConfigStatus::Ok;
  }

  Eigen::Index padded_size() const noexcept { return cp_.cols(); }
  Eigen::Index internal_size() const noexcept { return nw_; }
  Eigen::Index model_order() const noexcept { return nx_; }
  const Eigen::Matrix<Scalar, 2, NW>& cp() const noexcept { return cp_; }
  const Eigen::Matrix<Scalar, 2, 4>& dp() const noexcept { return dp_; }

  //! res = [Ao Bo; Cf Df] wu: one fixed-size column-major product (detail::colmajor_gemv).
  template <typename DX, typename DY>
  void product(const Eigen::MatrixBase<DX>& wu, Eigen::MatrixBase<DY>& res) const noexcept {
    if constexpr (NW != Eigen::Dynamic) {
      detail::colmajor_gemv(m_, wu, res);
    } else {
      res.derived().noalias() = m_ * wu;
    }
  }
  //! x = [Cx Dx] wu (one row, NX = 1, is a row-major Eigen matrix: the plain product).
  template <typename DX, typename DY>
  void state(const Eigen::MatrixBase<DX>& wu, Eigen::MatrixBase<DY>& x) const noexcept {
    if constexpr (NW != Eigen::Dynamic && NX != Eigen::Dynamic && NX > 1) {
      detail::colmajor_gemv(mx_, wu, x);
    } else {
      x.derived().noalias() = mx_ * wu;
    }
  }

 private:
  void resize(Eigen::Index nw, Eigen::Index nx) {
    m_.setZero(nw + 4, nw + kInputs);
    mx_.setZero(nx, nw + kInputs);
    cp_.setZero(2, nw);
    dp_.setZero();
    nw_ = nx_ = 0;
  }

  Eigen::Matrix<Scalar, kRows, kCols> m_;  //!< [Ao Bo; Co(0:4) Do(0:4)]
  Eigen::Matrix<Scalar, NX, kCols> mx_;    //!< [Cx Dx]: the rows of [Co Do] for x_hat
  Eigen::Matrix<Scalar, 2, NW> cp_;        //!< measurement prediction from w
  Eigen::Matrix<Scalar, 2, 4> dp_;         //!< measurement prediction from g
  Eigen::Index nw_{0};
  Eigen::Index nx_{0};
};

//! Force / state observer at run time. With u[k] = [y, z, g_yy, g_yz, g_zy, g_zz] (g = Gamma(U[k])):
//!   out[k]  = Co w[k] + Do u[k],   out = [Fy_hat, Fz_hat [mN], y_hat, z_hat [um], x_hat (nx)]
//!   w[k+1]  = Ao w[k] + Bo u[k]
//! The matrices come from the design step (python: piezo_uio.observer.design), which folds the chosen method
//! (the inverse-dynamics UIO of Eq. 9-12 with its filter, the open-loop inverse dynamics, or the
//! augmented Kalman filter) into this form and checks its stability. When delta[k] is not finite it is
//! replaced by the prediction Cp w[k] + Dp g[k]; when U[k] is not finite the PI states are held (last g).
//! A finite input beyond kInputLimit is treated as a non-finite one; an update that would overflow
//! anyway (w[k+1] and the outputs do not sum to a finite number) is redone with the prediction, and resets w if that overflows
//! too (StepStatus::Overflow): the state is always finite.
//! NW internal states, NX model states, NH hysterons per PI; smaller designs are zero-padded (exact).
//! FrontEndT computes g = Gamma(U): the classical PI matrix (default), or a FrontEnd of model-file
//! version 2 (front_end.hpp: pi / api / preisach per transfer, optional creep); NH is then unused. It
//! needs step(uy, uz), hold() (a sample with U held), output(), reset() and configured().
//! MatricesT is where the matrices live and how [w[k+1]; out[k]] is multiplied out: OwnedMatrices (in
//! the object, set by configure(Ao, .., Dp)), or the exported design read in place from flash
//! (flash_observer.hpp); the step is this class's for every storage.
template <typename Scalar, int NW, int NX, int NH, typename FrontEndT = HysteresisMatrix<Scalar, NH>,
          typename MatricesT = OwnedMatrices<Scalar, NW, NX>>
class Observer {
 public:
  static constexpr int kInputs = 6;
  using Hysteresis = FrontEndT;
  using Matrices = MatricesT;
  using Vector2 = Eigen::Matrix<Scalar, 2, 1>;
  using Vector4 = Eigen::Matrix<Scalar, 4, 1>;
  using InputVector = Eigen::Matrix<Scalar, kInputs, 1>;
  using InternalVector = Eigen::Matrix<Scalar, NW, 1>;
  using StateVector = Eigen::Matrix<Scalar, NX, 1>;

  Observer() { resize(); }

  //! Take the matrices (design time): for OwnedMatrices Ao (nw x nw), Bo (nw x 6), Co (4+nx x nw),
  //! Do (4+nx x 6), Cp (2 x nw), Dp (2 x 4); a storage with fixed content (flash) takes none and checks
  //! its values. The state is zeroed; the front end is configured through hysteresis().
  template <typename... M>
  ConfigStatus configure(const M&... matrices) {
    const ConfigStatus s = mats_.configure(matrices...);
    if (s != ConfigStatus::Ok) return s;
    resize();
    configured_ = true;
    return ConfigStatus::Ok;
  }

  Hysteresis& hysteresis() noexcept { return gamma_; }
  const Hysteresis& hysteresis() const noexcept { return gamma_; }
  bool configured() const noexcept { return configured_ && gamma_.configured(); }

  //! One sample: U = (Uy, Uz) [V], measured delta = (y, z) [um] -> force() [mN] and displacement()
  //! [um] at sample k. Never throws, never allocates; non-finite inputs are held / predicted (status).
  StepStatus step(Scalar uy, Scalar uz, Scalar y, Scalar z) noexcept {
    if (!configured()) return StepStatus::NotConfigured;
    StepStatus status = StepStatus::Ok;
    if (detail::usable(uy) && detail::usable(uz)) {
      gamma_.step(uy, uz);
    } else {
      gamma_.hold();  // (no-op for the classical PI; creep modes advance on the held g)
      status |= StepStatus::VoltageHeld;
    }
    return status | update(y, z);
  }

  //! Start from the remanent state of a log that begins at rest (docs/calibration.md, "The initial state"), instead of the
  //! demagnetised one of reset(): the front end in the state of an earlier excursion v = (vy, vz) [V]
  //! now at U = 0 (set_excursion: 0 -> v -> 0, creep settled), then `settle_samples` samples at rest
  //! (U = 0) that lead w to its steady state there (the designed, stable Ao), on the displacement
  //! measured at rest (y_rest, z_rest) [um] (the mean of the first samples), or, when they are not
  //! finite (the default), on the state's own remanent displacement sum_j Gamma_ij(U_j) (D has unit DC
  //! gain). v = 0 by default is reset(). Validates, then returns Ok or why not (nothing changed on an
  //! error; Overflow: the state was reset to zero). Never throws, never allocates; settle_samples + 2
  //! steps of work (deterministic).
  StartStatus start_at_rest(Scalar vy, Scalar vz, int settle_samples,
                            Scalar y_rest = std::numeric_limits<Scalar>::quiet_NaN(),
                            Scalar z_rest = std::numeric_limits<Scalar>::quiet_NaN()) noexcept {
    if (!configured()) return StartStatus::NotConfigured;
    if (!detail::usable(vy) || !detail::usable(vz)) return StartStatus::BadExcursion;
    if (settle_samples < 0) return StartStatus::BadSettle;
    reset();
    set_excursion(gamma_, vy, vz);
    if (!detail::usable(y_rest) || !detail::usable(z_rest)) {  // the state's own remanent displacement
      const Vector4& g = gamma_.output();
      y_rest = g(0) + g(1);
      z_rest = g(2) + g(3);
    }
    bool overflow = false;
    for (int k = 0; k < settle_samples; ++k) overflow |= has(update(y_rest, z_rest), StepStatus::Overflow);
    if (overflow) {
      reset();
      return StartStatus::Overflow;
    }
    return StartStatus::Ok;
  }

  //! Estimated force F_hat[k] = (Fy, Fz) [mN].
  Vector2 force() const noexcept { return res_.template tail<4>().template head<2>(); }
  //! Estimated displacement delta_hat[k] = (y, z) [um].
  Vector2 displacement() const noexcept { return res_.template tail<2>(); }
  //! Estimated model state x_hat[k] (nx entries in use), computed on demand from the last step.
  const StateVector& state() noexcept {
    mats_.state(wu_, x_);  // [Cx Dx] [w[k]; u[k]]
    return x_;
  }
  //! The internal state w[k+1] (for tests and checkpointing).
  auto internal_state() const noexcept { return w_next(); }

  void reset() noexcept {
    gamma_.reset();
    wu_.setZero();
    res_.setZero();
    x_.setZero();
  }

  Eigen::Index internal_size() const noexcept { return mats_.internal_size(); }
  Eigen::Index model_order() const noexcept { return mats_.model_order(); }

 private:
  //! The linear update after the front end: u = [delta (or its prediction); g], [w[k+1]; out[k]].
  EIGEN_ALWAYS_INLINE StepStatus update(Scalar y, Scalar z) noexcept {
    StepStatus status = StepStatus::Ok;
    w() = w_next();  // w[k], kept in wu_ for state()
    auto u = wu_.template tail<kInputs>();
    u.template tail<4>() = gamma_.output();
    if (detail::usable(y) && detail::usable(z)) {
      u(0) = y;
      u(1) = z;
    } else {
      predict();
      status |= StepStatus::MeasurementPredicted;
    }
    mats_.product(wu_, res_);  // [w[k+1]; F_hat[k]; delta_hat[k]]
    if (!detail::sum_finite(res_)) status |= recover();
    return status;
  }

  //! The update overflowed (cold path): redo it from w[k] with the predicted measurement; when that
  //! overflows too (w[k] itself is out of range), restart from w = 0. Returns the flags to add.
  StepStatus recover() noexcept {
    predict();
    mats_.product(wu_, res_);
    if (!detail::sum_finite(res_)) {
      wu_.setZero();
      res_.setZero();
    }
    return StepStatus::Overflow | StepStatus::MeasurementPredicted;
  }

  //! The measurement replaced by its prediction Cp w[k] + Dp g[k].
  void predict() noexcept {
    auto u = wu_.template tail<kInputs>();
    u.template head<2>().noalias() = mats_.cp() * w();
    u.template head<2>().noalias() += mats_.dp() * gamma_.output();
  }

  // w[k] in [w[k]; u[k]] and w[k+1] in [w[k+1]; out[k]]: fixed-size heads where NW is fixed (a head(n)
  // of run-time length compiles (GCC, -O3 -march=native) to alignment peeling and two memmove calls
  // per step; these are plain vector moves)
  auto w() noexcept {
    if constexpr (NW != Eigen::Dynamic) return wu_.template head<NW>();
    else return wu_.head(mats_.padded_size());
  }
  auto w() const noexcept {
    if constexpr (NW != Eigen::Dynamic) return wu_.template head<NW>();
    else return wu_.head(mats_.padded_size());
  }
  auto w_next() const noexcept {
    if constexpr (NW != Eigen::Dynamic) return res_.template head<NW>();
    else return res_.head(mats_.padded_size());
  }

  void resize() {
    const Eigen::Index n = mats_.padded_size();
    wu_.setZero(n + kInputs);
    res_.setZero(n + 4);
    x_.setZero(NX == Eigen::Dynamic ? mats_.model_order() : NX);
    configured_ = false;
  }

  Hysteresis gamma_;
  Matrices mats_;
  Eigen::Matrix<Scalar, Matrices::kCols, 1> wu_;  //!< [w[k]; u[k]] of the last step
  Eigen::Matrix<Scalar, Matrices::kRows, 1> res_;  //!< [w[k+1]; F_hat[k]; delta_hat[k]]
  StateVector x_;
  bool configured_{false};
};

}  // namespace piezo_uio
