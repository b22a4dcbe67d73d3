// piezo_uio: the discrete Preisach hysteresis operator (relays on a triangle, docs/hysteresis.md),
// in the O(N) prefix form: N row counters and per-row prefix sums of the weights.
#pragma once

#include <Eigen/Core>

#include <algorithm>

#include "detail/common.hpp"

namespace piezo_uio {
namespace detail {

//! The prefix form of n cells from edges e (n + 1) and weights w (flat, i = 0..n-1, j = 0..i):
//! centres c[i] = (e_i + e_{i+1}) / 2 and initial counters k0[i] = #{j <= i : c_j < -c_i} in In, the
//! prefix table q (row i at i (i + 3) / 2: Q_i(m) = P_i(m) - P_i(k0[i]), m = 0..i + 1) summed in Acc,
//! stored in Scalar. constexpr: also run by the compiler for the tables in flash.
template <typename In, typename Acc, typename Scalar, typename E, typename W>
constexpr void preisach_tables(const E& e, const W& w, int n, Scalar* c, int* k0, Scalar* q) {
  for (int i = 0; i < n; ++i) {
    const In ci = (static_cast<In>(e[i]) + static_cast<In>(e[i + 1])) / In(2);
    c[i] = static_cast<Scalar>(ci);
    int k = 0;
    for (int j = 0; j <= i; ++j) k += ((static_cast<In>(e[j]) + static_cast<In>(e[j + 1])) / In(2) < -ci) ? 1 : 0;
    k0[i] = k;
    const int row = i * (i + 1) / 2, off = i * (i + 3) / 2;
    Acc base(0);
    for (int m = 0; m < k; ++m) base += static_cast<Acc>(w[row + m]);
    Acc acc(0);
    q[off] = static_cast<Scalar>(-base);
    for (int m = 1; m <= i + 1; ++m) {
      acc += static_cast<Acc>(w[row + m - 1]);
      q[off + m] = static_cast<Scalar>(acc - base);
    }
  }
}

//! One Preisach update in the prefix form (Preisach::step_finite; also used on tables in flash by
//! flash_observer.hpp): centres c[n] (increasing), table q (row i at i (i + 3) / 2, i + 2
//! entries), counters k[n] updated in place; returns g = sum_i q_i(k_i). Two passes over the n rows.
template <typename Scalar>
inline Scalar preisach_update(const Scalar* c, const Scalar* q, int* k, int n, Scalar u) noexcept {
  // m_lt = #{j : c_j < u}, m_le = #{j : c_j <= u} (centres increasing: rows i < m_le are all up)
  int m_lt = 0, m_le = 0;
  for (int j = 0; j < n; ++j) {
    m_lt += c[j] < u ? 1 : 0;
    m_le += c[j] <= u ? 1 : 0;
  }
  Scalar sum(0);
  int i = 0, off = 0;  // off = i (i + 3) / 2, the start of row i
  for (; i < m_le; off += i + 2, ++i) {  // c_i <= u: the whole row up
    k[i] = i + 1;
    sum += q[off + i + 1];
  }
  for (; i < n; off += i + 2, ++i) {  // c_i > u: relays with c_j >= u go down
    const int ki = std::min(k[i], m_lt);
    k[i] = ki;
    sum += q[off + ki];
  }
  return sum;
}

}  // namespace detail

//! Discrete Preisach model with up to NP cells (docs/hysteresis.md, "preisach").
//!
//! N cells between N + 1 strictly increasing edges e_0..e_N [V], centres c_i = (e_i + e_{i+1}) / 2.
//! One relay per pair 0 <= j <= i < N switching up at alpha = c_i and down at beta = c_j:
//!   R_ij[k] = 1 if u[k] >= c_i;  0 else if u[k] <= c_j;  R_ij[k-1] otherwise,
//!   R_ij[-1] = 1 if c_i + c_j < 0 else 0 (demagnetised),
//!   g[k] = a_1 u[k] + sum_{j <= i} mu_ij (R_ij[k] - R_ij[-1])  [um]   (g = 0 at rest, like the PI),
//! a_1 ("linear", optional) the reversible part.
//! In row i the relays that are up are always a prefix j < k_i, so the state is the N counters k_i:
//!   c_i <= u:  k_i = i + 1;   otherwise  k_i = min(k_i, #{j : c_j < u})
//! and g = sum_i Q_i(k_i) with Q_i(m) = P_i(m) - P_i(k_i[-1]), P_i(m) the sum of the first m weights of
//! row i (tabulated at configure time, in the wider of the parameters' and Scalar's precision). A step is two
//! passes over the N rows: deterministic time, no branch on the history.
//! Weights mu_ij [um] in the flat order i = 0..N-1, j = 0..i (length N (N + 1) / 2), any sign.
//! NP may be Eigen::Dynamic (sized by configure(); step() still allocates nothing).
template <typename Scalar, int NP>
class Preisach {
 public:
  static_assert(NP == Eigen::Dynamic || NP > 0, "a Preisach operator needs at least one cell");
  //! Entries of the prefix table: row i holds Q_i(0..i+1), i + 2 entries, at offset i (i + 3) / 2.
  static constexpr int kTable = NP == Eigen::Dynamic ? Eigen::Dynamic : NP * (NP + 3) / 2;

  Preisach() { clear(NP == Eigen::Dynamic ? 1 : NP); }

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
    clear(NP == Eigen::Dynamic ? n : NP);
    n_ = n;
    linear_ = static_cast<Scalar>(linear);
    // centres and initial counters in the parameters' precision (as the reference), prefix sums in the
    // wider of the parameters' and the operator's precision (double for double)
    using In = typename D1::Scalar;
    using Acc = decltype(typename D2::Scalar(0) + Scalar(0));
    detail::preisach_tables<In, Acc>(detail::Indexed<D1, In>{edges.derived()},
                                     detail::Indexed<D2, typename D2::Scalar>{weights.derived()},
                                     static_cast<int>(n), c_.data(), k0_.data(), q_.data());
    reset();
    configured_ = true;
    return ConfigStatus::Ok;
  }

  //! One sample [V] -> [um]. A non-finite u is ignored: the relays are held and the previous output is
  //! returned. Never allocates, never throws.
  Scalar step(Scalar u) noexcept {
    if (!detail::finite(u)) return out_;
    return step_finite(u);
  }

  //! step() for a u the caller has already checked to be finite.
  Scalar step_finite(Scalar u) noexcept {
    if (n_ == 0) return out_;
    out_ = detail::preisach_update(c_.data(), q_.data(), k_.data(), static_cast<int>(n_), u) + linear_ * u;
    return out_;
  }

  //! The demagnetised initial state (g = 0).
  void reset() noexcept {
    k_ = k0_;
    out_ = Scalar(0);
  }

  Eigen::Index size() const noexcept { return n_; }  //!< cells N in use
  bool configured() const noexcept { return configured_; }
  Scalar output() const noexcept { return out_; }
  Scalar linear() const noexcept { return linear_; }  //!< a_1 [um/V]
  //! Cell centres c_i [V] (N in use).
  auto centres() const noexcept { return c_.head(n_); }
  //! Row counters k_i (relays j < k_i of row i are up).
  auto counters() const noexcept { return k_.head(n_); }

 private:
  void clear(Eigen::Index size) {
    c_.setZero(size);
    k_.setZero(size);
    k0_.setZero(size);
    q_.setZero(size * (size + 3) / 2);
    out_ = Scalar(0);
    linear_ = Scalar(0);
    n_ = 0;
    configured_ = false;
  }

  Eigen::Matrix<Scalar, NP, 1> c_;       //!< cell centres c_i [V]
  Eigen::Matrix<int, NP, 1> k_;          //!< row counters k_i[k]
  Eigen::Matrix<int, NP, 1> k0_;         //!< initial counters k_i[-1]
  Eigen::Matrix<Scalar, kTable, 1> q_;   //!< Q_i(m) = P_i(m) - P_i(k_i[-1]) [um], row i at i (i + 3) / 2
  Scalar out_{0};                        //!< last output [um]
  Scalar linear_{0};                     //!< a_1 [um/V]
  Eigen::Index n_{0};                    //!< cells in use
  bool configured_{false};
};

}  // namespace piezo_uio
