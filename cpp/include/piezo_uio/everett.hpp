// piezo_uio: the continuous Preisach hysteresis operator ("everett", docs/hysteresis.md): a density
// uniform on each cell of the Preisach triangle, evaluated exactly through its Everett function, with a
// turning-point memory of fixed capacity.
#pragma once

#include <Eigen/Core>

#include <algorithm>

#include "detail/common.hpp"

namespace piezo_uio {

//! Turning points the memory holds beyond the N + 1 of the initial staircase (M = N + kEverettExtra).
inline constexpr int kEverettExtra = 34;

namespace detail {

//! The tables of one Everett operator (pointers; in the core's storage or in flash, see
//! flash_observer.hpp). n cells, edges e[0..n], widths h[0..n-1], the off-diagonal prefix table
//! c (row p = 0..n at p (p + 3) / 2, entries q = 0..p + 1: C(p, q) = sum_{q <= j < i < p} mu_ij), the
//! diagonal prefix sums d[0..n] (d[p] = sum_{i < p} mu_ii) and the diagonal masses md[0..n-1] = mu_ii.
template <typename Scalar>
struct EverettTables {
  const Scalar* e;
  const Scalar* h;
  const Scalar* c;
  const Scalar* d;
  const Scalar* md;
  int n;
};

//! Cell of x in [e_0, e_N] (the largest P <= N - 1 with e_P <= x; binary search, ceil(log2 N) steps)
//! and x's position f = (x - e_P) / h_P in [0, 1] in it.
template <typename Scalar>
inline int everett_cell(const EverettTables<Scalar>& t, Scalar x, Scalar& f) noexcept {
  int lo = 0, hi = t.n - 1;
  while (lo < hi) {
    const int mid = (lo + hi + 1) >> 1;
    if (t.e[mid] <= x) lo = mid; else hi = mid - 1;
  }
  const Scalar r = (x - t.e[lo]) / t.h[lo];
  f = r < Scalar(0) ? Scalar(0) : (r > Scalar(1) ? Scalar(1) : r);
  return lo;
}

//! Everett function E(a, b) for e_0 <= b <= a <= e_N: the mass of {b <= beta <= alpha <= a}.
//! The off-diagonal part sum_{i > j} mu_ij s_i(a) r_j(b) is exactly the bilinear interpolation of
//! C(p, q) at the fractional cell indices (P + f_a, Q + f_b) of a and b; the diagonal part is the full
//! cells strictly between Q and P (prefix sums) plus the two partial triangles (docs/hysteresis.md).
template <typename Scalar>
inline Scalar everett_E(const EverettTables<Scalar>& t, Scalar a, Scalar b) noexcept {
  Scalar fa, fb;
  const int P = everett_cell(t, a, fa);
  const int Q = everett_cell(t, b, fb);
  const Scalar* r0 = t.c + P * (P + 3) / 2;        // row P
  const Scalar* r1 = t.c + (P + 1) * (P + 4) / 2;  // row P + 1
  const Scalar ga = Scalar(1) - fa, gb = Scalar(1) - fb;
  const Scalar off = ga * (gb * r0[Q] + fb * r0[Q + 1]) + fa * (gb * r1[Q] + fb * r1[Q + 1]);
  Scalar diag;
  if (P > Q) {
    diag = (t.d[P] - t.d[Q + 1]) + t.md[P] * fa * fa + t.md[Q] * gb * gb;
  } else {
    const Scalar w = fa > fb ? fa - fb : Scalar(0);
    diag = t.md[P] * w * w;
  }
  return off + diag;
}

//! The turning-point memory of one Everett operator (docs/hysteresis.md, "Memory"): points m[0..n],
//! partial sums cs[k] = C_k of the frozen points k < n, capacity cap = N + 34, F the state output.
template <typename Scalar>
struct EverettMemory {
  Scalar* m;
  Scalar* cs;
  int n;
  int cap;
  Scalar F;
};

//! One update of the memory on the clipped input x (rules 1-4 of docs/hysteresis.md); returns F.
//! Time: O(log N) (two cell searches) plus one comparison per wiped pair.
template <typename Scalar>
inline Scalar everett_update(const EverettTables<Scalar>& t, EverettMemory<Scalar>& s, Scalar x) noexcept {
  int n = s.n;
  if (x == s.m[n]) return s.F;  // 1. nothing changes
  bool rising = (n & 1) != 0;
  if (rising ? x < s.m[n] : x > s.m[n]) {  // 2. reversal (n = 0: falling, every x > e_0 is one)
    s.cs[n] = s.F;                          // m_n frozen: C_n = C_{n-1} + T_n, the current F
    if (n + 2 > s.cap) n -= 2;              // full: forget the innermost loop m_{n-1}, m_n
    ++n;
    s.m[n] = x;
    rising = !rising;
  } else {
    s.m[n] = x;  // 3. same direction: the moving end moves
  }
  // 4. wiping-out (also right after a reversal: a step may jump past older turning points)
  while (n >= 3 && (rising ? x >= s.m[n - 2] : x <= s.m[n - 2])) {
    n -= 2;
    s.m[n] = x;
  }
  s.n = n;
  if (n == 0) {
    s.F = Scalar(0);
  } else {
    s.F = rising ? s.cs[n - 1] + everett_E(t, s.m[n], s.m[n - 1]) : s.cs[n - 1] - everett_E(t, s.m[n - 1], s.m[n]);
  }
  return s.F;
}

//! x = min(max(u, e_0), e_N).
template <typename Scalar>
inline Scalar everett_clip(const EverettTables<Scalar>& t, Scalar u) noexcept {
  return u < t.e[0] ? t.e[0] : (u > t.e[t.n] ? t.e[t.n] : u);
}

//! The demagnetised initial state (docs/hysteresis.md): from negative saturation (m_0 = e_0, F = 0) the
//! inputs e_N, e_1, e_{N-1}, e_2, .. while a maximum is > 0 and a minimum is < 0, then the input 0
//! (clipped). Leaves the memory in that state and returns F_0. O(N log N).
template <typename Scalar>
inline Scalar everett_demagnetise(const EverettTables<Scalar>& t, EverettMemory<Scalar>& s) noexcept {
  s.n = 0;
  s.m[0] = t.e[0];
  s.F = Scalar(0);
  for (int k = 0; t.n - k >= 0 && k + 1 <= t.n; ++k) {
    const Scalar hi = t.e[t.n - k];
    if (!(hi > Scalar(0))) break;
    everett_update(t, s, hi);
    const Scalar lo = t.e[k + 1];
    if (!(lo < Scalar(0))) break;
    everett_update(t, s, lo);
  }
  return everett_update(t, s, everett_clip(t, Scalar(0)));
}

//! Fill the tables of n cells from edges e (n + 1) and weights mu (flat, i = 0..n-1, j = 0..i): widths
//! h, off-diagonal prefix table c ((n + 1) (n + 4) / 2), diagonal prefix sums d (n + 1), diagonal masses
//! md (n). Sums in Acc (the wider precision), stored in Scalar. constexpr: also run by the compiler for
//! the tables in flash.
template <typename Acc, typename Scalar, typename E, typename W>
constexpr void everett_tables(const E& e, const W& mu, int n, Scalar* h, Scalar* c, Scalar* d, Scalar* md) {
  for (int i = 0; i < n; ++i) {
    h[i] = static_cast<Scalar>(static_cast<Acc>(e[i + 1]) - static_cast<Acc>(e[i]));
    md[i] = static_cast<Scalar>(mu[i * (i + 1) / 2 + i]);
  }
  Acc dd(0);
  d[0] = Scalar(0);
  for (int i = 0; i < n; ++i) {
    dd += static_cast<Acc>(mu[i * (i + 1) / 2 + i]);
    d[i + 1] = static_cast<Scalar>(dd);
  }
  // column q: C(p, q) = C(p - 1, q) + sum_{j = q..p-2} mu_{p-1, j} (row i = p - 1, off-diagonal j < i),
  // accumulated down the column in Acc; O(n^3) additions (32 cells: ~6000), also for the compiler.
  for (int q = 0; q <= n + 1; ++q) {
    Acc acc(0);
    for (int p = 0; p <= n; ++p) {
      if (q <= p + 1) c[p * (p + 3) / 2 + q] = static_cast<Scalar>(acc);
      if (p < n)  // (row p = n does not exist)
        for (int j = q; j < p; ++j) acc += static_cast<Acc>(mu[p * (p + 1) / 2 + j]);
    }
  }
}

}  // namespace detail

//! Continuous Preisach model with up to NP cells (docs/hysteresis.md, "everett").
//!
//! N cells between N + 1 strictly increasing edges e_0..e_N [V] (non-uniform allowed); cell (i, j),
//! 0 <= j <= i < N, the part of the triangle e_0 <= beta <= alpha <= e_N in [e_i, e_{i+1}] x [e_j, e_{j+1}],
//! carries the mass mu_ij [um] spread uniformly over its area. A relay (alpha, beta) is up after
//! u >= alpha, down after u <= beta; the relays see x = min(max(u, e_0), e_N). With the Everett function
//!   E(a, b) = sum_{i > j} mu_ij s_i(a) r_j(b) + sum_i mu_ii max(s_i(a) - (1 - r_i(b)), 0)^2,
//!   s_i(a) = clip((a - e_i) / h_i, 0, 1),  r_j(b) = clip((e_{j+1} - b) / h_j, 0, 1),  h_i = e_{i+1} - e_i,
//! and the alternating turning points m_0 = e_0, m_1 (a maximum), m_2, .., m_n = x (Mayergoyz), with
//! C_k = sum_{q <= k} T_q, T_q = E(m_q, m_{q-1}) for a rise (q odd), -E(m_{q-1}, m_q) for a fall:
//!   F[k] = C_{n-1} + T_n,    g[k] = a_1 u[k] + F[k] - F_0  [um]   (g = 0 at rest, like the PI),
//! F_0 the demagnetised state's F (a decaying alternation over the edges, then 0). The memory holds at
//! most M = N + 34 points (16 nested loops beyond the initial staircase); when full, a reversal first
//! forgets the innermost loop. Wiping-out applies after every update, reversals included.
//! configure() tabulates C(p, q) = sum_{q <= j < i < p} mu_ij (the off-diagonal part of E is exactly its
//! bilinear interpolation at the fractional cell indices of a and b) and the prefix sums of the diagonal
//! masses, in the wider of the parameters' and Scalar's precision: E costs two binary searches over the
//! edges and O(1) arithmetic. A step is O(log N) plus one comparison per wiped pair of turning points.
//! Weights mu_ij [um] in the flat order i = 0..N-1, j = 0..i (length N (N + 1) / 2), any sign.
//! NP may be Eigen::Dynamic (sized by configure(); step() still allocates nothing).
template <typename Scalar, int NP>
class EverettPreisach {
 public:
  static_assert(NP == Eigen::Dynamic || NP > 0, "an Everett operator needs at least one cell");
  //! Entries of the off-diagonal prefix table: row p = 0..N holds C(p, 0..p+1), at offset p (p + 3) / 2.
  static constexpr int kTable = NP == Eigen::Dynamic ? Eigen::Dynamic : (NP + 1) * (NP + 4) / 2;
  //! Capacity of the turning-point memory for NP cells (M = NP + 34).
  static constexpr int kMemory = NP == Eigen::Dynamic ? Eigen::Dynamic : NP + kEverettExtra;
  static constexpr int kEdges = NP == Eigen::Dynamic ? Eigen::Dynamic : NP + 1;

  EverettPreisach() { clear(NP == Eigen::Dynamic ? 1 : NP); }
  //! Validate and take the parameters (design time): edges (N + 1) [V], weights (N (N + 1) / 2) [um],
  //! the linear (reversible) coefficient a_1 [um/V].
  template <typename D1, typename D2>
  ConfigStatus configure(const Eigen::MatrixBase<D1>& edges, const Eigen::MatrixBase<D2>& weights,
                         double linear = 0.0) {
    configured_ = false;
    n_ = 0;  // a refused configuration leaves an operator that outputs 0
    out_ = Scalar(0);
    const Eigen::Index n = edges.size() - 1;
    if (const ConfigStatus st = detail::check_cell_grid<NP>(edges, weights, linear); st != ConfigStatus::Ok)
      return st;
    // the edges in Scalar must stay strictly increasing (a float build of a very fine double grid)
    for (Eigen::Index i = 1; i <= n; ++i)
      if (!(static_cast<Scalar>(edges(i)) > static_cast<Scalar>(edges(i - 1)))) return ConfigStatus::BadEdges;
    clear(NP == Eigen::Dynamic ? n : NP);
    const int ni = static_cast<int>(n);
    for (int i = 0; i <= ni; ++i) e_(i) = static_cast<Scalar>(edges(i));
    using Acc = decltype(typename D2::Scalar(0) + Scalar(0));
    detail::everett_tables<Acc>(detail::Indexed<D1, Acc>{edges.derived()}, detail::Indexed<D2, Acc>{weights.derived()},
                                ni, h_.data(), c_.data(), d_.data(), md_.data());
    n_ = n;
    cap_ = ni + kEverettExtra;
    linear_ = static_cast<Scalar>(linear);
    configured_ = true;
    reset();
    return ConfigStatus::Ok;
  }

  //! One sample [V] -> [um]. A non-finite u is ignored: the memory is held and the previous output
  //! (the linear term at the last finite u) is returned. Never allocates, never throws.
  Scalar step(Scalar u) noexcept {
    if (!detail::finite(u)) return out_;
    return step_finite(u);
  }

  //! step() for a u the caller has already checked to be finite.
  Scalar step_finite(Scalar u) noexcept {
    if (n_ == 0) return out_;
    const detail::EverettTables<Scalar> t = tables();
    detail::EverettMemory<Scalar> s{m_.data(), cs_.data(), mem_n_, cap_, F_};
    detail::everett_update(t, s, detail::everett_clip(t, u));
    mem_n_ = s.n;
    F_ = s.F;
    out_ = (F_ - F0_) + linear_ * u;
    return out_;
  }

  //! The demagnetised initial state (g = 0).
  void reset() noexcept {
    out_ = Scalar(0);
    if (n_ == 0) return;
    const detail::EverettTables<Scalar> t = tables();
    detail::EverettMemory<Scalar> s{m_.data(), cs_.data(), 0, cap_, Scalar(0)};
    F0_ = detail::everett_demagnetise(t, s);
    mem_n_ = s.n;
    F_ = s.F;
  }

  //! Everett function E(a, b) [um] of the configured density (a, b clipped to the grid; b <= a).
  Scalar everett(Scalar a, Scalar b) const noexcept {
    if (n_ == 0) return Scalar(0);
    const detail::EverettTables<Scalar> t = tables();
    return detail::everett_E(t, detail::everett_clip(t, a), detail::everett_clip(t, b));
  }

  Eigen::Index size() const noexcept { return n_; }  //!< cells N in use
  bool configured() const noexcept { return configured_; }
  Scalar output() const noexcept { return out_; }
  Scalar linear() const noexcept { return linear_; }  //!< a_1 [um/V]
  Scalar state() const noexcept { return F_; }         //!< F[k] [um] (g = a_1 u + F - F_0)
  Scalar initial_state() const noexcept { return F0_; }  //!< F_0 [um]
  int capacity() const noexcept { return cap_; }        //!< M = N + 34 turning points
  //! Turning points m_0..m_n [V] (m_n the current clipped input).
  auto turning_points() const noexcept { return m_.head(mem_n_ + 1); }

 private:
  detail::EverettTables<Scalar> tables() const noexcept {
    return {e_.data(), h_.data(), c_.data(), d_.data(), md_.data(), static_cast<int>(n_)};
  }

  void clear(Eigen::Index size) {
    e_.setZero(size + 1);
    h_.setZero(size);
    c_.setZero((size + 1) * (size + 4) / 2);
    d_.setZero(size + 1);
    md_.setZero(size);
    m_.setZero(size + kEverettExtra);
    cs_.setZero(size + kEverettExtra);
    n_ = 0;
    cap_ = 0;
    mem_n_ = 0;
    F_ = F0_ = out_ = linear_ = Scalar(0);
    configured_ = false;
  }

  Eigen::Matrix<Scalar, kEdges, 1> e_;    //!< edges e_0..e_N [V]
  Eigen::Matrix<Scalar, NP, 1> h_;        //!< cell widths h_i [V]
  Eigen::Matrix<Scalar, kTable, 1> c_;    //!< C(p, q) [um], row p at p (p + 3) / 2
  Eigen::Matrix<Scalar, kEdges, 1> d_;    //!< sum_{i < p} mu_ii [um]
  Eigen::Matrix<Scalar, NP, 1> md_;       //!< mu_ii [um]
  Eigen::Matrix<Scalar, kMemory, 1> m_;   //!< turning points m_k [V]
  Eigen::Matrix<Scalar, kMemory, 1> cs_;  //!< partial sums C_k [um]
  Eigen::Index n_{0};                     //!< cells in use
  int cap_{0};                            //!< memory capacity M = N + 34
  int mem_n_{0};                          //!< index n of the moving end
  Scalar F_{0};                           //!< F[k] [um]
  Scalar F0_{0};                          //!< F of the demagnetised state [um]
  Scalar out_{0};                         //!< last output [um]
  Scalar linear_{0};                      //!< a_1 [um/V]
  bool configured_{false};
};

}  // namespace piezo_uio
