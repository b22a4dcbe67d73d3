// piezo_uio._core: the thin pybind11 module over the header-only core. Exactly the instantiations a
// firmware build uses (paper sizes, double and float) plus a dynamic-size fallback for other model
// orders, and batch calls that loop in C++ over numpy arrays (GIL released).
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <piezo_uio/piezo_uio.hpp>

#include "csvparse.hpp"
#include "outbuf.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace py = pybind11;
namespace pu = piezo_uio;

namespace {

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;
using PIParamsList = std::vector<std::pair<Eigen::VectorXd, Eigen::VectorXd>>;
constexpr const char* kKeys[4] = {"yy", "yz", "zy", "zz"};

void check(pu::ConfigStatus s, const std::string& what) {
  if (s != pu::ConfigStatus::Ok) throw py::value_error(what + ": " + pu::to_string(s));
}

const double* rows_of(const Array& a, py::ssize_t cols, const char* name, py::ssize_t rows = -1) {
  if (a.ndim() != 2 || a.shape(1) != cols || (rows >= 0 && a.shape(0) != rows))
    throw py::value_error(std::string(name) + ": expected an array of shape (N, " + std::to_string(cols) +
                          ")" + (rows >= 0 ? " with N = " + std::to_string(rows) : std::string()) +
                          ", got ndim " + std::to_string(a.ndim()));
  return a.data();
}

// Inputs of any strides (numpy views of a log block, e.g. columns of an (n, 7) array): no copy.
using StridedArray = py::array_t<double, py::array::forcecast>;

void check_rows(const StridedArray& a, py::ssize_t cols, const char* name, py::ssize_t rows) {
  if (a.ndim() != 2 || a.shape(1) != cols || a.shape(0) != rows)
    throw py::value_error(std::string(name) + ": expected an array of shape (" + std::to_string(rows) + ", " +
                          std::to_string(cols) + ")");
}


// Nonzero when x is not finite (inf or NaN): its exponent bits all set.
inline std::uint64_t nonfinite_bits(double x) noexcept {
  std::uint64_t b;
  std::memcpy(&b, &x, sizeof b);
  return (b & 0x7ff0000000000000ULL) == 0x7ff0000000000000ULL;
}

// One pass over a log block for the reader's checks (piezo_uio.logs.reader.LogReader): the smallest and
// largest sample interval within the block (inf / -inf for one sample; NaN when an interval is not a
// number, i.e. some t is NaN or two are infinite), whether U, delta and F are all finite, and the
// smallest and largest voltage. The detailed (rare) paths that locate an error stay in numpy.
py::tuple block_summary(const StridedArray& t, const StridedArray& u, const StridedArray& delta,
                        const py::object& f_obj) {
  if (t.ndim() != 1) throw py::value_error("t: expected a 1-D array");
  const py::ssize_t n = t.shape(0);
  check_rows(u, 2, "U", n);
  check_rows(delta, 2, "delta", n);
  const bool has_f = !f_obj.is_none();
  StridedArray f;  // (an empty array when F is None)
  if (has_f) {
    f = f_obj.cast<StridedArray>();
    check_rows(f, 2, "F", n);
  }
  const auto T = t.unchecked<1>();
  const auto Uu = u.unchecked<2>();
  const auto Dd = delta.unchecked<2>();
  // Four interleaved lanes (samples k = 4i + lane) so that the running minima and maxima are four short
  // chains instead of one long one; a non-finite value is flagged by its exponent bits, ORed together
  // (exact, one-cycle chains). Minima and maxima of numbers do not depend on the order: the result is
  // the one of a single running pass (up to the sign of a zero, which no caller distinguishes).
  double dmin[4], dmax[4], umin[4], umax[4];
  std::uint64_t bad_d = 0, bad_u = 0, bad_delta = 0, bad_f = 0;
  for (int j = 0; j < 4; ++j) {
    dmin[j] = umin[j] = INFINITY;
    dmax[j] = umax[j] = -INFINITY;
  }
  {
    py::gil_scoped_release release;
    const double* fp = has_f ? f.data() : nullptr;
    const py::ssize_t fs0 = has_f ? f.strides(0) / 8 : 0, fs1 = has_f ? f.strides(1) / 8 : 0;
    auto sample = [&](py::ssize_t k, int j) {
      if (k > 0) {
        const double d = T(k) - T(k - 1);
        bad_d |= nonfinite_bits(d);
        dmin[j] = std::min(dmin[j], d);
        dmax[j] = std::max(dmax[j], d);
      }
      const double a = Uu(k, 0), b = Uu(k, 1), y = Dd(k, 0), z = Dd(k, 1);
      bad_u |= nonfinite_bits(a) | nonfinite_bits(b);
      bad_delta |= nonfinite_bits(y) | nonfinite_bits(z);
      umin[j] = std::min(std::min(umin[j], a), b);  // (a NaN is skipped, on its own: it is flagged above)
      umax[j] = std::max(std::max(umax[j], a), b);
      if (fp) bad_f |= nonfinite_bits(fp[k * fs0]) | nonfinite_bits(fp[k * fs0 + fs1]);
    };
    py::ssize_t k = 0;
    for (; k + 4 <= n; k += 4) {
      sample(k, 0);
      sample(k + 1, 1);
      sample(k + 2, 2);
      sample(k + 3, 3);
    }
    for (int j = 0; k < n; ++k, ++j) sample(k, j);
  }
  // (a NaN never reaches the lanes' minima and maxima: std::min(m, NaN) is m)
  for (int j = 1; j < 4; ++j) {
    dmin[0] = std::min(dmin[0], dmin[j]);
    dmax[0] = std::max(dmax[0], dmax[j]);
    umin[0] = std::min(umin[0], umin[j]);
    umax[0] = std::max(umax[0], umax[j]);
  }
  const bool d_nan = bad_d != 0, fin_u = bad_u == 0, fin_d = bad_delta == 0, fin_f = bad_f == 0;
  double dlo = dmin[0], dhi = dmax[0];
  if (d_nan) dlo = dhi = NAN;
  return py::make_tuple(dlo, dhi, fin_u, fin_d, fin_f, umin[0], umax[0]);
}

// Per-axis sums of a force error over the samples given to add (those with a finite error count):
// count, sum of squares and max |error|, as piezo_uio.pipeline.estimate.ErrorAccumulator keeps them.
struct ErrorSums {
  double cnt[2] = {0, 0}, sq[2] = {0, 0}, mx[2] = {0, 0};
  void add(int j, double d) noexcept {
    if (!std::isfinite(d)) return;
    cnt[j] += 1;
    sq[j] += d * d;
    mx[j] = std::max(mx[j], std::fabs(d));
  }
  void merge(const ErrorSums& o) noexcept { merge_into(cnt, sq, mx, o); }
  //! Adds these sums into a flat [count y, count z, sum sq y, sum sq z, max y, max z].
  void add_to(double* flat) const noexcept { merge_into(flat, flat + 2, flat + 4, *this); }

 private:
  static void merge_into(double* c, double* q, double* m, const ErrorSums& o) noexcept {
    for (int j = 0; j < 2; ++j) {
      c[j] += o.cnt[j];
      q[j] += o.sq[j];
      m[j] = std::max(m[j], o.mx[j]);
    }
  }
};

// ErrorSums of est - ref over the rows where valid[k] != 0: (count (2,), sum of squares (2,), max (2,)).
// One pass over strided views (no temporaries); summed in blocks of 1024 (pairwise-like accuracy on long
// logs).
py::tuple error_sums(const StridedArray& ref, const StridedArray& est,
                     const py::array_t<std::uint8_t, py::array::forcecast>& valid) {
  if (ref.ndim() != 2 || ref.shape(1) != 2) throw py::value_error("F: expected an (N, 2) array");
  const py::ssize_t n = ref.shape(0);
  check_rows(est, 2, "F_hat", n);
  if (valid.ndim() != 1 || valid.shape(0) != n) throw py::value_error("valid: expected one flag per row");
  const auto R = ref.unchecked<2>();
  const auto E = est.unchecked<2>();
  const auto V = valid.unchecked<1>();
  ErrorSums total;
  {
    py::gil_scoped_release release;
    for (py::ssize_t s = 0; s < n; s += 1024) {
      ErrorSums part;
      for (py::ssize_t k = s, e = std::min(n, s + 1024); k < e; ++k)
        if (V(k))
          for (int j = 0; j < 2; ++j) part.add(j, E(k, j) - R(k, j));
      total.merge(part);
    }
  }
  return py::make_tuple(py::make_tuple(total.cnt[0], total.cnt[1]), py::make_tuple(total.sq[0], total.sq[1]),
                        py::make_tuple(total.mx[0], total.mx[1]));
}

template <typename Hyst>
void configure_pis(Hyst& h, const PIParamsList& pis) {
  if (pis.size() != 4) throw py::value_error("hysteresis: expected 4 (thresholds, weights) pairs (yy, yz, zy, zz)");
  for (int t = 0; t < 4; ++t) check(h.configure(t, pis[t].first, pis[t].second), std::string("hysteresis.") + kKeys[t]);
}

// ------------------------------------------------------------------------------------------------
// The general front end (model file version 2, docs/hysteresis.md): per transfer a dict
//   {"kind": "pi" | "api" | "preisach" | "everett", thresholds / weights / poly / edges, "creep": {...} or absent}
// (a dict without "kind" is a classical PI, as in version 1). piezo_uio.runtime.front_end validates the model
// file's entries with detailed messages first; this is the last check (sizes, values, kinds).
using FrontEndDyn = pu::FrontEnd<double, Eigen::Dynamic, Eigen::Dynamic, pu::kMaxCreepModes>;

Eigen::VectorXd dict_vector(const py::dict& d, const char* key, const std::string& where, bool required = true) {
  if (!d.contains(key)) {
    if (!required) return Eigen::VectorXd(0);
    throw py::value_error(where + "." + key + ": missing");
  }
  try {
    auto a = py::cast<Array>(d[key]);
    if (a.ndim() != 1) throw py::value_error("");
    return Eigen::Map<const Eigen::VectorXd>(a.data(), a.size());
  } catch (const py::error_already_set&) {
  } catch (const py::cast_error&) {
  } catch (const py::value_error&) {
  }
  throw py::value_error(where + "." + key + ": expected a list of numbers");
}

template <typename FE>
void configure_front_end(FE& fe, const py::sequence& transfers, double ts) {
  if (py::len(transfers) != 4)
    throw py::value_error("hysteresis: expected 4 transfer dicts (yy, yz, zy, zz), got " +
                          std::to_string(py::len(transfers)));
  for (int t = 0; t < 4; ++t) {
    const std::string where = std::string("hysteresis.") + kKeys[t];
    py::object item = transfers[static_cast<std::size_t>(t)];
    if (!py::isinstance<py::dict>(item)) throw py::value_error(where + ": expected a dict");
    const py::dict d = item.cast<py::dict>();
    const std::string kind = d.contains("kind") ? py::str(d["kind"]).cast<std::string>() : std::string("pi");
    if (kind == "pi") {
      check(fe.configure_pi(t, dict_vector(d, "thresholds", where), dict_vector(d, "weights", where)), where + " (pi)");
    } else if (kind == "api") {
      check(fe.configure_api(t, dict_vector(d, "thresholds", where), dict_vector(d, "weights", where),
                             dict_vector(d, "poly", where, false)),
            where + " (api)");
    } else if (kind == "preisach") {
      const double linear = d.contains("linear") ? py::float_(d["linear"]).cast<double>() : 0.0;
      check(fe.configure_preisach(t, dict_vector(d, "edges", where), dict_vector(d, "weights", where), linear),
            where + " (preisach)");
    } else if (kind == "everett") {
      const double linear = d.contains("linear") ? py::float_(d["linear"]).cast<double>() : 0.0;
      check(fe.configure_everett(t, dict_vector(d, "edges", where), dict_vector(d, "weights", where), linear),
            where + " (everett)");
    } else {
      throw py::value_error(where + ".kind: expected 'pi', 'api', 'preisach' or 'everett', got '" + kind + "'");
    }
    Eigen::VectorXd tau(0), gains(0);
    if (d.contains("creep") && !d["creep"].is_none()) {
      if (!py::isinstance<py::dict>(d["creep"])) throw py::value_error(where + ".creep: expected a dict");
      const py::dict c = d["creep"].cast<py::dict>();
      tau = dict_vector(c, "time_constants", where + ".creep");
      gains = dict_vector(c, "gains", where + ".creep");
    }
    check(fe.configure_creep(t, tau, gains, ts), where + ".creep");
  }
  fe.reset();
}

const char* kind_name(pu::HysteresisKind k) {
  switch (k) {
    case pu::HysteresisKind::PI: return "pi";
    case pu::HysteresisKind::API: return "api";
    case pu::HysteresisKind::Preisach: return "preisach";
    case pu::HysteresisKind::Everett: return "everett";
    case pu::HysteresisKind::None: break;
  }
  return "none";
}

FrontEndDyn make_front_end(const py::sequence& transfers, double ts) {
  FrontEndDyn fe;
  configure_front_end(fe, transfers, ts);
  return fe;
}

py::array_t<double> run_front_end(FrontEndDyn& fe, const Array& u) {
  const py::ssize_t n = u.ndim() == 2 ? u.shape(0) : -1;
  const double* U = rows_of(u, 2, "U");
  py::array_t<double> out({n, py::ssize_t(4)});
  double* o = out.mutable_data();
  {
    py::gil_scoped_release release;
    for (py::ssize_t k = 0; k < n; ++k) {
      const auto& g = fe.step(U[2 * k], U[2 * k + 1]);
      for (int t = 0; t < 4; ++t) o[4 * k + t] = g(t);
    }
  }
  return out;
}

// ------------------------------------------------------------------------------------------------
using PIdyn = pu::PrandtlIshlinskii<double, Eigen::Dynamic>;

PIdyn make_pi(const Eigen::VectorXd& thresholds, const Eigen::VectorXd& weights) {
  PIdyn pi;
  check(pi.configure(thresholds, weights), "PrandtlIshlinskii(thresholds, weights)");
  return pi;
}

PIdyn inverse_of(const PIdyn& fwd) {
  PIdyn inv;
  check(pu::make_inverse(fwd, inv), "PrandtlIshlinskii.inverse()");
  return inv;
}

py::array_t<double> run_pi(PIdyn& pi, const Array& u) {
  if (u.ndim() != 1) throw py::value_error("u: expected a 1-D array");
  py::array_t<double> out(u.shape(0));
  const double* in = u.data();
  double* o = out.mutable_data();
  const py::ssize_t n = u.shape(0);
  {
    py::gil_scoped_release release;
    for (py::ssize_t k = 0; k < n; ++k) o[k] = pi.step(in[k]);
  }
  return out;
}


// ------------------------------------------------------------------------------------------------
// Estimate CSV formatting: namespace csvfmt (rounded(), pow10()).
#include "csvfmt.hpp"

const double* cols_of(const Array& a, py::ssize_t n, py::ssize_t* cols, const char* name) {
  if (a.ndim() == 1 && a.shape(0) == n) {
    *cols = 1;
  } else if (a.ndim() == 2 && a.shape(0) == n) {
    *cols = a.shape(1);
  } else {
    throw py::value_error(std::string(name) + ": expected " + std::to_string(n) + " rows");
  }
  return a.data();
}

// Formats n rows in parallel (the GIL released): emit(k, out) writes row k at out and returns the end.
// row_max bounds one row's text. Thread p writes its rows at bufs[p]. Two kinds of result:
//  - out is None: a list of bytes objects (one per thread) to concatenate (fresh memory each call);
//  - out is a writeable byte buffer (a reused bytearray: no page faults for new memory) of at least
//    format_capacity(n, row_max, threads) bytes: a list of (offset, length) pairs of the text in it.
inline int format_threads(py::ssize_t n, int threads) {
  return static_cast<int>(std::max<py::ssize_t>(1, std::min<py::ssize_t>(threads, n / 20000 + 1)));
}
inline py::ssize_t format_capacity(py::ssize_t n, py::ssize_t row_max, int threads) {
  return n * row_max + 64 * format_threads(n, threads);
}

template <typename Emit>
py::list format_rows_parallel(py::ssize_t n, py::ssize_t row_max, int threads, const Emit& emit,
                              const py::object& out_obj = py::none()) {
  const int nthreads = format_threads(n, threads);
  std::vector<PyObject*> objs(nthreads, nullptr);
  std::vector<py::ssize_t> used(nthreads, 0), offset(nthreads, 0);
  std::vector<char*> bufs(nthreads);
  py::buffer_info out_info;
  if (out_obj.is_none()) {
    for (int p = 0; p < nthreads; ++p) {
      const py::ssize_t rows = n * (p + 1) / nthreads - n * p / nthreads;
      // an upper bound of the text; the pages beyond the text are never touched, and the objects are
      // shrunk to the text afterwards
      objs[p] = PyBytes_FromStringAndSize(nullptr, rows * row_max + 64);
      if (!objs[p]) {
        for (auto* o : objs) Py_XDECREF(o);
        throw py::error_already_set();
      }
      bufs[p] = PyBytes_AS_STRING(objs[p]);
    }
  } else {
    out_info = py::reinterpret_borrow<py::buffer>(out_obj).request(true);  // writeable, or BufferError
    const py::ssize_t need = format_capacity(n, row_max, threads);
    if (out_info.itemsize != 1 || out_info.ndim != 1 || out_info.size < need)
      throw py::value_error("out: expected a writeable byte buffer of at least " + std::to_string(need) +
                            " bytes (format_capacity)");
    char* base = static_cast<char*>(out_info.ptr);
    for (int p = 0; p < nthreads; ++p) {
      offset[p] = (n * p / nthreads) * row_max + 64 * p;
      bufs[p] = base + offset[p];
    }
  }
  {
    py::gil_scoped_release release;
    (void)csvfmt::pow10();
    auto work = [&](int p) {
      char* o = bufs[p];
      for (py::ssize_t k = n * p / nthreads, end = n * (p + 1) / nthreads; k < end; ++k) o = emit(k, o);
      used[p] = o - bufs[p];
    };
    if (nthreads == 1) {
      work(0);
    } else {
      std::vector<std::thread> pool;
      for (int p = 1; p < nthreads; ++p) pool.emplace_back(work, p);
      work(0);
      for (auto& th : pool) th.join();
    }
  }
  py::list out;
  if (!out_obj.is_none()) {
    for (int p = 0; p < nthreads; ++p) out.append(py::make_tuple(offset[p], used[p]));
    return out;
  }
  for (int p = 0; p < nthreads; ++p) {
    if (_PyBytes_Resize(&objs[p], used[p]) != 0) {
      for (int q = p + 1; q < nthreads; ++q) Py_XDECREF(objs[q]);
      throw py::error_already_set();
    }
    out.append(py::reinterpret_steal<py::bytes>(objs[p]));
  }
  return out;
}

void check_digits(int t_digits, int digits) {
  if (t_digits < 1 || t_digits > 12 || digits < 1 || digits > 12)
    throw py::value_error("digits must be 1..12 (numpy's log10 decides more digits near powers of ten)");
}

// Rows "t,<blocks...>,valid\n": t with t_digits, every block column with digits, valid as 0/1. Returns a
// list of bytes objects (one per thread; their concatenation is the text).
py::list format_estimate_csv(const Array& t, const std::vector<Array>& blocks,
                             const py::array_t<std::uint8_t, py::array::c_style | py::array::forcecast>& valid,
                             int t_digits, int digits, int threads) {
  if (t.ndim() != 1) throw py::value_error("t: expected a 1-D array");
  check_digits(t_digits, digits);
  const py::ssize_t n = t.shape(0);
  if (valid.ndim() != 1 || valid.shape(0) != n) throw py::value_error("valid: expected one flag per row");
  std::vector<const double*> ptr;
  std::vector<py::ssize_t> width;
  py::ssize_t ncols = 0;
  for (const auto& b : blocks) {
    py::ssize_t c = 0;
    ptr.push_back(cols_of(b, n, &c, "block"));
    width.push_back(c);
    ncols += c;
  }
  const double* T = t.data();
  const std::uint8_t* V = valid.data();
  // at most 26 characters per value and separator
  return format_rows_parallel(n, 26 * (ncols + 1) + 3, threads, [&](py::ssize_t k, char* o) {
    o = csvfmt::rounded(o, T[k], t_digits);
    for (std::size_t j = 0; j < ptr.size(); ++j) {
      const double* row = ptr[j] + k * width[j];
      for (py::ssize_t i = 0; i < width[j]; ++i) {
        *o++ = ',';
        o = csvfmt::rounded(o, row[i], digits);
      }
    }
    *o++ = ',';
    *o++ = V[k] ? '1' : '0';
    *o++ = '\n';
    return o;
  });
}

// One row of k columns [t, values..., valid]: at most 26 characters per value and separator.
inline py::ssize_t estimate_row_max(py::ssize_t k) { return 26 * k + 3; }

// Rows of an (n, k) array [t, values..., valid] as CSV: t with t_digits, values with digits, the last column
// as the flag 0 / 1 (nonzero = 1). A list of bytes objects (one per thread) to be concatenated, or, with
// out, (offset, length) parts in it (format_rows_parallel).

py::list format_estimate_rows(const Array& rows, int t_digits, int digits, int threads, const py::object& out) {
  if (rows.ndim() != 2 || rows.shape(1) < 2) throw py::value_error("rows: expected an (n, k >= 2) array");
  check_digits(t_digits, digits);
  const py::ssize_t n = rows.shape(0), k = rows.shape(1);
  const double* R = rows.data();
  return format_rows_parallel(n, estimate_row_max(k), threads, [=](py::ssize_t i, char* o) {  // by value: the
    // text stores (char*) may alias anything, captured references would be reloaded after each one
    const double* row = R + i * k;
    o = csvfmt::rounded(o, row[0], t_digits);
    for (py::ssize_t j = 1; j < k - 1; ++j) {
      *o++ = ',';
      o = csvfmt::rounded(o, row[j], digits);
    }
    *o++ = ',';
    *o++ = row[k - 1] != 0 ? '1' : '0';
    *o++ = '\n';
    return o;
  }, out);
}

// ------------------------------------------------------------------------------------------------
// General = false: the classical PI matrix, hysteresis = 4 (thresholds, weights) pairs; true: the general
// front end, hysteresis = 4 transfer dicts (configure_front_end) and Ts.
template <typename Scalar, typename P, bool General>
void bind_plant(py::module_& m, const char* name) {
  py::class_<P> cls(m, name, "2-DoF plant of Eq. 1 (discrete, exact ZOH): see piezo_uio.Plant");
  if constexpr (General) {
    cls.def(py::init([](const Eigen::MatrixXd& ad, const Eigen::MatrixXd& bd, const Eigen::MatrixXd& c,
                        const Eigen::MatrixXd& e, const py::sequence& transfers, double ts) {
              P p;
              check(p.configure(ad, bd, c, e), "Plant(Ad, Bd, C, E)");
              configure_front_end(p.hysteresis(), transfers, ts);
              p.reset();
              return p;
            }),
            py::arg("Ad"), py::arg("Bd"), py::arg("C"), py::arg("E"), py::arg("hysteresis"), py::arg("Ts"));
  } else {
    cls.def(py::init([](const Eigen::MatrixXd& ad, const Eigen::MatrixXd& bd, const Eigen::MatrixXd& c,
                        const Eigen::MatrixXd& e, const PIParamsList& pis) {
              P p;
              check(p.configure(ad, bd, c, e), "Plant(Ad, Bd, C, E)");
              configure_pis(p.hysteresis(), pis);
              p.reset();
              return p;
            }),
            py::arg("Ad"), py::arg("Bd"), py::arg("C"), py::arg("E"), py::arg("hysteresis"));
  }
  cls.def("step",
           [](P& p, double uy, double uz, double fy, double fz) {
             const int s = static_cast<int>(p.step(static_cast<Scalar>(uy), static_cast<Scalar>(uz),
                                                   static_cast<Scalar>(fy), static_cast<Scalar>(fz)));
             const auto& d = p.displacement();
             return py::make_tuple(static_cast<double>(d(0)), static_cast<double>(d(1)), s);
           },
           py::arg("Uy"), py::arg("Uz"), py::arg("Fy") = 0.0, py::arg("Fz") = 0.0,
           "One sample: returns (y, z, status) [um].")
      .def("simulate",
           [](P& p, const Array& u, py::object f_obj) {
             const py::ssize_t n = u.ndim() == 2 ? u.shape(0) : -1;
             const double* U = rows_of(u, 2, "U");
             Array f;
             const double* F = nullptr;
             if (!f_obj.is_none()) {
               f = f_obj.cast<Array>();
               F = rows_of(f, 2, "F", n);
             }
             py::array_t<double> out({n, py::ssize_t(2)});
             py::array_t<std::uint8_t> status(n);
             double* o = out.mutable_data();
             std::uint8_t* st = status.mutable_data();
             {
               py::gil_scoped_release release;
               for (py::ssize_t k = 0; k < n; ++k) {
                 const Scalar fy = F ? static_cast<Scalar>(F[2 * k]) : Scalar(0);
                 const Scalar fz = F ? static_cast<Scalar>(F[2 * k + 1]) : Scalar(0);
                 st[k] = static_cast<std::uint8_t>(
                     p.step(static_cast<Scalar>(U[2 * k]), static_cast<Scalar>(U[2 * k + 1]), fy, fz));
                 o[2 * k] = static_cast<double>(p.displacement()(0));
                 o[2 * k + 1] = static_cast<double>(p.displacement()(1));
               }
             }
             return py::make_tuple(out, status);
           },
           py::arg("U"), py::arg("F") = py::none(),
           "Batch: U (N, 2) [V], F (N, 2) [mN] or None -> (delta (N, 2) [um], status (N,) uint8).")
      .def("reset", &P::reset)
      .def_property_readonly("state", [](const P& p) { return Eigen::VectorXd(p.state().template cast<double>()); })
      .def_property_readonly("gamma", [](const P& p) { return Eigen::Vector4d(p.gamma().template cast<double>()); })
      .def_property_readonly("order", [](const P& p) { return p.dynamics().order(); });
}

// ------------------------------------------------------------------------------------------------
// General: as bind_plant.
template <typename Scalar, typename O, bool General>
void bind_observer(py::module_& m, const char* name) {
  py::class_<O> cls(m, name, "Observer runtime (see piezo_uio.Estimator)");
  if constexpr (General) {
    cls.def(py::init([](const Eigen::MatrixXd& ao, const Eigen::MatrixXd& bo, const Eigen::MatrixXd& co,
                        const Eigen::MatrixXd& d_o, const Eigen::MatrixXd& cp, const Eigen::MatrixXd& dp,
                        const py::sequence& transfers, double ts) {
              O o;
              check(o.configure(ao, bo, co, d_o, cp, dp), "Observer(Ao, Bo, Co, Do, Cp, Dp)");
              configure_front_end(o.hysteresis(), transfers, ts);
              o.reset();
              return o;
            }),
            py::arg("Ao"), py::arg("Bo"), py::arg("Co"), py::arg("Do"), py::arg("Cp"), py::arg("Dp"),
            py::arg("hysteresis"), py::arg("Ts"));
  } else {
    cls.def(py::init([](const Eigen::MatrixXd& ao, const Eigen::MatrixXd& bo, const Eigen::MatrixXd& co,
                        const Eigen::MatrixXd& d_o, const Eigen::MatrixXd& cp, const Eigen::MatrixXd& dp,
                        const PIParamsList& pis) {
              O o;
              check(o.configure(ao, bo, co, d_o, cp, dp), "Observer(Ao, Bo, Co, Do, Cp, Dp)");
              configure_pis(o.hysteresis(), pis);
              o.reset();
              return o;
            }),
            py::arg("Ao"), py::arg("Bo"), py::arg("Co"), py::arg("Do"), py::arg("Cp"), py::arg("Dp"),
            py::arg("hysteresis"));
  }
  cls.def("step",
           [](O& o, double uy, double uz, double y, double z) {
             return static_cast<int>(o.step(static_cast<Scalar>(uy), static_cast<Scalar>(uz),
                                            static_cast<Scalar>(y), static_cast<Scalar>(z)));
           },
           py::arg("Uy"), py::arg("Uz"), py::arg("y"), py::arg("z"), "One sample; returns the status flags.")
      .def_property_readonly("force", [](const O& o) { return Eigen::Vector2d(o.force().template cast<double>()); })
      .def_property_readonly("displacement",
                             [](const O& o) { return Eigen::Vector2d(o.displacement().template cast<double>()); })
      .def_property_readonly("state",
                             [](O& o) { return Eigen::VectorXd(o.state().head(o.model_order()).template cast<double>()); })
      .def_property_readonly("internal_state",
                             [](const O& o) { return Eigen::VectorXd(o.internal_state().template cast<double>()); })
      .def("run",
           [](O& o, const Array& u, const Array& delta, bool with_state) {
             const py::ssize_t n = u.ndim() == 2 ? u.shape(0) : -1;
             const double* U = rows_of(u, 2, "U");
             const double* D = rows_of(delta, 2, "delta", n);
             const py::ssize_t nx = with_state ? o.model_order() : 0;
             py::array_t<double> f({n, py::ssize_t(2)}), dh({n, py::ssize_t(2)}), x({n, nx});
             py::array_t<std::uint8_t> status(n);
             double* pf = f.mutable_data();
             double* pd = dh.mutable_data();
             double* px = x.mutable_data();
             std::uint8_t* st = status.mutable_data();
             {
               py::gil_scoped_release release;
               for (py::ssize_t k = 0; k < n; ++k) {
                 st[k] = static_cast<std::uint8_t>(o.step(static_cast<Scalar>(U[2 * k]), static_cast<Scalar>(U[2 * k + 1]),
                                                          static_cast<Scalar>(D[2 * k]), static_cast<Scalar>(D[2 * k + 1])));
                 const auto fk = o.force();
                 const auto dk = o.displacement();
                 pf[2 * k] = static_cast<double>(fk(0));
                 pf[2 * k + 1] = static_cast<double>(fk(1));
                 pd[2 * k] = static_cast<double>(dk(0));
                 pd[2 * k + 1] = static_cast<double>(dk(1));
                 if (nx > 0) {
                   const auto& xk = o.state();
                   for (py::ssize_t i = 0; i < nx; ++i) px[k * nx + i] = static_cast<double>(xk(i));
                 }
               }
             }
             return py::make_tuple(f, dh, x, status);
           },
           py::arg("U"), py::arg("delta"), py::arg("with_state") = true,
           "Batch: U (N, 2) [V], delta (N, 2) [um] -> (F_hat (N, 2), delta_hat (N, 2), x_hat (N, nx), "
           "status (N,) uint8). State carries over between calls (chunked logs).")
      .def("run_rows",
           [](O& o, const StridedArray& t, const StridedArray& u, const StridedArray& delta, bool with_state,
              py::object out_obj, py::object status_obj, py::object f_obj, py::object errors_obj) {
             if (t.ndim() != 1) throw py::value_error("t: expected a 1-D array");
             const py::ssize_t n = t.shape(0);
             check_rows(u, 2, "U", n);
             check_rows(delta, 2, "delta", n);
             // optional reference force: error sums accumulated while F_hat is at hand (no second pass)
             const bool with_f = !f_obj.is_none();
             StridedArray fref;
             double* err = nullptr;
             if (with_f) {
               fref = f_obj.cast<StridedArray>();
               check_rows(fref, 2, "F", n);
               if (!py::isinstance<py::array_t<double>>(errors_obj))
                 throw py::type_error("errors: expected a float64 array of 6 sums (with F)");
               auto e = py::reinterpret_borrow<py::array_t<double>>(errors_obj);
               if (e.ndim() != 1 || e.shape(0) != 6 || !(e.flags() & py::array::c_style) || !e.writeable())
                 throw py::value_error("errors: expected a writeable float64 array of shape (6,)");
               err = e.mutable_data();
             }
             const double* fp = with_f ? fref.data() : nullptr;
             const py::ssize_t fs0 = with_f ? fref.strides(0) / 8 : 0, fs1 = with_f ? fref.strides(1) / 8 : 0;
             const py::ssize_t nx = with_state ? o.model_order() : 0;
             const py::ssize_t w = 6 + nx;
             // the outputs: fresh arrays, or the first n rows of reusable buffers (no page faults: a fresh
             // block of a few 10 MB costs as much to fault in as the observer takes to fill it)
             const auto rows = outbuf::rows<double>(out_obj, n, w, "out");
             const auto status = outbuf::rows<std::uint8_t>(status_obj, n, 0, "status");
             double* r = rows.data;
             std::uint8_t* st = status.data;
             const auto T = t.unchecked<1>();
             const auto Uu = u.unchecked<2>();
             const auto Dd = delta.unchecked<2>();
             ErrorSums sums;
             {
               py::gil_scoped_release release;
               for (py::ssize_t k = 0; k < n; ++k, r += w) {
                 st[k] = static_cast<std::uint8_t>(o.step(static_cast<Scalar>(Uu(k, 0)), static_cast<Scalar>(Uu(k, 1)),
                                                          static_cast<Scalar>(Dd(k, 0)), static_cast<Scalar>(Dd(k, 1))));
                 const auto fk = o.force();
                 const auto dk = o.displacement();
                 r[0] = T(k);
                 r[1] = static_cast<double>(fk(0));
                 r[2] = static_cast<double>(fk(1));
                 r[3] = static_cast<double>(dk(0));
                 r[4] = static_cast<double>(dk(1));
                 if (nx > 0) {
                   const auto& xk = o.state();
                   for (py::ssize_t i = 0; i < nx; ++i) r[5 + i] = static_cast<double>(xk(i));
                 }
                 r[5 + nx] = st[k] == 0 ? 1.0 : 0.0;
                 if (fp != nullptr && st[k] == 0) {
                   sums.add(0, r[1] - fp[k * fs0]);
                   sums.add(1, r[2] - fp[k * fs0 + fs1]);
                 }
               }
             }
             if (err != nullptr) sums.add_to(err);  // this call's sums (one block) into the running ones
             return py::make_tuple(rows.array, status.array);
           },
           py::arg("t"), py::arg("U"), py::arg("delta"), py::arg("with_state") = true, py::arg("out") = py::none(),
           py::arg("status") = py::none(), py::arg("F") = py::none(), py::arg("errors") = py::none(),
           "Batch, as run (the same numbers), into the rows of the estimate output: t (N,), U (N, 2), delta (N, 2) "
           "(any strides) -> (rows (N, 6 + nx) = [t, F_hat, delta_hat, x_hat, valid (1.0 / 0.0)], status (N,) "
           "uint8). out / status: C-contiguous float64 (M >= N, 6 + nx) / uint8 (M >= N,) buffers to fill "
           "instead of new arrays (the returned arrays are then views of their first N rows). F (N, 2) (any "
           "strides) with errors (6,) float64: the per-axis error sums of error_sums over the valid rows are "
           "accumulated into errors = [count y, count z, sum sq y, sum sq z, max y, max z].")
      .def("reset", &O::reset)
      .def_property_readonly("internal_size", &O::internal_size)
      .def_property_readonly("model_order", &O::model_order);
}

}  // namespace

PYBIND11_MODULE(_core, m) {
  m.doc() = "piezo_uio compiled core: PI / Preisach / everett / creep front end, 2-DoF plant, observer runtime";
  m.attr("__version__") = PIEZO_UIO_VERSION;
  m.attr("PAPER_STATES") = pu::kPaperStates;
  m.attr("PAPER_HYSTERONS") = pu::kPaperHysterons;
  m.attr("PAPER_OBSERVER_STATES") = pu::kPaperObserverStates;
  m.attr("INPUT_LIMIT") = pu::kInputLimit;  // |U|, |y|, |z| beyond it: invalid like NaN (limits.INPUT_LIMIT)

  py::class_<PIdyn>(m, "PrandtlIshlinskii",
                    "Classical Prandtl-Ishlinskii operator (Eq. 7): Gamma(u)[k] = sum_i w_i play(u; r_i)[k],\n"
                    "play: s[k] = max(u[k] - r, min(u[k] + r, s[k-1])), s[-1] = 0.")
      .def(py::init(&make_pi), py::arg("thresholds"), py::arg("weights"))
      .def("step", &PIdyn::step, py::arg("u"), "One sample (a non-finite u holds the state).")
      .def("run", &run_pi, py::arg("u"), "Batch over a 1-D array (loop in C++); state carries over.")
      .def("reset", &PIdyn::reset)
      .def("inverse", &inverse_of, "The exact inverse operator (a classical PI), zero initial states.")
      .def("set_state",
           [](PIdyn& p, const Eigen::VectorXd& s) {
             if (!p.set_state(s)) throw py::value_error("state: expected " + std::to_string(p.size()) + " finite values");
           },
           py::arg("state"))
      .def_property_readonly("thresholds", [](const PIdyn& p) { return Eigen::VectorXd(p.thresholds()); })
      .def_property_readonly("weights", [](const PIdyn& p) { return Eigen::VectorXd(p.weights()); })
      .def_property_readonly("state", [](const PIdyn& p) { return Eigen::VectorXd(p.state()); })
      .def_property_readonly("output", &PIdyn::output)
      .def("__len__", [](const PIdyn& p) { return p.size(); })
      .def("__repr__", [](const PIdyn& p) { return "PrandtlIshlinskii(" + std::to_string(p.size()) + " hysterons)"; });

  m.def("InversePrandtlIshlinskii",
        [](const Eigen::VectorXd& thresholds, const Eigen::VectorXd& weights) { return inverse_of(make_pi(thresholds, weights)); },
        py::arg("thresholds"), py::arg("weights"),
        "The inverse (a PrandtlIshlinskii) of the PI with these thresholds and weights, for feedforward compensation.");

  m.def("format_estimate_csv", &format_estimate_csv, py::arg("t"), py::arg("blocks"), py::arg("valid"),
        py::arg("t_digits") = 12, py::arg("digits") = 9, py::arg("threads") = 2,
        "CSV rows 't,<block columns>,valid' as a list of bytes (to be concatenated): the text of logio.format_csv_block (values rounded to "
        "digits significant digits, t to t_digits, shortest form), formatted in C++ (GIL released, "
        "threads in parallel).");

  m.def("format_estimate_rows", &format_estimate_rows, py::arg("rows"), py::arg("t_digits") = 12,
        py::arg("digits") = 9, py::arg("threads") = 2, py::arg("out") = py::none(),
        "CSV of the rows [t, values..., valid] of an (n, k) array (as Observer.run_rows gives them): the text "
        "of format_estimate_csv, as a list of bytes to be concatenated, or, with out (a writeable byte buffer "
        "of at least estimate_rows_capacity(n, k, threads) bytes, e.g. a reused bytearray), written into out "
        "and returned as a list of (offset, length) parts in order.");
  m.def("estimate_rows_capacity",
        [](py::ssize_t n, py::ssize_t k, int threads) { return format_capacity(n, estimate_row_max(k), threads); },
        py::arg("n"), py::arg("k"), py::arg("threads") = 2,
        "Bytes format_estimate_rows needs in its out buffer for n rows of k columns.");

  m.def("block_summary", &block_summary, py::arg("t"), py::arg("U"), py::arg("delta"), py::arg("F"),
        "One pass over a log block: (min and max sample interval within it (NaN if one is not a number), U all "
        "finite, delta all finite, F all finite (True when F is None), min U, max U).");
  m.def("error_sums", &error_sums, py::arg("F"), py::arg("F_hat"), py::arg("valid"),
        "Per-axis (count, sum of squares, max |F_hat - F|) over rows with valid != 0 and a finite error; "
        "F, F_hat (N, 2) of any strides, valid (N,).");

  m.def("parse_csv_block", &csvparse::parse_csv_block, py::arg("buf"), py::arg("lo"), py::arg("end"),
        py::arg("col_index"), py::arg("n_fields"), py::arg("delimiter"), py::arg("threads") = 2,
        py::arg("out") = py::none(),
        "The data rows of buf[lo:end] (whole lines) as a float64 array (n_rows, 7) [t, Uy, Uz, y, z, Fy, Fz] "
        "(NaN in the columns whose col_index is -1), or None unless every line is a data row in the simple "
        "form (n_fields fields split at delimiter, no quote, comment, blank line or bare CR, every wanted cell "
        "a number of logio's grammar or empty, t not empty). The numbers are those of Python's float() (GIL "
        "released, threads parts in parallel). out: a reusable C-contiguous float64 (M, 7) buffer to fill "
        "instead of a new array when M >= n_rows (the result is then a view of its first rows; a new array "
        "when M is too small; after None its content is undefined).");

  bind_plant<double, pu::Plant<double, pu::kPaperStates, pu::kPaperHysterons>, false>(m, "PlantPaper");
  bind_plant<float, pu::Plant<float, pu::kPaperStates, pu::kPaperHysterons>, false>(m, "PlantPaperFloat");
  bind_plant<double, pu::Plant<double, Eigen::Dynamic, Eigen::Dynamic>, false>(m, "PlantDynamic");
  bind_observer<double, pu::PaperObserver<double>, false>(m, "ObserverPaper");
  bind_observer<float, pu::PaperObserver<float>, false>(m, "ObserverPaperFloat");
  bind_observer<double, pu::Observer<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic>, false>(m, "ObserverDynamic");

  // The general front end (model file version 2): dynamic sizes in double (any number of hysterons and
  // Preisach cells, up to 4 creep modes), and the fixed-size float runtime of a firmware build
  // (GeneralFrontEnd: 15 hysterons, 32 cells, 4 modes; paper observer sizes).
  m.attr("GENERAL_PREISACH_CELLS") = pu::kGeneralPreisachCells;
  m.attr("GENERAL_EVERETT_CELLS") = pu::kGeneralPreisachCells;  // GeneralFrontEnd: NE = NP
  m.attr("MAX_CREEP_MODES") = pu::kMaxCreepModes;
  py::class_<FrontEndDyn>(m, "Hysteresis",
                          "The front end g = Gamma(U) of model file version 2 (docs/hysteresis.md): per transfer (yy, yz,\n"
                          "zy, zz; each driven by U_j) a pi / api / preisach / everett operator and optional creep. Built from the\n"
                          "four transfer dicts in that order and the sample time Ts [s] (creep poles exp(-Ts / tau)).")
      .def(py::init(&make_front_end), py::arg("transfers"), py::arg("Ts"))
      .def("step",
           [](FrontEndDyn& fe, double uy, double uz) { return Eigen::Vector4d(fe.step(uy, uz)); },
           py::arg("Uy"), py::arg("Uz"), "One sample: U [V] -> g (4,) [um] (a non-finite U_j holds its transfers).")
      .def("run", &run_front_end, py::arg("U"),
           "Batch: U (N, 2) [V] -> g (N, 4) [um] (yy, yz, zy, zz); state carries over between calls.")
      .def("reset", &FrontEndDyn::reset)
      .def_property_readonly("output", [](const FrontEndDyn& fe) { return Eigen::Vector4d(fe.output()); })
      .def_property_readonly("kinds",
                             [](const FrontEndDyn& fe) {
                               py::list l;
                               for (int t = 0; t < 4; ++t) l.append(kind_name(fe[t].kind()));
                               return l;
                             })
      .def_property_readonly("creep_modes", [](const FrontEndDyn& fe) {
        py::list l;
        for (int t = 0; t < 4; ++t) l.append(fe[t].has_creep() ? fe[t].creep().size() : 0);
        return l;
      });
  using GeneralPlantDyn = pu::Plant<double, Eigen::Dynamic, Eigen::Dynamic, FrontEndDyn>;
  using GeneralObserverDyn = pu::Observer<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic, FrontEndDyn>;
  bind_plant<double, GeneralPlantDyn, true>(m, "PlantGeneral");
  bind_plant<float, pu::GeneralPlant<float>, true>(m, "PlantGeneralFloat");
  bind_observer<double, GeneralObserverDyn, true>(m, "ObserverGeneral");
  bind_observer<float, pu::GeneralObserver<float>, true>(m, "ObserverGeneralFloat");
}
