// piezo_uio._core: the compiled extension, one module of three parts: the estimation bindings of the
// header-only core (estimation.cpp), the log kernels (log_kernels.cpp) and the fit kernels (fit_kernels.cpp).
#include <pybind11/pybind11.h>

#include "common.hpp"

PYBIND11_MODULE(_core, m) {
  m.doc() = "piezo_uio compiled core: PI / Preisach / everett / creep front end, 2-DoF plant, observer runtime";
  m.attr("__version__") = PIEZO_UIO_VERSION;
  piezo_uio_bindings::init_estimation(m);
  piezo_uio_bindings::init_log_kernels(m);
  piezo_uio_bindings::init_fit_kernels(m);
}
