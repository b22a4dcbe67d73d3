// piezo_uio._core: output arrays that may be the first rows of a caller's reusable buffer.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <string>
#include <vector>

namespace outbuf {

namespace py = pybind11;

//! An output of n rows (of w columns; w == 0: a 1-D array of n) and its data pointer.
template <typename T>
struct Out {
  py::array array;  // what is returned: the new array, or a view of the caller's buffer
  T* data;
};

//! A new array when obj is None, else the first n rows of obj, which must be a writeable C-contiguous
//! array of T of shape (m >= n, w) (w > 0) or (m >= n,) (w == 0): a reused block costs no page faults
//! (a fresh block of a few 10 MB costs about as much to fault in as the observer takes to fill it).
template <typename T>
Out<T> rows(const py::object& obj, py::ssize_t n, py::ssize_t w, const char* name) {
  const std::vector<py::ssize_t> shape = w > 0 ? std::vector<py::ssize_t>{n, w} : std::vector<py::ssize_t>{n};
  if (obj.is_none()) {
    py::array_t<T> a(shape);
    return {a, a.mutable_data()};
  }
  const std::string dtype = py::str(py::dtype::of<T>()).cast<std::string>();
  if (!py::isinstance<py::array_t<T>>(obj)) throw py::type_error(std::string(name) + ": expected a " + dtype + " array");
  const std::string what = std::string(name) + ": expected a writeable C-contiguous " + dtype + " array";
  auto a = py::reinterpret_borrow<py::array_t<T>>(obj);
  if (a.ndim() != static_cast<py::ssize_t>(shape.size()) || a.shape(0) < n || (w > 0 && a.shape(1) != w) ||
      !(a.flags() & py::array::c_style) || !a.writeable())
    throw py::value_error(what + " of shape (>= " + std::to_string(n) + (w > 0 ? ", " + std::to_string(w) : "") +
                          (w > 0 ? ")" : ",)"));
  py::object view = a[py::slice(0, n, 1)];
  return {py::reinterpret_borrow<py::array>(view), a.mutable_data()};
}

}  // namespace outbuf
