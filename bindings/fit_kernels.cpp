// piezo_uio._core, fit kernels: the regressor columns of the hysteresis fit
// (piezo_uio.identification.hysteresis_columns.Columns) computed in C++: every column is the output of one
// operator (a play, an everett cell fraction) through the linear filter D = (b, a), taken at the decimated
// rows only.
//
// The block jump. D as a state space (A, B, C, D) of order n: z[k+1] = A z[k] + B x[k], y[k] = C z[k] + D x[k].
// A column whose input x holds the value c for g samples is advanced in one jump,
//   z[k+g] = A^g z[k] + (sum_{i<g} A^i B) c,
// with (A^g, sum A^i B) computed once per block length (<= kMaxBlock). Between two output rows only a few
// columns' inputs move (the plays engaged with the input, the cells in the row / column of the moving
// end's cell); those are stepped sample by sample, every other column jumps: per block ~columns x n^2 +
// moving columns x g x n^2 operations instead of columns x g x 2n.
// The state space is D's balanced realisation (BlockFilter::to_balanced): the direct form II transposed of
// scipy.signal.lfilter is ill conditioned for lightly damped poles near 1 (its A^g has entries ~1e3 for
// order 5 at |p| = 0.9989 and its state is ~10x the output): a jump in it loses ~1e-9, D's modal form
// (cancelling partial fractions) ~1e-10 when stepped; the balanced form's steps and jumps stay within
// ~1e-11 of an extended-precision filter, as lfilter's own do. The numbers are lfilter's to rounding, not
// bit for bit (except for D = b_0, order 0).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <Eigen/Core>
#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <Eigen/SVD>

#include "common.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>
#if defined(__SSE2__) || defined(_M_X64)
#include <xmmintrin.h>
#endif

namespace piezo_uio_bindings {
namespace {

//! A column value below this is rounding left by a state decaying freely towards 0 (the columns' scale is
//! >= 1e-10): written as 0, since subnormal numbers (and the subnormal products of tiny ones in the fit's
//! Gram matrices) cost ~20x per operation (measured: X' X of the everett 24 columns 0.7 s instead of 0.03 s).
constexpr double kTiny = 1e-150;

void flush_tiny(double* p, py::ssize_t n) {
  for (py::ssize_t i = 0; i < n; ++i)
    if (std::abs(p[i]) < kTiny) p[i] = 0.0;
}

//! While it lives, this thread's SSE arithmetic takes subnormal inputs and results as 0 (x86; elsewhere
//! nothing): the filter states of a column that holds decay through the subnormal range.
struct FlushSubnormals {
#if defined(__SSE2__) || defined(_M_X64)
  unsigned saved = _mm_getcsr();
  FlushSubnormals() { _mm_setcsr(saved | 0x8040u); }
  ~FlushSubnormals() { _mm_setcsr(saved); }
#endif
};

constexpr int kMaxBlock = 64;  //!< longest block of samples advanced by one jump (longer gaps: several)
constexpr int kMarkovCheck = 512;  //!< samples of impulse response compared (BlockFilter)
constexpr int kCheckSamples = 8192;  //!< samples of the jumps' check (BlockFilter)
constexpr double kMaxJumpGain = 1e3;  //!< largest entry of A^g allowed in a jump (see BlockFilter)

//! D = (b, a) as a state space (A, B, C, D) for the block jump: its balanced realisation (else the DF2T
//! itself) and the jump matrices per block length.
class BlockFilter {
 public:
  BlockFilter(const Array& fb, const Array& fa, const char* where) {
    if (fb.ndim() != 1 || fa.ndim() != 1 || fa.shape(0) < 1 || fb.shape(0) < 1 || !(fa.data()[0] != 0.0))
      throw py::value_error(std::string(where) + ": the filter needs b and a (1-D, a[0] != 0)");
    n_ = static_cast<int>(std::max(fb.shape(0), fa.shape(0))) - 1;
    Eigen::VectorXd b = Eigen::VectorXd::Zero(n_ + 1), a = Eigen::VectorXd::Zero(n_ + 1);
    for (py::ssize_t i = 0; i < fb.shape(0); ++i) b[i] = fb.data()[i] / fa.data()[0];
    for (py::ssize_t i = 0; i < fa.shape(0); ++i) a[i] = fa.data()[i] / fa.data()[0];
    if (!b.allFinite() || !a.allFinite())
      throw py::value_error(std::string(where) + ": the filter's coefficients must be finite");
    d_ = b[0];
    // the DF2T: z[k+1] = A z[k] + B x[k], y = z_0 + b_0 x; A = [-a_{1..n} | I over 0], B_m = b_{m+1} - a_{m+1} b_0
    A_ = Eigen::MatrixXd::Zero(n_, n_);
    B_ = Eigen::VectorXd::Zero(n_);
    C_ = Eigen::VectorXd::Zero(n_);
    for (int m = 0; m < n_; ++m) {
      A_(m, 0) = -a[m + 1];
      if (m + 1 < n_) A_(m, m + 1) = 1.0;
      B_[m] = b[m + 1] - a[m + 1] * b[0];
    }
    if (n_ > 0) C_[0] = 1.0;
    if (n_ > 1) to_balanced();
    // the jump matrices of every block length up to the longest whose A^g stays small (a jump's rounding
    // is that of its entries times the state's; the balanced form has |A^g| <= 1; the DF2T, where it is
    // kept, can grow a lot over a few samples: it is then stepped in shorter blocks, down to one sample)
    const int w = n_ * n_ + n_;
    jumps_.assign(static_cast<size_t>(kMaxBlock + 1) * w, 0.0);
    // (in extended precision: P and q rounded once to double)
    using Mld = Eigen::Matrix<long double, Eigen::Dynamic, Eigen::Dynamic>;
    using Vld = Eigen::Matrix<long double, Eigen::Dynamic, 1>;
    const Mld Ald = A_.cast<long double>();
    const Vld Bld = B_.cast<long double>();
    Mld P = Mld::Identity(n_, n_);
    Vld q = Vld::Zero(n_);
    max_block_ = n_ == 0 ? kMaxBlock : 1;
    for (int g = 1; g <= kMaxBlock && n_ > 0; ++g) {
      q = (Ald * q + Bld).eval();  // sum_{i<g} A^i B
      P = (Ald * P).eval();        // A^g
      if (!(static_cast<double>(P.cwiseAbs().maxCoeff()) <= kMaxJumpGain) && g > 1) break;
      double* J = jumps_.data() + static_cast<size_t>(g) * w;
      for (int m = 0; m < n_; ++m)
        for (int l = 0; l < n_; ++l) J[m * n_ + l] = static_cast<double>(P(m, l));
      for (int m = 0; m < n_; ++m) J[n_ * n_ + m] = static_cast<double>(q[m]);
      max_block_ = g;
    }
    a_.resize(static_cast<size_t>(n_) * n_);
    for (int m = 0; m < n_; ++m)
      for (int l = 0; l < n_; ++l) a_[m * n_ + l] = A_(m, l);
    b_.assign(B_.data(), B_.data() + n_);
    c_.assign(C_.data(), C_.data() + n_);
    // the jumps as rounded, checked: shorter blocks while they are off (see jumps_agree)
    while (n_ > 0 && max_block_ > 1 && !jumps_agree(b, a, max_block_)) max_block_ /= 2;
  }

  int order() const { return n_; }
  //! The longest block advanced by one jump.
  int max_block() const { return max_block_; }
  //! True when the state space is the balanced realisation (false: the DF2T).
  bool balanced() const { return balanced_; }

  //! One sample of a column with state z (n values): z <- A z + B x; tmp: n values.
  void step(double* z, double x, double* tmp) const {
    for (int m = 0; m < n_; ++m) {
      double s = b_[m] * x;
      const double* am = a_.data() + m * n_;
      for (int l = 0; l < n_; ++l) s += am[l] * z[l];
      tmp[m] = s;
    }
    std::copy(tmp, tmp + n_, z);
  }
  //! The output C z + D x.
  double output(const double* z, double x) const {
    double y = d_ * x;
    for (int m = 0; m < n_; ++m) y += c_[m] * z[m];
    return y;
  }

  //! Many columns at once, the states by delay (z[m * count + c]): zout = A^g zin + (sum_{i<g} A^i B) x.
  void jump_all(const double* __restrict zin, double* __restrict zout, const double* __restrict x, int count,
                int g) const {
    const double* P = jumps_.data() + static_cast<size_t>(g) * (n_ * n_ + n_);
    const double* Q = P + n_ * n_;
    for (int m = 0; m < n_; ++m) {
      double* __restrict zo = zout + static_cast<size_t>(m) * count;
      const double qm = Q[m];
      for (int c = 0; c < count; ++c) zo[c] = qm * x[c];
      for (int l = 0; l < n_; ++l) {
        const double pml = P[m * n_ + l];
        const double* __restrict zl = zin + static_cast<size_t>(l) * count;
        for (int c = 0; c < count; ++c) zo[c] += pml * zl[c];
      }
    }
  }
  //! Many columns' outputs at once (states by delay): y = C z + D x.
  void output_all(const double* __restrict z, const double* __restrict x, double* __restrict y, int count) const {
    for (int c = 0; c < count; ++c) y[c] = d_ * x[c];
    for (int m = 0; m < n_; ++m) {
      const double cm = c_[m];
      const double* __restrict zm = z + static_cast<size_t>(m) * count;
      for (int c = 0; c < count; ++c) y[c] += cm * zm[c];
    }
  }

  //! z <- A^g z + (sum_{i<g} A^i B) x, 1 <= g <= max_block(); tmp: n values.
  void jump(double* z, double x, int g, double* tmp) const {
    const double* P = jumps_.data() + static_cast<size_t>(g) * (n_ * n_ + n_);
    const double* Q = P + n_ * n_;
    for (int m = 0; m < n_; ++m) {
      double s = Q[m] * x;
      for (int l = 0; l < n_; ++l) s += P[m * n_ + l] * z[l];
      tmp[m] = s;
    }
    std::copy(tmp, tmp + n_, z);
  }

 private:
  //! (A, B, C) <- (T^-1 A T, T^-1 B, C T): the balanced realisation (equal, diagonal controllability and
  //! observability Gramians; |A|_2 <= 1 for a stable D: neither a jump nor a step amplifies the state's
  //! rounding, and the state is on the output's scale). Computed in extended precision: the Gramians
  //! W = A W A^T + B B^T (Kronecker system), their Cholesky factors Lc, Lo, the SVD U S V^T of Lo^T Lc,
  //! T = Lc V S^-1/2, T^-1 = S^-1/2 U^T Lo^T. Kept as the DF2T when that fails (an unstable D, or one
  //! with a pole cancelled by a zero: a singular Gramian).
  void to_balanced() {
    using Mld = Eigen::Matrix<long double, Eigen::Dynamic, Eigen::Dynamic>;
    using Vld = Eigen::Matrix<long double, Eigen::Dynamic, 1>;
    const int n = n_;
    const Mld A = A_.cast<long double>();
    const Vld B = B_.cast<long double>(), C = C_.cast<long double>();
    auto gramian = [n](const Mld& F, const Vld& g) {  // W = F W F^T + g g^T
      Mld K = Mld::Identity(n * n, n * n);
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j)
          for (int k = 0; k < n; ++k)
            for (int l = 0; l < n; ++l) K(i * n + j, k * n + l) -= F(i, k) * F(j, l);
      Vld r(n * n);
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) r[i * n + j] = g[i] * g[j];
      const Vld w = K.fullPivLu().solve(r);
      Mld W(n, n);
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) W(i, j) = 0.5L * (w[i * n + j] + w[j * n + i]);
      return W;
    };
    const Eigen::LLT<Mld> lc(gramian(A, B)), lo(gramian(A.transpose(), C));
    if (lc.info() != Eigen::Success || lo.info() != Eigen::Success) return;
    const Mld Lc = lc.matrixL(), Lo = lo.matrixL();
    const Eigen::JacobiSVD<Mld> svd(Lo.transpose() * Lc, Eigen::ComputeFullU | Eigen::ComputeFullV);
    const Vld hs = svd.singularValues();
    if (!(hs[n - 1] > 1e-12L * hs[0])) return;
    const Vld r = hs.cwiseSqrt().cwiseInverse();
    const Mld T = Lc * svd.matrixV() * r.asDiagonal();
    const Mld Ti = r.asDiagonal() * svd.matrixU().transpose() * Lo.transpose();
    const Eigen::MatrixXd Ab = (Ti * A * T).cast<double>();
    const Eigen::VectorXd Bb = (Ti * B).cast<double>(), Cb = (T.transpose() * C).cast<double>();
    if (!Ab.allFinite() || !Bb.allFinite() || !Cb.allFinite()) return;
    // the same filter: its impulse response C A^k B over the first kMarkovCheck samples, as rounded, within
    // 1e-13 of the DF2T's (not so when the Gramians were too ill conditioned even in extended precision,
    // e.g. a multiple pole very near 1)
    Vld x = B, xb = Bb.cast<long double>();
    const Mld Abl = Ab.cast<long double>();
    const Vld Cbl = Cb.cast<long double>();
    long double hmax = 0.0L, dmax = 0.0L;
    for (int k = 0; k < kMarkovCheck; ++k) {
      const long double h = C.dot(x), hb = Cbl.dot(xb);
      hmax = std::max(hmax, std::fabs(h)), dmax = std::max(dmax, std::fabs(h - hb));
      x = (A * x).eval(), xb = (Abl * xb).eval();
    }
    if (!(dmax <= 1e-13L * hmax)) return;
    A_ = Ab, B_ = Bb, C_ = Cb, balanced_ = true;
  }

  //! The response to a held unit input (kCheckSamples / 2 samples, then none) by jumps of g samples,
  //! every g-th sample, within 1e-12 of its maximum of the DF2T's in extended precision.
  bool jumps_agree(const Eigen::VectorXd& b, const Eigen::VectorXd& a, int g) const {
    std::vector<long double> zr(n_, 0.0L);
    std::vector<double> z(n_, 0.0), tmp(n_);
    long double ymax = 0.0L, dmax = 0.0L;
    for (int k = 0; k < kCheckSamples; ++k) {
      const long double x = k < kCheckSamples / 2 ? 1.0L : 0.0L;
      const long double y = zr[0] + b[0] * x;
      if (k % g == 0) {
        ymax = std::max(ymax, std::fabs(y));
        dmax = std::max(dmax, std::fabs(y - static_cast<long double>(output(z.data(), static_cast<double>(x)))));
        jump(z.data(), static_cast<double>(x), g, tmp.data());
      }
      for (int m = 0; m + 1 < n_; ++m) zr[m] = zr[m + 1] + b[m + 1] * x - a[m + 1] * y;
      zr[n_ - 1] = b[n_] * x - a[n_] * y;
    }
    return dmax <= 1e-12L * ymax;
  }

  int n_ = 0, max_block_ = 1;
  bool balanced_ = false;
  double d_ = 0.0;
  Eigen::MatrixXd A_;
  Eigen::VectorXd B_, C_;
  std::vector<double> a_, b_, c_, jumps_;
};

const int64_t* checked_rows(const py::array_t<int64_t, py::array::c_style | py::array::forcecast>& rows,
                            py::ssize_t n, const char* where) {
  if (rows.ndim() != 1) throw py::value_error(std::string(where) + ": rows must be a 1-D array");
  const int64_t* rr = rows.data();
  for (py::ssize_t q = 0; q < rows.shape(0); ++q)
    if (rr[q] < 0 || rr[q] >= n || (q && rr[q] <= rr[q - 1]))
      throw py::value_error(std::string(where) + ": rows must be increasing sample indices of the input");
  return rr;
}

using Rows = py::array_t<int64_t, py::array::c_style | py::array::forcecast>;

// ------------------------------------------------------------------------------------------------
// The moving part of the everett fit's regressor columns (piezo_uio.hysteresis.everett.everett_cell_columns):
// per sample k the cell fractions of E(a[k], b[k]) times sign[k] (cells in numpy's tril_indices order:
// s_i(a) r_j(b) off the diagonal, max(s_i(a) + r_i(b) - 1, 0)^2 on it; s_i(a) = clip((a - e_i) / h_i, 0, 1),
// r_j(b) = clip((e_{j+1} - b) / h_j, 0, 1)), plus the frozen part frozen[level[k]] when given, each through
// the filter (b, a) from rest, at the rows. A block ends where the sign or the level changes; over a block, s_i moves only where [min a, max a] meets cell i's interval and r_j
// where [min b, max b] meets cell j's (monotone in a, b): the cells of those rows / columns are stepped,
// the others (their fraction held) jump.
class EverettFractions {
 public:
  EverettFractions(const double* e, int N) : e_(e), N_(N), h_(N), S_(N), R_(N) {
    for (int i = 0; i < N; ++i) h_[i] = e[i + 1] - e[i];
  }
  double clip_edges(double v) const { return std::min(std::max(v, e_[0]), e_[N_]); }
  double s(int i, double a) const { return std::min(std::max((a - e_[i]) / h_[i], 0.0), 1.0); }
  double r(int j, double b) const { return std::min(std::max((e_[j + 1] - b) / h_[j], 0.0), 1.0); }
  //! S_, R_ at (a, b) (clipped already)
  void set(double a, double b) {
    for (int i = 0; i < N_; ++i) {
      S_[i] = s(i, a);
      R_[i] = r(i, b);
    }
  }
  //! The fraction of cell (i, j) from S_, R_, times the sign.
  double cell(int i, int j, double sk) const {
    if (j < i) return S_[i] * sk * R_[j];
    const double d = std::max(S_[i] + R_[i] - 1.0, 0.0);
    return d * d * sk;
  }
  void all(double sk, double* x) const {
    int q = 0;
    for (int i = 0; i < N_; ++i) {
      const double si = S_[i] * sk;
      for (int j = 0; j < i; ++j) x[q + j] = si * R_[j];
      q += i;
      const double d = std::max(S_[i] + R_[i] - 1.0, 0.0);
      x[q++] = d * d * sk;
    }
  }
  std::vector<double>& S() { return S_; }
  std::vector<double>& R() { return R_; }

 private:
  const double* e_;
  int N_;
  std::vector<double> h_, S_, R_;
};

py::array_t<double> everett_moving_columns(const Array& A, const Array& B, const Array& sg, const Array& edges,
                                           const Array& fb, const Array& fa, const Rows& rows,
                                           const py::object& level_obj, const py::object& frozen_obj,
                                           const py::object& input_obj) {
  const char* where = "everett_moving_columns";
  const py::ssize_t n = A.shape(0);
  if (A.ndim() != 1 || B.ndim() != 1 || sg.ndim() != 1 || B.shape(0) != n || sg.shape(0) != n)
    throw py::value_error("everett_moving_columns: a, b, sign must be 1-D arrays of one length");
  if (edges.ndim() != 1 || edges.shape(0) < 2) throw py::value_error("everett_moving_columns: edges must have >= 2 values");
  BlockFilter F(fb, fa, where);
  const int64_t* rr = checked_rows(rows, n, where);
  const int N = static_cast<int>(edges.shape(0) - 1);
  const int ncell = N * (N + 1) / 2;
  const py::ssize_t nr = rows.shape(0);
  // the frozen part (optional): frozen[level[k]] added to the cells' inputs at sample k
  if (level_obj.is_none() != frozen_obj.is_none())
    throw py::value_error("everett_moving_columns: level and frozen go together");
  Rows level;
  Array frozen;
  const int64_t* lv = nullptr;
  const double* fz = nullptr;
  if (!level_obj.is_none()) {
    level = py::cast<Rows>(level_obj);
    frozen = py::cast<Array>(frozen_obj);
    if (level.ndim() != 1 || level.shape(0) != n)
      throw py::value_error("everett_moving_columns: level must be a 1-D array of the samples' length");
    if (frozen.ndim() != 2 || frozen.shape(1) != ncell)
      throw py::value_error("everett_moving_columns: frozen must be an array (levels, N (N + 1) / 2)");
    lv = level.data();
    fz = frozen.data();
    for (py::ssize_t k = 0; k < n; ++k)
      if (lv[k] < 0 || lv[k] >= frozen.shape(0))
        throw py::value_error("everett_moving_columns: level indexes past the frozen table");
  }
  // the input itself (optional): one more column, D[input] at the rows (the everett fit's linear term)
  Array input;
  const double* pu = nullptr;
  if (!input_obj.is_none()) {
    input = py::cast<Array>(input_obj);
    if (input.ndim() != 1 || input.shape(0) != n)
      throw py::value_error("everett_moving_columns: input must be a 1-D array of the samples' length");
    pu = input.data();
  }
  const int width = ncell + (pu ? 1 : 0);
  py::array_t<double> out({nr, static_cast<py::ssize_t>(width)});
  double* o = out.mutable_data();
  const double *pa = A.data(), *pb = B.data(), *ps = sg.data();
  {
    py::gil_scoped_release release;
    FlushSubnormals ftz;
    EverettFractions fr(edges.data(), N);
    const int ord = F.order();
    // the states by delay, then cell (z[m * ncell + c]: the jumps run across the cells); the moving cells'
    // states gathered cell by cell (zl[p * ord + m] for the p-th moving cell)
    std::vector<double> x(ncell), z(static_cast<size_t>(ncell) * std::max(ord, 1), 0.0), znew(z.size()), zl(z.size()),
        tmp(std::max(ord, 1));
    std::vector<int> cell_i(ncell), cell_j(ncell), rowstart(N + 1);
    for (int i = 0, q = 0; i < N; ++i) {
      rowstart[i] = q;
      for (int j = 0; j <= i; ++j, ++q) cell_i[q] = i, cell_j[q] = j;
    }
    std::vector<char> moving(ncell, 0), is_vs(N, 0), is_vr(N, 0);
    std::vector<int> list, vs, vr;
    std::vector<double> wS(static_cast<size_t>(N) * std::max(ord, 1)), wR(wS.size()), hold_s(N), hold_r(N);
    list.reserve(ncell);
    auto at = [&](py::ssize_t k) {  // S, R and the fractions x at sample k
      fr.set(fr.clip_edges(pa[k]), fr.clip_edges(pb[k]));
      fr.all(ps[k], x.data());
      if (fz) {
        const double* f = fz + lv[k] * ncell;
        for (int c = 0; c < ncell; ++c) x[c] += f[c];
      }
    };
    std::vector<double> zu(std::max(ord, 1), 0.0);  // the input's state
    auto emit = [&](py::ssize_t q) {  // output row q (x at its sample)
      double* oq = o + q * width;
      if (ord == 0) {
        for (int c = 0; c < ncell; ++c) oq[c] = F.output(nullptr, x[c]);
      } else {
        F.output_all(z.data(), x.data(), oq, ncell);
      }
      if (pu) oq[ncell] = F.output(ord ? zu.data() : nullptr, pu[rr[q]]);
    };
    py::ssize_t cur = 0;  // x holds the fractions at sample cur; z the state before cur
    if (nr) at(0);
    for (py::ssize_t q = 0; q < nr; ++q) {
      const py::ssize_t target = rr[q];
      while (ord > 0 && cur < target) {
        // block: the inputs of samples cur .. end-1 (one sign, one level, <= max_block samples)
        py::ssize_t end = std::min<py::ssize_t>(target, cur + F.max_block());
        const double s0 = ps[cur];
        const int64_t l0 = lv ? lv[cur] : 0;
        double amin = fr.clip_edges(pa[cur]), amax = amin, bmin = fr.clip_edges(pb[cur]), bmax = bmin;
        for (py::ssize_t k = cur + 1; k < end; ++k) {
          if (ps[k] != s0 || (lv && lv[k] != l0)) {
            end = k;
            break;
          }
          const double ak = fr.clip_edges(pa[k]), bk = fr.clip_edges(pb[k]);
          amin = std::min(amin, ak), amax = std::max(amax, ak);
          bmin = std::min(bmin, bk), bmax = std::max(bmax, bk);
        }
        const int g = static_cast<int>(end - cur);
        // the moving cells: rows i whose s_i moves (and r_j not 0 throughout), columns j whose r_j moves
        // (and s_i not 0 throughout), and their diagonal cells
        list.clear();
        vs.clear();
        vr.clear();
        if (g > 1 && s0 != 0.0) {
          auto mark = [&](int c) {
            if (!moving[c]) moving[c] = 1, list.push_back(c);
          };
          for (int i = 0; i < N; ++i) {
            const bool si = fr.s(i, amin) != fr.s(i, amax), ri = fr.r(i, bmin) != fr.r(i, bmax);
            if (si) vs.push_back(i);
            if (ri) vr.push_back(i);
            if (si || ri) mark(rowstart[i] + i);
          }
          for (int i : vs)
            for (int j = 0; j < i; ++j)
              if (fr.r(j, bmin) > 0.0) mark(rowstart[i] + j);
          for (int j : vr)
            for (int i = j + 1; i < N; ++i)
              if (fr.s(i, amax) > 0.0) mark(rowstart[i] + j);
        }
        // A moving off-diagonal cell whose s_i moves and r_j holds has the input (sign r_j) s_i[k] + frozen:
        // by linearity its state is A^g z + (sign r_j) w_i + frozen (sum A^i B), with w_i the state that
        // s_i[k] alone drives from rest over the block (one per moving row; likewise per moving column).
        // The diagonal cells and those whose s_i and r_j both move are stepped sample by sample.
        if (!list.empty()) hold_s = fr.S(), hold_r = fr.R();
        for (int i : vs) is_vs[i] = 1;
        for (int j : vr) is_vr[j] = 1;
        const size_t nl = list.size();
        for (size_t p = 0; p < nl; ++p)
          for (int m = 0; m < ord; ++m) zl[p * ord + m] = z[static_cast<size_t>(m) * ncell + list[p]];
        if (nl) {
          std::fill(wS.begin(), wS.end(), 0.0);
          std::fill(wR.begin(), wR.end(), 0.0);
          std::vector<double>& S = fr.S();
          std::vector<double>& R = fr.R();
          for (py::ssize_t k = cur; k < end; ++k) {
            const double ak = fr.clip_edges(pa[k]), bk = fr.clip_edges(pb[k]);
            for (int i : vs) S[i] = fr.s(i, ak), F.step(&wS[static_cast<size_t>(i) * ord], S[i], tmp.data());
            for (int j : vr) R[j] = fr.r(j, bk), F.step(&wR[static_cast<size_t>(j) * ord], R[j], tmp.data());
            for (size_t p = 0; p < nl; ++p) {
              const int c = list[p], i = cell_i[c], j = cell_j[c];
              if (i == j || (is_vs[i] && is_vr[j]))
                F.step(&zl[p * ord], fr.cell(i, j, s0) + (fz ? fz[l0 * ncell + c] : 0.0), tmp.data());
            }
          }
          for (size_t p = 0; p < nl; ++p) {
            const int c = list[p], i = cell_i[c], j = cell_j[c];
            if (i == j || (is_vs[i] && is_vr[j])) continue;
            double* zc = &zl[p * ord];
            F.jump(zc, fz ? fz[l0 * ncell + c] : 0.0, g, tmp.data());
            const double* w = is_vs[i] ? &wS[static_cast<size_t>(i) * ord] : &wR[static_cast<size_t>(j) * ord];
            const double coef = is_vs[i] ? s0 * hold_r[j] : hold_s[i] * s0;
            for (int m = 0; m < ord; ++m) zc[m] += coef * w[m];
          }
        }
        for (int i : vs) is_vs[i] = 0;
        for (int j : vr) is_vr[j] = 0;
        // every cell jumps with the fraction it holds at cur (across the cells), then the moving ones get
        // their own states
        F.jump_all(z.data(), znew.data(), x.data(), ncell, g);
        if (pu)
          for (py::ssize_t k = cur; k < end; ++k) F.step(zu.data(), pu[k], tmp.data());
        z.swap(znew);
        for (size_t p = 0; p < nl; ++p)
          for (int m = 0; m < ord; ++m) z[static_cast<size_t>(m) * ncell + list[p]] = zl[p * ord + m];
        for (int c : list) moving[c] = 0;
        cur = end;
        at(cur);
      }
      if (ord == 0 && cur != target) cur = target, at(cur);
      emit(q);
    }
  }
  flush_tiny(out.mutable_data(), out.size());
  return out;
}

// ------------------------------------------------------------------------------------------------
// The PI columns: the play outputs s_i (Eq. 6, from the states initial; a non-finite u holds every play)
// each through the filter (b, a) from rest, at the rows. A play holds its state over a block when every
// input of the block lies within its band [s - r, s + r]: it jumps; the others are stepped.
py::array_t<double> pi_columns(const Array& u, const Array& r, const Array& s0, const Array& fb, const Array& fa,
                               const Rows& rows) {
  const char* where = "pi_columns";
  if (u.ndim() != 1) throw py::value_error("pi_columns: u must be a 1-D array");
  if (r.ndim() != 1 || s0.ndim() != 1 || s0.shape(0) != r.shape(0))
    throw py::value_error("pi_columns: thresholds and initial must be 1-D arrays of one length");
  BlockFilter F(fb, fa, where);
  const py::ssize_t n = u.shape(0), m = r.shape(0), nr = rows.shape(0);
  const int64_t* rr = checked_rows(rows, n, where);
  py::array_t<double> out({nr, m});
  double* o = out.mutable_data();
  const double* in = u.data();
  const double* th = r.data();
  {
    py::gil_scoped_release release;
    FlushSubnormals ftz;
    const int ord = F.order();
    std::vector<double> s(s0.data(), s0.data() + m), z(static_cast<size_t>(m) * std::max(ord, 1), 0.0),
        tmp(std::max(ord, 1));
    std::vector<double> wu(std::max(ord, 1));
    auto advance = [&](py::ssize_t k) {  // the plays at sample k
      const double x = in[k];
      if (std::isfinite(x))
        for (py::ssize_t i = 0; i < m; ++i) s[i] = std::min(std::max(s[i], x - th[i]), x + th[i]);
    };
    py::ssize_t cur = 0;  // s: the plays at sample cur; z: the states before cur
    if (nr) advance(0);
    for (py::ssize_t q = 0; q < nr; ++q) {
      const py::ssize_t target = rr[q];
      while (cur < target) {
        const py::ssize_t end = ord > 0 ? std::min<py::ssize_t>(target, cur + F.max_block()) : target;
        if (ord == 0) {
          for (py::ssize_t k = cur + 1; k <= end; ++k) advance(k);
          cur = end;
          break;
        }
        // inputs of the block: s at cur .. end-1; the plays move at samples cur+1 .. end-1
        double umin = INFINITY, umax = -INFINITY;
        bool finite = std::isfinite(in[cur]), rising = true, falling = true;
        for (py::ssize_t k = cur + 1; k < end; ++k) {
          if (std::isfinite(in[k])) {
            umin = std::min(umin, in[k]), umax = std::max(umax, in[k]);
          } else {
            finite = false;
          }
          rising = rising && in[k] >= in[k - 1];
          falling = falling && in[k] <= in[k - 1];
        }
        const int g = static_cast<int>(end - cur);
        bool driven = false;  // wu: the state that u alone drives from rest over the block
        for (py::ssize_t i = 0; i < m; ++i) {
          double* zi = &z[static_cast<size_t>(i) * ord];
          if (umin > umax || (umax - th[i] <= s[i] && s[i] <= umin + th[i])) {
            F.jump(zi, s[i], g, tmp.data());  // held
            continue;
          }
          // engaged throughout with a monotone input: s[k] = u[k] -+ r exactly (max(s, u - r) = u - r while
          // u rises from s + r), so by linearity A^g z + wu -+ r (sum A^i B)
          const double sign = !(th[i] >= 0.0) ? 0.0
                              : (finite && rising && s[i] == in[cur] - th[i]) ? -1.0
                              : (finite && falling && s[i] == in[cur] + th[i]) ? 1.0 : 0.0;
          if (sign != 0.0) {
            if (!driven) {
              std::fill(wu.begin(), wu.end(), 0.0);
              for (py::ssize_t k = cur; k < end; ++k) F.step(wu.data(), in[k], tmp.data());
              driven = true;
            }
            F.jump(zi, sign * th[i], g, tmp.data());
            for (int l = 0; l < ord; ++l) zi[l] += wu[l];
            s[i] = in[end - 1] + sign * th[i];
            continue;
          }
          double si = s[i];
          F.step(zi, si, tmp.data());
          for (py::ssize_t k = cur + 1; k < end; ++k) {
            const double x = in[k];
            if (std::isfinite(x)) si = std::min(std::max(si, x - th[i]), x + th[i]);
            F.step(zi, si, tmp.data());
          }
          s[i] = si;
        }
        cur = end;
        advance(cur);
      }
      double* oq = o + q * m;
      if (ord == 0) {
        for (py::ssize_t i = 0; i < m; ++i) oq[i] = F.output(nullptr, s[i]);
      } else {
        for (py::ssize_t i = 0; i < m; ++i) oq[i] = F.output(&z[static_cast<size_t>(i) * ord], s[i]);
      }
    }
  }
  flush_tiny(out.mutable_data(), out.size());
  return out;
}

// ------------------------------------------------------------------------------------------------
// The polynomial columns of the asymmetric PI: u^p for each power p, each through the filter (b, a) from
// rest, at the rows (the input moves every sample: stepped, in D's balanced realisation).
py::array_t<double> poly_columns(const Array& u, const py::array_t<int, py::array::c_style | py::array::forcecast>& powers,
                                 const Array& fb, const Array& fa, const Rows& rows) {
  const char* where = "poly_columns";
  if (u.ndim() != 1) throw py::value_error("poly_columns: u must be a 1-D array");
  if (powers.ndim() != 1) throw py::value_error("poly_columns: powers must be a 1-D array");
  BlockFilter F(fb, fa, where);
  const py::ssize_t n = u.shape(0), m = powers.shape(0), nr = rows.shape(0);
  const int64_t* rr = checked_rows(rows, n, where);
  const int* pw = powers.data();
  for (py::ssize_t i = 0; i < m; ++i)
    if (pw[i] < 0) throw py::value_error("poly_columns: powers must be >= 0");
  py::array_t<double> out({nr, m});
  double* o = out.mutable_data();
  const double* in = u.data();
  {
    py::gil_scoped_release release;
    FlushSubnormals ftz;
    const int ord = F.order();
    std::vector<double> z(static_cast<size_t>(m) * std::max(ord, 1), 0.0), tmp(std::max(ord, 1)), x(m);
    py::ssize_t q = 0;
    const py::ssize_t last = nr ? rr[nr - 1] : -1;
    for (py::ssize_t k = 0; k <= last; ++k) {
      for (py::ssize_t i = 0; i < m; ++i) {
        double v = 1.0;
        for (int e = 0; e < pw[i]; ++e) v *= in[k];
        x[i] = v;
      }
      if (k == rr[q]) {
        for (py::ssize_t i = 0; i < m; ++i) o[q * m + i] = F.output(&z[static_cast<size_t>(i) * ord], x[i]);
        ++q;
      }
      for (py::ssize_t i = 0; i < m && ord > 0; ++i) F.step(&z[static_cast<size_t>(i) * ord], x[i], tmp.data());
    }
  }
  flush_tiny(out.mutable_data(), out.size());
  return out;
}

// ------------------------------------------------------------------------------------------------
// The PI operator's output over a log (piezo_uio.hysteresis.play.PIOperator): g[k] = sum_i w_i s_i[k] with
// the plays of Eq. 6 from the states initial (a non-finite u[k] holds every play), and the plays' final
// states; without the (N, n) array of every play output.
py::tuple play_sum(const Array& u, const Array& r, const Array& w, const Array& s0) {
  if (u.ndim() != 1) throw py::value_error("play_sum: u must be a 1-D array");
  if (r.ndim() != 1 || w.ndim() != 1 || s0.ndim() != 1 || w.shape(0) != r.shape(0) || s0.shape(0) != r.shape(0))
    throw py::value_error("play_sum: thresholds, weights and initial must be 1-D arrays of one length");
  const py::ssize_t n = u.shape(0), m = r.shape(0);
  py::array_t<double> g(n), state(m);
  double* o = g.mutable_data();
  double* st = state.mutable_data();
  const double *in = u.data(), *th = r.data(), *ww = w.data();
  {
    py::gil_scoped_release release;
    std::vector<double> s(s0.data(), s0.data() + m);
    for (py::ssize_t k = 0; k < n; ++k) {
      const double x = in[k];
      double y = 0.0;
      if (std::isfinite(x)) {
        for (py::ssize_t i = 0; i < m; ++i) {
          s[i] = std::min(std::max(s[i], x - th[i]), x + th[i]);
          y += ww[i] * s[i];
        }
      } else {
        for (py::ssize_t i = 0; i < m; ++i) y += ww[i] * s[i];
      }
      o[k] = y;
    }
    std::copy(s.begin(), s.end(), st);
  }
  return py::make_tuple(g, state);
}

// ------------------------------------------------------------------------------------------------
// The first sample of u from which every play of thresholds r has forgotten its initial state: the plays
// from -1e300 and from +1e300 agree there (and from then on: one recursion), or len(u).
py::ssize_t play_forget_sample(const Array& u, const Array& r) {
  if (u.ndim() != 1) throw py::value_error("play_forget_sample: u must be a 1-D array");
  if (r.ndim() != 1) throw py::value_error("play_forget_sample: thresholds must be a 1-D array");
  const py::ssize_t n = u.shape(0), m = r.shape(0);
  const double* in = u.data();
  const double* th = r.data();
  py::gil_scoped_release release;
  std::vector<double> lo(m, -1e300), hi(m, 1e300);
  py::ssize_t apart = m;  // plays whose two states differ
  for (py::ssize_t k = 0; k < n; ++k) {
    const double x = in[k];
    if (std::isfinite(x)) {
      apart = 0;
      for (py::ssize_t i = 0; i < m; ++i) {
        lo[i] = std::min(std::max(lo[i], x - th[i]), x + th[i]);
        hi[i] = std::min(std::max(hi[i], x - th[i]), x + th[i]);
        apart += lo[i] != hi[i];
      }
    }
    if (apart == 0) return k;
  }
  return n;
}

}  // namespace

void init_fit_kernels(py::module_& m) {
  m.def("everett_moving_columns", &everett_moving_columns, py::arg("a"), py::arg("b"), py::arg("sign"),
        py::arg("edges"), py::arg("filter_b"), py::arg("filter_a"), py::arg("rows"), py::arg("level") = py::none(),
        py::arg("frozen") = py::none(), py::arg("input") = py::none(),
        "The moving part of the everett fit's columns: sign[k] times the cell fractions of E(a[k], b[k])\n"
        "(cells in numpy's tril_indices order), plus frozen[level[k]] when given (the frozen part of F - F_0 per\n"
        "cell, piecewise constant), each through the filter (b, a) from rest, at the rows; with input, one more\n"
        "column: the input through the filter at the rows\n"
        "(scipy.signal.lfilter's numbers to rounding).");
  m.def("pi_columns", &pi_columns, py::arg("u"), py::arg("thresholds"), py::arg("initial"), py::arg("filter_b"),
        py::arg("filter_a"), py::arg("rows"),
        "The PI fit's columns (len(rows), n): the play outputs of Eq. 6 from the states initial (a non-finite\n"
        "u[k] holds every play), each through the filter (b, a) from rest, at the rows (lfilter's numbers\n"
        "to rounding).");
  m.def("poly_columns", &poly_columns, py::arg("u"), py::arg("powers"), py::arg("filter_b"), py::arg("filter_a"),
        py::arg("rows"),
        "The asymmetric PI's polynomial columns (len(rows), len(powers)): u^p through the filter (b, a) from\n"
        "rest, at the rows (lfilter's numbers to rounding).");
  m.def("play_sum", &play_sum, py::arg("u"), py::arg("thresholds"), py::arg("weights"), py::arg("initial"),
        "(g (N,), final states (n,)): the PI output sum_i w_i s_i[k] of the plays of Eq. 6 from the states\n"
        "initial (a non-finite u[k] holds every play), without the (N, n) play outputs.");
  m.def("play_forget_sample", &play_forget_sample, py::arg("u"), py::arg("thresholds"),
        "The first sample of u from which the plays of these thresholds no longer depend on their initial\n"
        "state (those from -1e300 and from +1e300 agree), or len(u).");
}

}  // namespace piezo_uio_bindings
