// piezo_uio: the observer of one exported parameter header (piezo-uio export-header), whatever its
// front end: the classical PI of the paper's model, or a model file version 2 front end (pi / api /
// preisach / everett per transfer, each with or without creep).
//
//   #include <piezo_uio/exported_observer.hpp>   // includes "observer_params.hpp" (the include path)
//   piezo_uio::ExportedObserver<> obs;           // fixed sizes from the header, no heap
//   if (obs.configure() != piezo_uio::ConfigStatus::Ok) fail();
//   every Ts (piezo_uio_params::kTs): obs.step(Uy, Uz, y, z); obs.force();   // V, V, um, um -> mN
//
// The header is chosen at compile time: -DPIEZO_UIO_PARAMS_HEADER='"my_params.hpp"' (default
// "observer_params.hpp", found on the include path). It defines namespace piezo_uio_params (see
// python/piezo_uio/export/header.py): Scalar, kNw, kNx, kNh, row-major kAo, kBo, kCo, kDo, kCp, kDp and the PI
// parameters kPiCount, kPiThresholds, kPiWeights; with PIEZO_UIO_PARAMS_HAS_FRONT_END (a model file
// version 2 front end: api / preisach / everett / creep) also kFeKind, kNp, kNc, kPoly*, kPreisach*,
// kCreep* (and with PIEZO_UIO_PARAMS_HAS_EVERETT kNe, kEverett*), and the front end is
// piezo_uio::FrontEnd<Scalar, kNh, kNp, kNc, kNe> instead of the classical PI matrix. One header per
// translation unit (the C API, piezo_uio_c.cpp, is built on this file through flash_observer.hpp).
#pragma once

#include <piezo_uio/piezo_uio.hpp>

#ifndef PIEZO_UIO_PARAMS_HEADER
#define PIEZO_UIO_PARAMS_HEADER "observer_params.hpp"
#endif
#include PIEZO_UIO_PARAMS_HEADER

namespace piezo_uio {
namespace exported {

namespace params = ::piezo_uio_params;
using Scalar = params::Scalar;
constexpr int kNw = params::kNw;
constexpr int kNx = params::kNx;
constexpr int kNh = params::kNh;
static_assert(params::kNu == 6, "the runtime input is [y, z, g_yy, g_yz, g_zy, g_zz]");

#if defined(PIEZO_UIO_PARAMS_HAS_FRONT_END)
constexpr int kNp = params::kNp;
constexpr int kNc = params::kNc;
#if defined(PIEZO_UIO_PARAMS_HAS_EVERETT)
constexpr int kNe = params::kNe;
#else
constexpr int kNe = 0;  //!< (a header without everett transfers: no storage for the kind)
#endif
static_assert(kNw > 0 && kNx >= 0 && kNh >= 0 && kNp >= 0 && kNc >= 0 && kNc <= 4 && kNe >= 0, "exported sizes");
//! The general front end, with storage only for the kinds the header uses (a size 0 has none).
using ExportedFrontEnd = FrontEnd<Scalar, kNh, kNp, kNc, kNe>;
#else
static_assert(kNw > 0 && kNx >= 0 && kNh > 0, "exported sizes must be positive");
//! The classical PI matrix of the paper's model.
using ExportedFrontEnd = HysteresisMatrix<Scalar, kNh>;
#endif

//! The runtime sized exactly for the exported design. WithState = false drops the x_hat rows of Co and
//! Do (NX = 0): what the C API uses (it returns the force only), saving (nx x (nw + 6)) scalars of RAM.
template <bool WithState>
using BasicObserver = Observer<Scalar, kNw, WithState ? kNx : 0, kNh, ExportedFrontEnd>;

//! Configure a front end (ExportedFrontEnd) from the exported parameters (design time, no heap: maps
//! over the constexpr arrays). Returns the first status that is not Ok.
template <typename FE>
ConfigStatus configure_exported_front_end(FE& fe) noexcept {
  using Vec = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  using Map = Eigen::Map<const Vec>;
  for (int t = 0; t < 4; ++t) {
    ConfigStatus s = ConfigStatus::Ok;
#if defined(PIEZO_UIO_PARAMS_HAS_FRONT_END)
    const int kind = params::kFeKind[t];
    if (kind == static_cast<int>(HysteresisKind::Preisach)) {
      const int n = params::kPreisachCells[t];
      if (n < 1 || n > kNp) return ConfigStatus::SizeMismatch;
      s = fe.configure_preisach(t, Map(params::kPreisachEdges + t * (kNp + 1), n + 1),
                                Map(params::kPreisachWeights + t * (kNp * (kNp + 1) / 2), n * (n + 1) / 2),
                                params::kPreisachLinear[t]);
#if defined(PIEZO_UIO_PARAMS_HAS_EVERETT)
    } else if (kind == static_cast<int>(HysteresisKind::Everett)) {
      const int n = params::kEverettCells[t];
      if (n < 1 || n > kNe) return ConfigStatus::SizeMismatch;
      s = fe.configure_everett(t, Map(params::kEverettEdges + t * (kNe + 1), n + 1),
                               Map(params::kEverettWeights + t * (kNe * (kNe + 1) / 2), n * (n + 1) / 2),
                               params::kEverettLinear[t]);
#endif
    } else if (kind == static_cast<int>(HysteresisKind::PI) || kind == static_cast<int>(HysteresisKind::API)) {
      const int n = params::kPiCount[t];
      const int np = kind == static_cast<int>(HysteresisKind::API) ? params::kPolyCount[t] : 0;
      if (n < 1 || n > kNh || np < 0 || np > 3) return ConfigStatus::SizeMismatch;
      s = fe.configure_api(t, Map(params::kPiThresholds + t * kNh, n), Map(params::kPiWeights + t * kNh, n),
                           Map(params::kPoly + t * 3, np));
    } else {
      return ConfigStatus::SizeMismatch;
    }
    if (s != ConfigStatus::Ok) return s;
    const int m = params::kCreepCount[t];
    if (m < 0 || m > kNc) return ConfigStatus::TooManyModes;
    if (m > 0) {
      s = fe.configure_creep_rates(t, Map(params::kCreepRate + t * kNc, m), Map(params::kCreepGain + t * kNc, m));
    }
#else
    const int n = params::kPiCount[t];
    if (n < 1 || n > kNh) return ConfigStatus::SizeMismatch;
    s = fe.configure(t, Map(params::kPiThresholds + t * kNh, n), Map(params::kPiWeights + t * kNh, n));
#endif
    if (s != ConfigStatus::Ok) return s;
  }
  fe.reset();
  return ConfigStatus::Ok;
}

template <int R, int C>
using RowMajorMap = Eigen::Map<const Eigen::Matrix<Scalar, R, C, (C == 1 ? Eigen::ColMajor : Eigen::RowMajor)>>;

//! Configure the matrices of `obs` (an Observer owning them) from the exported arrays (design time; no
//! heap: fixed sizes and maps over the constexpr arrays). flash_observer.hpp overloads it for the
//! storage that reads them in place.
template <typename Obs>
ConfigStatus configure_exported_matrices(Obs& obs) noexcept {
  constexpr int kNout = 4 + kNx;
  const RowMajorMap<kNw, kNw> ao(params::kAo);
  const RowMajorMap<kNw, 6> bo(params::kBo);
  const RowMajorMap<kNout, kNw> co(params::kCo);
  const RowMajorMap<kNout, 6> d_o(params::kDo);
  const RowMajorMap<2, kNw> cp(params::kCp);
  const RowMajorMap<2, 4> dp(params::kDp);
  constexpr int kRows = Obs::StateVector::RowsAtCompileTime == 0 ? 4 : kNout;
  return obs.configure(ao, bo, co.template topRows<kRows>(), d_o.template topRows<kRows>(), cp, dp);
}

//! Configure `obs` (its matrices and its front end) from the exported parameters and reset it (design
//! time, no heap). Returns the first status that is not Ok.
template <typename Obs>
ConfigStatus configure_exported(Obs& obs) noexcept {
  ConfigStatus s = configure_exported_matrices(obs);
  if (s != ConfigStatus::Ok) return s;
  s = configure_exported_front_end(obs.hysteresis());
  if (s != ConfigStatus::Ok) return s;
  obs.reset();
  return ConfigStatus::Ok;
}

}  // namespace exported

//! The observer of the exported header (piezo_uio::Observer with its matrices in the object, its front
//! end the header's), configured from the header by configure(): the C++ path for every model.
//!   w[k+1] = Ao w[k] + Bo u[k],  [F_hat; delta_hat; x_hat] = Co w[k] + Do u[k],  u = [y, z, Gamma(U)]
//! WithState = true keeps the x_hat rows (state()); false (the default) the force and displacement only,
//! (nx x (nw + 6)) scalars less. step(Uy, Uz, y, z) [V, V, um, um] is noexcept, allocates nothing and
//! returns a StepStatus; force() [mN], displacement() [um]; reset() back to the initial state.
template <bool WithState = false>
class ExportedObserver : public exported::BasicObserver<WithState> {
 public:
  using Base = exported::BasicObserver<WithState>;
  using Scalar = exported::Scalar;
  static constexpr double kSampleTime = exported::params::kTs;  //!< Ts of the design [s]

  //! Configure from the exported parameters and reset (design time, no heap): Ok or the first refusal.
  ConfigStatus configure() noexcept { return exported::configure_exported(static_cast<Base&>(*this)); }
};

}  // namespace piezo_uio
