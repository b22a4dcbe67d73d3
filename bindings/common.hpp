// piezo_uio._core: what the estimation bindings (estimation.cpp), the log kernels (log_kernels.cpp) and
// the fit kernels (fit_kernels.cpp) share: the numpy array types and their shape checks, the force-error
// sums, the three init functions that module.cpp calls.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <cmath>
#include <string>

namespace piezo_uio_bindings {

namespace py = pybind11;

//! Defines the plant, observer, front end and PI classes and the size constants in m.
void init_estimation(py::module_& m);
//! Defines the log kernels (CSV parse and format, block summary, error sums) in m.
void init_log_kernels(py::module_& m);
//! Defines the fit kernels (the hysteresis fit's regressor columns through D, at decimated rows) in m.
void init_fit_kernels(py::module_& m);

//! C-contiguous float64 input (converted when needed).
using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;
//! Inputs of any strides (numpy views of a log block, e.g. columns of an (n, 7) array): no copy.
using StridedArray = py::array_t<double, py::array::forcecast>;

inline const double* rows_of(const Array& a, py::ssize_t cols, const char* name, py::ssize_t rows = -1) {
  if (a.ndim() != 2 || a.shape(1) != cols || (rows >= 0 && a.shape(0) != rows))
    throw py::value_error(std::string(name) + ": expected an array of shape (N, " + std::to_string(cols) +
                          ")" + (rows >= 0 ? " with N = " + std::to_string(rows) : std::string()) +
                          ", got ndim " + std::to_string(a.ndim()));
  return a.data();
}

inline void check_rows(const StridedArray& a, py::ssize_t cols, const char* name, py::ssize_t rows) {
  if (a.ndim() != 2 || a.shape(1) != cols || a.shape(0) != rows)
    throw py::value_error(std::string(name) + ": expected an array of shape (" + std::to_string(rows) + ", " +
                          std::to_string(cols) + ")");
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

}  // namespace piezo_uio_bindings
