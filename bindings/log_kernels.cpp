// piezo_uio._core, log kernels: the compiled inner loops of the log path (piezo_uio.logs,
// piezo_uio.pipeline): the CSV block parser (csvparse.hpp), the estimate CSV formatter (csvfmt.hpp) and
// its parallel row writer, the one-pass block summary and the force-error sums.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "common.hpp"
#include "csvfmt.hpp"
#include "csvparse.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

namespace piezo_uio_bindings {
namespace {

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

}  // namespace

void init_log_kernels(py::module_& m) {
  m.def("format_estimate_csv", &format_estimate_csv, py::arg("t"), py::arg("blocks"), py::arg("valid"),
        py::arg("t_digits") = 12, py::arg("digits") = 9, py::arg("threads") = 2,
        "CSV rows 't,<block columns>,valid' as a list of bytes (to be concatenated): the text of logs.writers.format_csv_block (values rounded to "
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
        "a number of the log reader's grammar (logs.csv_reader) or empty, t not empty). The numbers are those of Python's float() (GIL "
        "released, threads parts in parallel). out: a reusable C-contiguous float64 (M, 7) buffer to fill "
        "instead of a new array when M >= n_rows (the result is then a view of its first rows; a new array "
        "when M is too small; after None its content is undefined).");
}

}  // namespace piezo_uio_bindings
