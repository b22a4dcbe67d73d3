// piezo_uio: the general hysteresis front end g = Gamma(U) of model-file version 2 (docs/hysteresis.md):
// per transfer ij one operator of a kind chosen at configure time (pi, api, preisach, everett), optionally
// followed by a creep filter; and the 2x2 front end of the four transfers.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <type_traits>

#include "asymmetric_pi.hpp"
#include "creep.hpp"
#include "detail/common.hpp"
#include "everett.hpp"
#include "hysteresis_matrix.hpp"
#include "preisach.hpp"
#include "prandtl_ishlinskii.hpp"

namespace piezo_uio {

//! Kind of a transfer's hysteresis operator (the "kind" of a model file version 2 entry).
enum class HysteresisKind : std::uint8_t {
  None = 0,      //!< not configured
  PI = 1,        //!< classical Prandtl-Ishlinskii ("pi")
  API = 2,       //!< asymmetric PI: PI + polynomial ("api")
  Preisach = 3,  //!< discrete Preisach ("preisach")
  Everett = 4,   //!< continuous Preisach through its Everett function ("everett")
};

namespace detail {
//! Placeholder for an operator kind a fixed-size build leaves out (size 0): no storage.
struct Absent {};

//! One sample of the four transfers of a front end (FrontEnd; the flash one of flash_observer.hpp):
//! transfer t (kYY..kZZ) is driven by U_{input_of(t)}, g(t) = step(t, u) when that input is finite, else
//! hold(t) (the transfer holds, its creep runs on).
template <typename Vec4, typename Scalar, typename Step, typename Hold>
EIGEN_ALWAYS_INLINE void step_transfers(Vec4& g, Scalar uy, Scalar uz, Step&& step, Hold&& hold) noexcept {
  const bool fy = finite(uy), fz = finite(uz);
  g(0) = fy ? step(0, uy) : hold(0);
  g(1) = fz ? step(1, uz) : hold(1);
  g(2) = fy ? step(2, uy) : hold(2);
  g(3) = fz ? step(3, uz) : hold(3);
}
}  // namespace detail

//! One transfer's operator: h = H(u) of the configured kind, then g = creep(h) when creep is configured.
//! Fixed storage for every kind the sizes allow: NH hysterons (pi, api), NP Preisach cells, NC creep
//! modes, NE everett cells (default NP: the same cell budget; its own parameter so that a build can
//! leave either Preisach kind out); a size 0 leaves that kind out (no storage; configuring it fails with
//! TooMany*). Any size may be Eigen::Dynamic except NC (0..4). A non-finite u holds the hysteresis state and its output h; the
//! creep filter keeps running on the held h (docs/hysteresis.md). step() never allocates or throws.
template <typename Scalar, int NH, int NP, int NC, int NE = NP>
class HysteresisOperator {
  static_assert(NH == Eigen::Dynamic || NH >= 0, "NH: hysterons >= 0 or Eigen::Dynamic");
  static_assert(NP == Eigen::Dynamic || NP >= 0, "NP: Preisach cells >= 0 or Eigen::Dynamic");
  static_assert(NC >= 0 && NC <= 4, "NC: 0..4 creep modes");
  static_assert(NE == Eigen::Dynamic || NE >= 0, "NE: everett cells >= 0 or Eigen::Dynamic");
  static constexpr bool kHasPI = NH != 0;
  static constexpr bool kHasPreisach = NP != 0;
  static constexpr bool kHasEverett = NE != 0;
  static constexpr bool kHasCreep = NC != 0;

 public:
  using API = std::conditional_t<kHasPI, AsymmetricPI<Scalar, (NH == 0 ? 1 : NH)>, detail::Absent>;
  using PreisachType = std::conditional_t<kHasPreisach, Preisach<Scalar, (NP == 0 ? 1 : NP)>, detail::Absent>;
  using EverettType = std::conditional_t<kHasEverett, EverettPreisach<Scalar, (NE == 0 ? 1 : NE)>, detail::Absent>;
  using CreepType = std::conditional_t<kHasCreep, Creep<Scalar, (NC == 0 ? 1 : NC)>, detail::Absent>;

  //! Classical PI: thresholds [V], weights [um/V] (PrandtlIshlinskii::configure). Creep is kept.
  template <typename D1, typename D2>
  ConfigStatus configure_pi(const Eigen::MatrixBase<D1>& thresholds, const Eigen::MatrixBase<D2>& weights) {
    return configure_api(thresholds, weights, Eigen::Matrix<Scalar, 0, 1>());
  }

  //! Asymmetric PI: as configure_pi plus poly = (a_2 .. a_P), P <= 4 [um/V^p].
  template <typename D1, typename D2, typename D3>
  ConfigStatus configure_api(const Eigen::MatrixBase<D1>& thresholds, const Eigen::MatrixBase<D2>& weights,
                             const Eigen::MatrixBase<D3>& poly) {
    kind_ = HysteresisKind::None;
    if constexpr (!kHasPI) {
      (void)thresholds, (void)weights, (void)poly;
      return ConfigStatus::TooManyHysterons;
    } else {
      const ConfigStatus s = api_.configure(thresholds, weights, poly);
      if (s != ConfigStatus::Ok) return s;
      kind_ = poly.size() == 0 ? HysteresisKind::PI : HysteresisKind::API;
      reset();
      return ConfigStatus::Ok;
    }
  }

  //! Discrete Preisach: edges (N + 1) [V], weights (N (N + 1) / 2) [um], linear a_1 [um/V]
  //! (Preisach::configure).
  template <typename D1, typename D2>
  ConfigStatus configure_preisach(const Eigen::MatrixBase<D1>& edges, const Eigen::MatrixBase<D2>& weights,
                                  double linear = 0.0) {
    kind_ = HysteresisKind::None;
    if constexpr (!kHasPreisach) {
      (void)edges, (void)weights, (void)linear;
      return ConfigStatus::TooManyCells;
    } else {
      const ConfigStatus s = preisach_.configure(edges, weights, linear);
      if (s != ConfigStatus::Ok) return s;
      kind_ = HysteresisKind::Preisach;
      reset();
      return ConfigStatus::Ok;
    }
  }

  //! Continuous Preisach ("everett"): edges (N + 1) [V], weights (N (N + 1) / 2) [um], linear a_1
  //! [um/V] (EverettPreisach::configure).
  template <typename D1, typename D2>
  ConfigStatus configure_everett(const Eigen::MatrixBase<D1>& edges, const Eigen::MatrixBase<D2>& weights,
                                 double linear = 0.0) {
    kind_ = HysteresisKind::None;
    if constexpr (!kHasEverett) {
      (void)edges, (void)weights, (void)linear;
      return ConfigStatus::TooManyCells;
    } else {
      const ConfigStatus s = everett_.configure(edges, weights, linear);
      if (s != ConfigStatus::Ok) return s;
      kind_ = HysteresisKind::Everett;
      reset();
      return ConfigStatus::Ok;
    }
  }

  //! Creep after the hysteresis: time constants [s], relative gains, sample time Ts [s]. Empty vectors
  //! remove the creep. On failure the transfer has no creep and the status says why.
  template <typename D1, typename D2>
  ConfigStatus configure_creep(const Eigen::MatrixBase<D1>& time_constants, const Eigen::MatrixBase<D2>& gains,
                               double ts) {
    creep_on_ = false;
    if constexpr (!kHasCreep) {
      (void)ts;
      if (time_constants.size() == 0 && gains.size() == 0) return ConfigStatus::Ok;
      return ConfigStatus::TooManyModes;
    } else {
      const ConfigStatus s = creep_.configure(time_constants, gains, ts);
      creep_on_ = s == ConfigStatus::Ok && creep_.active();
      reset();
      return s;
    }
  }

  //! As configure_creep with the rates b_m = 1 - exp(-Ts / tau_m) given (Creep::configure_rates).
  template <typename D1, typename D2>
  ConfigStatus configure_creep_rates(const Eigen::MatrixBase<D1>& rates, const Eigen::MatrixBase<D2>& gains) {
    creep_on_ = false;
    if constexpr (!kHasCreep) {
      if (rates.size() == 0 && gains.size() == 0) return ConfigStatus::Ok;
      return ConfigStatus::TooManyModes;
    } else {
      const ConfigStatus s = creep_.configure_rates(rates, gains);
      creep_on_ = s == ConfigStatus::Ok && creep_.active();
      reset();
      return s;
    }
  }

  //! One sample u [V] -> g [um] (a non-finite u: hold(), see the class comment).
  Scalar step(Scalar u) noexcept {
    if (!detail::finite(u)) return hold();
    return step_finite(u);
  }

  //! step() for a u the caller has already checked to be finite.
  Scalar step_finite(Scalar u) noexcept {
    switch (kind_) {
      case HysteresisKind::PI:
      case HysteresisKind::API:
        if constexpr (kHasPI) h_ = api_.step_finite(u);
        break;
      case HysteresisKind::Preisach:
        if constexpr (kHasPreisach) h_ = preisach_.step_finite(u);
        break;
      case HysteresisKind::Everett:
        if constexpr (kHasEverett) h_ = everett_.step_finite(u);
        break;
      case HysteresisKind::None:
        break;
    }
    return finish();
  }

  //! A sample without a (finite) input: h held, the creep modes advance on it.
  Scalar hold() noexcept { return finish(); }

  //! The creep modes at their fixed point on the current h (a long rest): g = h (1 + sum c_m).
  Scalar settle() noexcept {
    if constexpr (kHasCreep) {
      if (creep_on_) creep_.settle(h_);
    }
    return finish();
  }

  //! The initial state: plays at 0, relays demagnetised, creep modes at 0 (g = 0).
  void reset() noexcept {
    if constexpr (kHasPI) api_.reset();
    if constexpr (kHasPreisach) preisach_.reset();
    if constexpr (kHasEverett) everett_.reset();
    if constexpr (kHasCreep) creep_.reset();
    h_ = g_ = Scalar(0);
  }

  bool configured() const noexcept { return kind_ != HysteresisKind::None; }
  HysteresisKind kind() const noexcept { return kind_; }
  bool has_creep() const noexcept { return creep_on_; }
  Scalar output() const noexcept { return g_; }             //!< g[k] [um]
  Scalar hysteresis_output() const noexcept { return h_; }  //!< h[k] before the creep [um]
  const API& api() const noexcept { return api_; }
  const PreisachType& preisach() const noexcept { return preisach_; }
  const EverettType& everett() const noexcept { return everett_; }
  const CreepType& creep() const noexcept { return creep_; }

 private:
  Scalar finish() noexcept {
    if constexpr (kHasCreep) {
      g_ = creep_on_ ? creep_.step(h_) : h_;
    } else {
      g_ = h_;
    }
    return g_;
  }

  API api_{};
  PreisachType preisach_{};
  EverettType everett_{};
  CreepType creep_{};
  Scalar h_{0};  //!< hysteresis output h[k] [um]
  Scalar g_{0};  //!< output after the creep g[k] [um]
  HysteresisKind kind_{HysteresisKind::None};
  bool creep_on_{false};
};

//! The front end Gamma(U) of model-file version 2: four HysteresisOperator (transfers yy, yz, zy, zz,
//! each driven by U_j, see Transfer / input_of), g = 4 values [um]. A drop-in for HysteresisMatrix as
//! the FrontEnd of Observer and Plant; configure(t, thresholds, weights) is the classical PI as there.
//! A non-finite U_j holds the transfers it drives (their creep keeps running), the others step.
template <typename Scalar, int NH, int NP, int NC, int NE = NP>
class FrontEnd {
 public:
  using Operator = HysteresisOperator<Scalar, NH, NP, NC, NE>;
  using Vector4 = Eigen::Matrix<Scalar, 4, 1>;

  //! Transfer t (kYY..kZZ) as a classical PI (HysteresisMatrix::configure).
  template <typename D1, typename D2>
  ConfigStatus configure(int t, const Eigen::MatrixBase<D1>& thresholds, const Eigen::MatrixBase<D2>& weights) {
    return configure_pi(t, thresholds, weights);
  }
  template <typename D1, typename D2>
  ConfigStatus configure_pi(int t, const Eigen::MatrixBase<D1>& thresholds, const Eigen::MatrixBase<D2>& weights) {
    if (t < 0 || t > 3) return ConfigStatus::SizeMismatch;
    return done(op_[t].configure_pi(thresholds, weights));
  }
  template <typename D1, typename D2, typename D3>
  ConfigStatus configure_api(int t, const Eigen::MatrixBase<D1>& thresholds, const Eigen::MatrixBase<D2>& weights,
                             const Eigen::MatrixBase<D3>& poly) {
    if (t < 0 || t > 3) return ConfigStatus::SizeMismatch;
    return done(op_[t].configure_api(thresholds, weights, poly));
  }
  template <typename D1, typename D2>
  ConfigStatus configure_preisach(int t, const Eigen::MatrixBase<D1>& edges, const Eigen::MatrixBase<D2>& weights,
                                  double linear = 0.0) {
    if (t < 0 || t > 3) return ConfigStatus::SizeMismatch;
    return done(op_[t].configure_preisach(edges, weights, linear));
  }
  template <typename D1, typename D2>
  ConfigStatus configure_everett(int t, const Eigen::MatrixBase<D1>& edges, const Eigen::MatrixBase<D2>& weights,
                                 double linear = 0.0) {
    if (t < 0 || t > 3) return ConfigStatus::SizeMismatch;
    return done(op_[t].configure_everett(edges, weights, linear));
  }
  template <typename D1, typename D2>
  ConfigStatus configure_creep(int t, const Eigen::MatrixBase<D1>& time_constants, const Eigen::MatrixBase<D2>& gains,
                               double ts) {
    if (t < 0 || t > 3) return ConfigStatus::SizeMismatch;
    return done(op_[t].configure_creep(time_constants, gains, ts));
  }
  template <typename D1, typename D2>
  ConfigStatus configure_creep_rates(int t, const Eigen::MatrixBase<D1>& rates, const Eigen::MatrixBase<D2>& gains) {
    if (t < 0 || t > 3) return ConfigStatus::SizeMismatch;
    return done(op_[t].configure_creep_rates(rates, gains));
  }

  bool configured() const noexcept {
    return op_[0].configured() && op_[1].configured() && op_[2].configured() && op_[3].configured();
  }

  //! One sample: U = (Uy, Uz) [V] -> g [um]. Never throws, never allocates.
  const Vector4& step(Scalar uy, Scalar uz) noexcept {
    detail::step_transfers(
        g_, uy, uz, [this](int t, Scalar u) noexcept { return op_[t].step_finite(u); },
        [this](int t) noexcept { return op_[t].hold(); });
    return g_;
  }

  //! A sample with U held (the last finite U used): the hysteresis outputs held, creep advancing.
  const Vector4& hold() noexcept {
    for (int t = 0; t < 4; ++t) g_(t) = op_[t].hold();
    return g_;
  }

  //! The creep modes of every transfer at their fixed point on the held hysteresis outputs.
  const Vector4& settle() noexcept {
    for (int t = 0; t < 4; ++t) g_(t) = op_[t].settle();
    return g_;
  }

  void reset() noexcept {
    for (auto& o : op_) o.reset();
    g_.setZero();
  }

  const Vector4& output() const noexcept { return g_; }
  const Operator& operator[](int t) const noexcept { return op_[t]; }

 private:
  ConfigStatus done(ConfigStatus s) noexcept {
    g_.setZero();
    return s;
  }

  Operator op_[4];
  Vector4 g_{Vector4::Zero()};
};

}  // namespace piezo_uio
