// piezo_uio: the observer runtime with its matrices read in place from the exported constexpr arrays
// (flash on a microcontroller) instead of copied into the object (RAM), for the C API (piezo_uio_c.cpp).
//
// piezo_uio::Observer with OwnedMatrices holds its matrices (Ao ... Dp: (nw + 8) (nw + 6) - 12 scalars,
// 2.9 KB for the paper's float design), which does not fit a small firmware's 4 KB RAM budget together with
// the PI states and the stack. FlashObserver is the same piezo_uio::Observer (its step, its non-finite
// input policy: docs/ARCHITECTURE.md "Observer runtime") over another storage, FlashMatrices: the
// stacked (nw + 4) x (nw + 6) matrix [Ao Bo; Cf Df] built at compile time from the exported arrays
// (flash), column-major where Eigen vectorises (SIMD over rows: the host) and row-major otherwise (one
// dot product per row in a register: Cortex-M4F). In RAM stay only what changes (w, u, the outputs, the
// PI play states) and the front-end parameters (HysteresisMatrix, or the general front end of a model
// file version 2 header with its Preisach tables in flash). cpp/tests/test_c_api.cpp checks it against
// piezo_uio::Observer with OwnedMatrices step for step.
//
// SparseFlashObserver (when the parameter header defines PIEZO_UIO_PARAMS_HAS_SPARSE, i.e. carries the
// CSR kSp* of the stacked matrix, as `piezo-uio export-header` writes it) does the same step with the
// product over the nonzeros only (about 30 % of the entries for the paper's design): the structure is
// constexpr, so each row is unrolled at compile time into a fixed chain of multiply-adds with constant
// column indices and the values read in place (flash). Same state, same non-finite policy; the sums of
// a row are taken in column order (a different order than the dense product: rounding differs in the
// last bits). The C API (piezo_uio_c.cpp) uses it when available, unless PIEZO_UIO_DENSE_STEP is
// defined.
#pragma once

#include <cstddef>
#include <type_traits>
#include <utility>

#include <Eigen/Core>

#include <piezo_uio/exported_observer.hpp>

namespace piezo_uio {
namespace exported {

namespace flash_detail {

constexpr int kRows = kNw + 4;  //!< [w[k+1]; F_hat, delta_hat]
constexpr int kCols = kNw + 6;  //!< [w[k]; y, z, g]
#ifdef EIGEN_VECTORIZE
constexpr bool kColMajor = true;
#else
constexpr bool kColMajor = false;
#endif

struct Stacked {
  alignas(16) Scalar v[kRows * kCols];
};

//! [Ao Bo; Co(0:4) Do(0:4)] in the chosen storage order, evaluated by the compiler.
constexpr Stacked make_stacked() {
  Stacked m{};
  for (int i = 0; i < kRows; ++i) {
    for (int j = 0; j < kCols; ++j) {
      Scalar a = 0;
      if (i < kNw)
        a = j < kNw ? params::kAo[i * kNw + j] : params::kBo[i * 6 + (j - kNw)];
      else
        a = j < kNw ? params::kCo[(i - kNw) * kNw + j] : params::kDo[(i - kNw) * 6 + (j - kNw)];
      m.v[kColMajor ? j * kRows + i : i * kCols + j] = a;
    }
  }
  return m;
}

inline constexpr Stacked kStacked = make_stacked();

#if defined(PIEZO_UIO_PARAMS_HAS_SPARSE)
constexpr int kNnz = params::kSpNnz;
static_assert(params::kSpRows == kRows && params::kSpCols == kCols, "sparse structure: wrong shape");

//! The CSR of the header reproduces the stacked dense matrix exactly (checked by the compiler).
constexpr bool sparse_matches_dense() {
  if (params::kSpRowStart[0] != 0 || params::kSpRowStart[kRows] != kNnz || kNnz < 0) return false;
  for (int i = 0; i < kRows; ++i) {
    int k = params::kSpRowStart[i];
    const int end = params::kSpRowStart[i + 1];
    if (end < k) return false;
    for (int j = 0; j < kCols; ++j) {
      const Scalar d = kStacked.v[kColMajor ? j * kRows + i : i * kCols + j];
      if (k < end && params::kSpColIndex[k] == j) {
        if (!(params::kSpValue[k] == d) || d == Scalar(0)) return false;
        ++k;
      } else if (!(d == Scalar(0))) {
        return false;
      }
    }
    if (k != end) return false;
  }
  return true;
}
static_assert(sparse_matches_dense(), "kSp* (CSR) does not match kAo, kBo, kCo, kDo: export the header again");

//! Nonzeros of column j of S.
constexpr int column_nonzeros(int j) {
  int n = 0;
  for (int k = 0; k < kNnz; ++k) n += params::kSpColIndex[k] == j ? 1 : 0;
  return n;
}
//! Where Eigen vectorises (the host), columns with nonzeros in at least 3/4 of the rows are done as one
//! small dense column-major product (SIMD over rows); the other nonzeros, and all of them without SIMD
//! (Cortex-M4F), as unrolled scalar multiply-adds per row.
constexpr bool dense_column(int j) { return kColMajor && column_nonzeros(j) * 4 >= kRows * 3; }
constexpr int count_dense_columns() {
  int n = 0;
  for (int j = 0; j < kCols; ++j) n += dense_column(j) ? 1 : 0;
  return n;
}
constexpr int kNd = count_dense_columns();
constexpr int kNdPad = kNd > 0 ? kNd : 1;

struct DenseColumns {
  int index[kNdPad];                      //!< the columns of S taken dense
  alignas(64) Scalar v[kRows * kNdPad];   //!< those columns, column-major (zeros included)
};
constexpr DenseColumns make_dense_columns() {
  DenseColumns d{};
  int c = 0;
  for (int j = 0; j < kCols; ++j) {
    if (!dense_column(j)) continue;
    d.index[c] = j;
    for (int i = 0; i < kRows; ++i) d.v[c * kRows + i] = kStacked.v[kColMajor ? j * kRows + i : i * kCols + j];
    ++c;
  }
  return d;
}
inline constexpr DenseColumns kDenseColumns = make_dense_columns();

//! The nonzeros not in a dense column, by rows: positions in kSpValue / kSpColIndex.
struct Rest {
  int start[kRows + 1];
  int k[kNnz > 0 ? kNnz : 1];
};
constexpr Rest make_rest() {
  Rest r{};
  int n = 0;
  for (int i = 0; i < kRows; ++i) {
    r.start[i] = n;
    for (int k = params::kSpRowStart[i]; k < params::kSpRowStart[i + 1]; ++k)
      if (!dense_column(params::kSpColIndex[k])) r.k[n++] = k;
  }
  r.start[kRows] = n;
  return r;
}
inline constexpr Rest kRest = make_rest();

//! a * b + c, fused where the target has it in hardware (x86 FMA, ARM VFPv4), else separately.
inline Scalar madd(Scalar a, Scalar b, Scalar c) noexcept {
#if defined(__FMA__) || defined(__ARM_FEATURE_FMA)
  if constexpr (sizeof(Scalar) == sizeof(float)) return __builtin_fmaf(a, b, c);
  else return __builtin_fma(a, b, c);
#else
  return a * b + c;
#endif
}

//! s + (the rest of row R of S) x: its nonzeros in column order, unrolled (K = 0 .. count - 1).
template <int R, std::size_t... K>
inline Scalar row_dot(const Scalar* x, Scalar s, std::index_sequence<K...>) noexcept {
  constexpr int b = kRest.start[R];
  if constexpr (kNd == 0 && sizeof...(K) > 0) {  // no dense part: start from the first product
    s = params::kSpValue[kRest.k[b]] * x[params::kSpColIndex[kRest.k[b]]];
    ((K == 0 ? void() : void(s = madd(params::kSpValue[kRest.k[b + K]], x[params::kSpColIndex[kRest.k[b + K]]], s))),
     ...);
  } else {
    ((s = madd(params::kSpValue[kRest.k[b + K]], x[params::kSpColIndex[kRest.k[b + K]]], s)), ...);
  }
  return s;
}

template <std::size_t... R>
inline void sparse_product(const Scalar* x, Scalar* y, std::index_sequence<R...>) noexcept {
  if constexpr (kNd > 0) {
    Eigen::Matrix<Scalar, kNd, 1> xd;
    for (int c = 0; c < kNd; ++c) xd(c) = x[kDenseColumns.index[c]];
    Eigen::Map<Eigen::Matrix<Scalar, kRows, 1>>(y).noalias() =
        Eigen::Map<const Eigen::Matrix<Scalar, kRows, kNd>, Eigen::Aligned16>(kDenseColumns.v) * xd;
  } else {
    ((y[R] = Scalar(0)), ...);
  }
  ((y[R] = row_dot<static_cast<int>(R)>(
        x, y[R], std::make_index_sequence<static_cast<std::size_t>(kRest.start[R + 1] - kRest.start[R])>{})),
   ...);
}
#endif

}  // namespace flash_detail

#if defined(PIEZO_UIO_PARAMS_HAS_FRONT_END)
// ---- the general front end with its Preisach tables in flash ----------------------------------------
constexpr int kNpT = kNp > 0 ? kNp : 1;             //!< (storage of at least one cell)
constexpr int kTable = kNpT * (kNpT + 3) / 2;       //!< prefix-table entries of one transfer

//! Transfers u < end of the given kind: the slot of transfer `end` in that kind's tables, or (end = 4)
//! how many slots there are.
constexpr int transfers_of(HysteresisKind kind, int end = 4) {
  int n = 0;
  for (int u = 0; u < end; ++u) n += params::kFeKind[u] == static_cast<int>(kind) ? 1 : 0;
  return n;
}
//! Slot of transfer t in the tables of its kind (-1: t is of another kind).
constexpr int slot_of(HysteresisKind kind, int t) {
  return params::kFeKind[t] == static_cast<int>(kind) ? transfers_of(kind, t) : -1;
}
//! Cells of a transfer, clamped to 0..nmax (the tables of a refused count stay empty).
constexpr int clamped_cells(int n, int nmax) { return n < 1 ? 0 : (n > nmax ? nmax : n); }

constexpr int kPreisachTransfers = transfers_of(HysteresisKind::Preisach);
constexpr int kSlots = kPreisachTransfers > 0 ? kPreisachTransfers : 1;
constexpr int preisach_slot(int t) { return slot_of(HysteresisKind::Preisach, t); }

constexpr bool finite_value(Scalar x) { return x == x && x - x == Scalar(0); }

//! A cell grid of n cells in 1..nmax: edges e[0..n] finite and strictly increasing, n (n + 1) / 2
//! finite weights w.
constexpr bool cell_grid_valid(int n, int nmax, const Scalar* e, const Scalar* w) {
  if (n < 1 || n > nmax) return false;
  for (int i = 0; i <= n; ++i)
    if (!finite_value(e[i]) || (i > 0 && !(e[i] > e[i - 1]))) return false;
  for (int i = 0; i < n * (n + 1) / 2; ++i)
    if (!finite_value(w[i])) return false;
  return true;
}

//! The exported Preisach parameters are valid (checked by the compiler: the arrays of edges and weights
//! are then only read at compile time and not linked into the firmware): cell counts in 1..kNp, edges
//! finite and strictly increasing, weights finite.
constexpr bool preisach_params_valid() {
  for (int t = 0; t < 4; ++t)
    if (preisach_slot(t) >= 0 &&
        !cell_grid_valid(params::kPreisachCells[t], kNp, params::kPreisachEdges + t * (kNp + 1),
                         params::kPreisachWeights + t * (kNp * (kNp + 1) / 2)))
      return false;
  return true;
}
static_assert(preisach_params_valid(),
              "exported Preisach parameters: cells in 1..kNp, finite strictly increasing edges, finite weights");

//! Centres, initial counters and prefix tables of the exported Preisach transfers (one slot each),
//! computed by the compiler with Preisach::configure's detail::preisach_tables (in Scalar): they live in
//! flash, so a Preisach transfer needs only its counters in RAM (the core's Preisach keeps its table in
//! the object).
struct PreisachTables {
  Scalar c[kSlots][kNpT];
  int k0[kSlots][kNpT];
  Scalar q[kSlots][kTable];
};
constexpr PreisachTables make_preisach_tables() {
  PreisachTables tb{};
  for (int t = 0; t < 4; ++t) {
    const int sl = preisach_slot(t);
    if (sl < 0) continue;
    const int n = clamped_cells(params::kPreisachCells[t], kNp);
    const Scalar* e = params::kPreisachEdges + t * (kNp + 1);
    const Scalar* w = params::kPreisachWeights + t * (kNp * (kNp + 1) / 2);
    detail::preisach_tables<Scalar, Scalar>(e, w, n, tb.c[sl], tb.k0[sl], tb.q[sl]);
  }
  return tb;
}
inline constexpr PreisachTables kPreisach = make_preisach_tables();

// ---- everett transfers: the Everett-function tables in flash, only the turning points in RAM ----------
#if defined(PIEZO_UIO_PARAMS_HAS_EVERETT)
constexpr int kNeT = kNe > 0 ? kNe : 1;
constexpr int kEverettTransfers = transfers_of(HysteresisKind::Everett);
constexpr int kEvSlots = kEverettTransfers > 0 ? kEverettTransfers : 1;
constexpr int everett_slot(int t) { return slot_of(HysteresisKind::Everett, t); }
constexpr bool everett_params_valid() {
  for (int t = 0; t < 4; ++t)
    if (everett_slot(t) >= 0 &&
        (!cell_grid_valid(params::kEverettCells[t], kNe, params::kEverettEdges + t * (kNe + 1),
                          params::kEverettWeights + t * (kNe * (kNe + 1) / 2)) ||
         !finite_value(params::kEverettLinear[t])))
      return false;
  return true;
}
static_assert(everett_params_valid(),
              "exported everett parameters: cells in 1..kNe, finite strictly increasing edges, finite weights");

//! Edges, widths, the off-diagonal prefix table C(p, q), the diagonal prefix sums and masses of the
//! exported everett transfers (one slot each), computed by the compiler with
//! EverettPreisach::configure's detail::everett_tables (in Scalar): flash, not RAM.
struct EverettFlashTables {
  Scalar e[kEvSlots][kNeT + 1];
  Scalar h[kEvSlots][kNeT];
  Scalar c[kEvSlots][(kNeT + 1) * (kNeT + 4) / 2];
  Scalar d[kEvSlots][kNeT + 1];
  Scalar md[kEvSlots][kNeT];
};
constexpr EverettFlashTables make_everett_tables() {
  EverettFlashTables tb{};
  for (int t = 0; t < 4; ++t) {
    const int sl = everett_slot(t);
    if (sl < 0) continue;
    const int n = clamped_cells(params::kEverettCells[t], kNe);
    const Scalar* e = params::kEverettEdges + t * (kNe + 1);
    const Scalar* w = params::kEverettWeights + t * (kNe * (kNe + 1) / 2);
    for (int i = 0; i <= n; ++i) tb.e[sl][i] = e[i];
    detail::everett_tables<Scalar>(e, w, n, tb.h[sl], tb.c[sl], tb.d[sl], tb.md[sl]);
  }
  return tb;
}
inline constexpr EverettFlashTables kEverett = make_everett_tables();
#else
constexpr int kNeT = 1;
constexpr int kEvSlots = 1;
constexpr int everett_slot(int) { return -1; }
#endif

//! The front end of a model file version 2 header (docs/hysteresis.md), as piezo_uio::FrontEnd (same
//! arithmetic, same non-finite policy: FrontEnd<Scalar, kNh, kNp, kNc> configured by
//! configure_exported_front_end is its reference in cpp/tests/test_c_api.cpp) with the Preisach tables
//! read in place from flash. RAM per transfer: the PI plays and parameters (kNh), the Preisach counters
//! (kNp ints), the everett turning points and partial sums (2 (kNe + 34) scalars; its Everett-function
//! tables are in flash), the creep states (kNc).
template <int NH, int NP, int NC, int NE = 0>
class BasicFlashFrontEnd {
 public:
  using Vector4 = Eigen::Matrix<Scalar, 4, 1>;

  ConfigStatus configure() noexcept {
    configured_ = false;
    using Map = Eigen::Map<const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>>;
    for (int t = 0; t < 4; ++t) {
      Transfer& x = tr_[t];
      x.kind = params::kFeKind[t];
      ConfigStatus s = ConfigStatus::Ok;
      if (x.kind == static_cast<int>(HysteresisKind::Preisach)) {
        // (edges and weights validated at compile time: preisach_params_valid)
        if constexpr (NP == 0) return ConfigStatus::TooManyCells;
        x.cells = params::kPreisachCells[t];
        x.slot = preisach_slot(t);
      } else if (x.kind == static_cast<int>(HysteresisKind::Everett)) {
        // (edges and weights validated at compile time: everett_params_valid)
        if constexpr (NE == 0) {
          return ConfigStatus::TooManyCells;
        } else {
#if defined(PIEZO_UIO_PARAMS_HAS_EVERETT)
          x.cells = params::kEverettCells[t];
#endif
          x.slot = everett_slot(t);
        }
      } else if (x.kind == static_cast<int>(HysteresisKind::PI) || x.kind == static_cast<int>(HysteresisKind::API)) {
        if constexpr (NH == 0) {
          return ConfigStatus::TooManyHysterons;
        } else {
          const int n = params::kPiCount[t];
          const int np = x.kind == static_cast<int>(HysteresisKind::API) ? params::kPolyCount[t] : 0;
          if (n < 1 || n > NH || np < 0 || np > 3) return ConfigStatus::SizeMismatch;
          s = x.api.configure(Map(params::kPiThresholds + t * NH, n), Map(params::kPiWeights + t * NH, n),
                              Map(params::kPoly + t * 3, np));
        }
      } else {
        return ConfigStatus::SizeMismatch;
      }
      if (s != ConfigStatus::Ok) return s;
      const int m = params::kCreepCount[t];
      if (m < 0 || m > NC) return ConfigStatus::TooManyModes;
      x.creep_on = false;
      if constexpr (NC > 0) {
        if (m > 0) {
          s = x.creep.configure_rates(Map(params::kCreepRate + t * NC, m), Map(params::kCreepGain + t * NC, m));
          if (s != ConfigStatus::Ok) return s;
          x.creep_on = true;
        }
      }
    }
    reset();
    configured_ = true;
    return ConfigStatus::Ok;
  }

  bool configured() const noexcept { return configured_; }

  //! One sample: U = (Uy, Uz) [V] -> g [um]; a non-finite U_j holds its transfers (creep runs on).
  const Vector4& step(Scalar uy, Scalar uz) noexcept {
    detail::step_transfers(
        g_, uy, uz, [this](int t, Scalar u) noexcept { return step_finite(t, u); },
        [this](int t) noexcept { return finish(t); });
    return g_;
  }
  const Vector4& hold() noexcept {
    for (int t = 0; t < 4; ++t) g_(t) = finish(t);
    return g_;
  }
  //! The creep modes at their fixed point on the held hysteresis outputs (a long rest).
  const Vector4& settle() noexcept {
    for (int t = 0; t < 4; ++t) {
      if constexpr (NC > 0) {
        if (tr_[t].creep_on) tr_[t].creep.settle(tr_[t].h);
      }
      g_(t) = finish(t);
    }
    return g_;
  }
  void reset() noexcept {
    for (int t = 0; t < 4; ++t) {
      Transfer& x = tr_[t];
      if constexpr (NH > 0) x.api.reset();
      if constexpr (NC > 0) x.creep.reset();
      if (x.kind != static_cast<int>(HysteresisKind::Everett))
        for (int i = 0; i < kNpT; ++i) x.k[i] = x.slot >= 0 ? kPreisach.k0[x.slot][i] : 0;
      if constexpr (NE > 0) {
        if (x.kind == static_cast<int>(HysteresisKind::Everett) && x.slot >= 0) {
          const detail::EverettTables<Scalar> tb = everett_tables(x.slot, x.cells);
          EverettState& ev = ev_[x.slot];
          detail::EverettMemory<Scalar> mem{ev.m, ev.cs, 0, x.cells + kEverettExtra, Scalar(0)};
          ev.F0 = detail::everett_demagnetise(tb, mem);
          ev.n = mem.n;
          ev.F = mem.F;
        }
      }
      x.h = Scalar(0);
    }
    g_.setZero();
  }
  const Vector4& output() const noexcept { return g_; }

 private:
  //! The turning-point memory of an everett transfer (RAM): points m_k [V], partial sums C_k [um].
  struct EverettState {
    Scalar m[(NE > 0 ? NE : 1) + kEverettExtra] = {};
    Scalar cs[(NE > 0 ? NE : 1) + kEverettExtra] = {};
    int n{0};
    Scalar F{0}, F0{0};
  };
  struct Transfer {
    std::conditional_t<(NH > 0), AsymmetricPI<Scalar, (NH > 0 ? NH : 1)>, detail::Absent> api{};
    std::conditional_t<(NC > 0), Creep<Scalar, (NC > 0 ? NC : 1)>, detail::Absent> creep{};
    int k[kNpT] = {};  //!< Preisach row counters
    Scalar h{0};       //!< hysteresis output before the creep [um]
    int kind{0};
    int cells{0};
    int slot{-1};  //!< slot in kPreisach (kEverett for an everett transfer)
    bool creep_on{false};
  };

  Scalar step_finite(int t, Scalar u) noexcept {
    Transfer& x = tr_[t];
    if (x.kind == static_cast<int>(HysteresisKind::Preisach)) {
      if constexpr (NP > 0)
        x.h = detail::preisach_update(kPreisach.c[x.slot], kPreisach.q[x.slot], x.k, x.cells, u) +
              params::kPreisachLinear[t] * u;
    } else if (x.kind == static_cast<int>(HysteresisKind::Everett)) {
      if constexpr (NE > 0) {
        // as EverettPreisach::step_finite
        const detail::EverettTables<Scalar> tb = everett_tables(x.slot, x.cells);
        EverettState& ev = ev_[x.slot];
        detail::EverettMemory<Scalar> mem{ev.m, ev.cs, ev.n, x.cells + kEverettExtra, ev.F};
        detail::everett_update(tb, mem, detail::everett_clip(tb, u));
        ev.n = mem.n;
        ev.F = mem.F;
#if defined(PIEZO_UIO_PARAMS_HAS_EVERETT)
        x.h = (ev.F - ev.F0) + params::kEverettLinear[t] * u;
#endif
      }
    } else {
      if constexpr (NH > 0) x.h = x.api.step_finite(u);
    }
    return finish(t);
  }
  static detail::EverettTables<Scalar> everett_tables(int slot, int cells) noexcept {
#if defined(PIEZO_UIO_PARAMS_HAS_EVERETT)
    return {kEverett.e[slot], kEverett.h[slot], kEverett.c[slot], kEverett.d[slot], kEverett.md[slot], cells};
#else
    (void)slot;
    return {nullptr, nullptr, nullptr, nullptr, nullptr, cells};
#endif
  }
  Scalar finish(int t) noexcept {
    Transfer& x = tr_[t];
    if constexpr (NC > 0) {
      if (x.creep_on) return x.creep.step(x.h);
    }
    return x.h;
  }

  Transfer tr_[4];
  //! the turning-point memories of the everett transfers (one per slot; none when NE = 0)
  std::conditional_t<(NE > 0), EverettState, detail::Absent> ev_[NE > 0 ? kEvSlots : 1]{};
  Vector4 g_{Vector4::Zero()};
  bool configured_{false};
};

//! configure_exported_front_end (exported_observer.hpp) for the flash front end: from its own tables.
template <int NH, int NP, int NC, int NE>
ConfigStatus configure_exported_front_end(BasicFlashFrontEnd<NH, NP, NC, NE>& fe) noexcept {
  return fe.configure();
}

//! The front end of the exported header (sizes kNh, kNp, kNc, kNe; a template so that the kinds of size
//! 0 are discarded by if constexpr).
using FlashFrontEnd = BasicFlashFrontEnd<kNh, kNp, kNc, kNe>;
#endif

//! The exported design as an Observer storage (observer.hpp, OwnedMatrices has the interface): the
//! stacked matrix, Cp and Dp read in place from the constexpr arrays (flash), nothing in RAM. Dense =
//! true: the stacked product over all entries (Eigen); false: over the header's nonzeros only.
template <bool Dense>
class FlashMatrices {
 public:
  static constexpr int kRows = flash_detail::kRows;
  static constexpr int kCols = flash_detail::kCols;

  //! Check the exported values (design time): Ok, or NonFinite.
  static ConfigStatus configure() noexcept {
    return values_finite() && detail::all_finite(cp()) && detail::all_finite(dp()) ? ConfigStatus::Ok
                                                                                     : ConfigStatus::NonFinite;
  }
  static constexpr Eigen::Index padded_size() noexcept { return kNw; }
  static constexpr Eigen::Index internal_size() noexcept { return kNw; }
  static constexpr Eigen::Index model_order() noexcept { return 0; }
  static RowMajorMap<2, kNw> cp() noexcept { return RowMajorMap<2, kNw>(params::kCp); }
  static RowMajorMap<2, 4> dp() noexcept { return RowMajorMap<2, 4>(params::kDp); }

  //! res = S wu = [w[k+1]; out[k]].
  template <typename DX, typename DY>
  static void product(const Eigen::MatrixBase<DX>& wu, Eigen::MatrixBase<DY>& res) noexcept {
#if defined(PIEZO_UIO_PARAMS_HAS_SPARSE)
    if constexpr (!Dense) {
      flash_detail::sparse_product(wu.derived().data(), res.derived().data(),
                                   std::make_index_sequence<flash_detail::kRows>{});
      return;
    }
#endif
    res.derived().noalias() = stacked() * wu;
  }

 private:
  using Stacked = Eigen::Matrix<Scalar, kRows, kCols, flash_detail::kColMajor ? Eigen::ColMajor : Eigen::RowMajor>;
  static Eigen::Map<const Stacked> stacked() noexcept { return Eigen::Map<const Stacked>(flash_detail::kStacked.v); }
  static bool values_finite() noexcept {
#if defined(PIEZO_UIO_PARAMS_HAS_SPARSE)
    if constexpr (!Dense)
      return detail::all_finite(Eigen::Map<const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>>(params::kSpValue, flash_detail::kNnz));
#endif
    return detail::all_finite(stacked());
  }
};

//! The front end of the flash observer: the classical PI matrix, or the general front end of a model
//! file version 2 header (with the Preisach tables in flash).
#if defined(PIEZO_UIO_PARAMS_HAS_FRONT_END)
using FlashHysteresis = FlashFrontEnd;
#else
using FlashHysteresis = ExportedFrontEnd;
#endif

//! configure_exported (exported_observer.hpp) on a flash storage: its values checked, nothing copied.
template <typename FE, bool Dense>
ConfigStatus configure_exported_matrices(Observer<Scalar, kNw, 0, kNh, FE, FlashMatrices<Dense>>& obs) noexcept {
  return obs.configure();
}

//! piezo_uio::Observer over the exported design in flash: in RAM only what changes (w, u, the outputs,
//! the front end's states) and the front-end parameters. Configured by configure_exported().
template <bool Dense>
using BasicFlashObserver = Observer<Scalar, kNw, 0, kNh, FlashHysteresis, FlashMatrices<Dense>>;

//! The dense step (all (nw + 4) x (nw + 6) entries; SIMD over rows on the host).
using FlashObserver = BasicFlashObserver<true>;
#if defined(PIEZO_UIO_PARAMS_HAS_SPARSE)
//! The sparse step (the nonzeros of the header's CSR only).
using SparseFlashObserver = BasicFlashObserver<false>;
#endif

}  // namespace exported
}  // namespace piezo_uio
