// piezo_uio._core, estimation: the thin bindings of the header-only core. Exactly the instantiations a
// firmware build uses (paper sizes, double and float; cpp/include/piezo_uio/sizes.hpp) plus dynamic-size
// ones for other model orders, and batch calls that loop in C++ over numpy arrays (GIL released).
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <piezo_uio/piezo_uio.hpp>

#include "common.hpp"
#include "outbuf.hpp"

#include <array>
#include <cstdint>
#include <limits>
#include <string>
#include <utility>
#include <vector>

namespace piezo_uio_bindings {
namespace {

namespace pu = piezo_uio;

using PIParamsList = std::vector<std::pair<Eigen::VectorXd, Eigen::VectorXd>>;
constexpr const char* kKeys[4] = {"yy", "yz", "zy", "zz"};

void check(pu::ConfigStatus s, const std::string& what) {
  if (s != pu::ConfigStatus::Ok) throw py::value_error(what + ": " + pu::to_string(s));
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
using FrontEndDyn = pu::DynamicFrontEnd<double>;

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

// One transfer's operator from its dict (the kind's parameters, then its creep or none). Target: a
// HysteresisOperator, or TransferOf (one transfer t of a front end): the same configure_* calls.
template <typename Target>
void configure_transfer(Target&& op, const py::handle& item, double ts, const std::string& where) {
  if (!py::isinstance<py::dict>(item)) throw py::value_error(where + ": expected a dict");
  const py::dict d = py::reinterpret_borrow<py::dict>(item);
  const std::string kind = d.contains("kind") ? py::str(d["kind"]).cast<std::string>() : std::string("pi");
  if (kind == "pi") {
    check(op.configure_pi(dict_vector(d, "thresholds", where), dict_vector(d, "weights", where)), where + " (pi)");
  } else if (kind == "api") {
    check(op.configure_api(dict_vector(d, "thresholds", where), dict_vector(d, "weights", where),
                           dict_vector(d, "poly", where, false)),
          where + " (api)");
  } else if (kind == "preisach") {
    const double linear = d.contains("linear") ? py::float_(d["linear"]).cast<double>() : 0.0;
    check(op.configure_preisach(dict_vector(d, "edges", where), dict_vector(d, "weights", where), linear),
          where + " (preisach)");
  } else if (kind == "everett") {
    const double linear = d.contains("linear") ? py::float_(d["linear"]).cast<double>() : 0.0;
    check(op.configure_everett(dict_vector(d, "edges", where), dict_vector(d, "weights", where), linear),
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
  check(op.configure_creep(tau, gains, ts), where + ".creep");
}

// Transfer t of a front end as a configure_transfer target.
template <typename FE>
struct TransferOf {
  FE& fe;
  int t;
  template <typename... A>
  pu::ConfigStatus configure_pi(const A&... a) { return fe.configure_pi(t, a...); }
  template <typename... A>
  pu::ConfigStatus configure_api(const A&... a) { return fe.configure_api(t, a...); }
  template <typename... A>
  pu::ConfigStatus configure_preisach(const A&... a) { return fe.configure_preisach(t, a...); }
  template <typename... A>
  pu::ConfigStatus configure_everett(const A&... a) { return fe.configure_everett(t, a...); }
  template <typename... A>
  pu::ConfigStatus configure_creep(const A&... a) { return fe.configure_creep(t, a...); }
};

template <typename FE>
void configure_front_end(FE& fe, const py::sequence& transfers, double ts) {
  if (py::len(transfers) != 4)
    throw py::value_error("hysteresis: expected 4 transfer dicts (yy, yz, zy, zz), got " +
                          std::to_string(py::len(transfers)));
  for (int t = 0; t < 4; ++t)
    configure_transfer(TransferOf<FE>{fe, t}, transfers[static_cast<std::size_t>(t)], ts,
                       std::string("hysteresis.") + kKeys[t]);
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
// One transfer's operator on its own (the hysteresis fit scores every candidate on it:
// piezo_uio.hysteresis.initial_state.gamma_from): the dynamic front end's HysteresisOperator, configured
// from the same transfer dict, led into the state of an earlier excursion by start(prefix) (the prefix
// run, then the creep modes at their fixed point, as initial_state.start_operator does).
using TransferOp = FrontEndDyn::Operator;

TransferOp make_transfer(const py::dict& transfer, double ts) {
  TransferOp op;
  configure_transfer(op, transfer, ts, "transfer");
  op.reset();
  return op;
}

void start_transfer(TransferOp& op, const Array& prefix) {
  if (prefix.ndim() != 1) throw py::value_error("start: prefix must be a 1-D array");
  const double* x = prefix.data();
  const py::ssize_t n = prefix.shape(0);
  py::gil_scoped_release release;
  op.reset();
  if (n == 0) return;
  for (py::ssize_t k = 0; k < n; ++k) op.step(x[k]);
  op.settle();
}

py::array_t<double> run_transfer(TransferOp& op, const Array& u) {
  if (u.ndim() != 1) throw py::value_error("run: u must be a 1-D array");
  const py::ssize_t n = u.shape(0);
  py::array_t<double> out(n);
  const double* in = u.data();
  double* o = out.mutable_data();
  {
    py::gil_scoped_release release;
    for (py::ssize_t k = 0; k < n; ++k) o[k] = op.step(in[k]);
  }
  return out;
}

// g = the operator's output over u, then D at rest on g[0] (g[0] + lfilter(b, a, g - g[0]):
// initial_state.at_rest_filter, direct form II transposed as scipy's, no fused multiply-add) taken at
// the increasing sample indices rows; the full-rate g is never stored.
#if defined(__GNUC__) && !defined(__clang__)
__attribute__((optimize("fp-contract=off")))
#endif
py::array_t<double> run_transfer_rows(TransferOp& op, const Array& u, const Array& fb, const Array& fa,
                                      const py::array_t<int64_t, py::array::c_style | py::array::forcecast>& rows) {
  if (u.ndim() != 1) throw py::value_error("run_rows: u must be a 1-D array");
  if (fb.ndim() != 1 || fa.ndim() != 1 || fb.shape(0) < 1 || fa.shape(0) < 1 || fa.data()[0] == 0.0)
    throw py::value_error("run_rows: the filter needs b and a (1-D, a[0] != 0)");
  if (rows.ndim() != 1) throw py::value_error("run_rows: rows must be a 1-D array");
  const py::ssize_t n = u.shape(0), nr = rows.shape(0);
  const int64_t* rr = rows.data();
  for (py::ssize_t q = 0; q < nr; ++q)
    if (rr[q] < 0 || rr[q] >= n || (q && rr[q] <= rr[q - 1]))
      throw py::value_error("run_rows: rows must be increasing sample indices of u");
  const int order = static_cast<int>(std::max(fb.shape(0), fa.shape(0))) - 1;
  std::vector<double> b(order + 1, 0.0), a(order + 1, 0.0), z(std::max(order, 1), 0.0);
  for (py::ssize_t i = 0; i < fb.shape(0); ++i) b[i] = fb.data()[i] / fa.data()[0];
  for (py::ssize_t i = 0; i < fa.shape(0); ++i) a[i] = fa.data()[i] / fa.data()[0];
#if defined(__clang__)
#pragma clang fp contract(off)
#endif
  py::array_t<double> out(nr);
  double* o = out.mutable_data();
  const double* in = u.data();
  {
    py::gil_scoped_release release;
    double g0 = 0.0;
    py::ssize_t next = 0;
    for (py::ssize_t k = 0; k < n && next < nr; ++k) {
      const double g = op.step(in[k]);
      if (k == 0) g0 = g;
      const double x = g - g0;
      const double y = z[0] + b[0] * x;
      for (int m = 0; m + 1 < order; ++m) z[m] = z[m + 1] + b[m + 1] * x - a[m + 1] * y;
      if (order > 0) z[order - 1] = b[order] * x - a[order] * y;
      if (rr[next] == k) o[next++] = g0 + y;
    }
  }
  return out;
}

// ------------------------------------------------------------------------------------------------
// Every play output of Eq. 6 over a signal (the regressor columns of a PI fit): s_i[k] = clip(s_i[k-1],
// u[k] - r_i, u[k] + r_i), as min(max(s, u - r), u + r) (numpy's order: bit for bit the numpy scan of
// piezo_uio.hysteresis.play); a non-finite u[k] holds every play.
py::array_t<double> play_outputs(const Array& u, const Array& r, const Array& s0) {
  if (u.ndim() != 1) throw py::value_error("play_outputs: u must be a 1-D array");
  if (r.ndim() != 1 || s0.ndim() != 1 || s0.shape(0) != r.shape(0))
    throw py::value_error("play_outputs: thresholds and initial must be 1-D arrays of one length");
  const py::ssize_t n = u.shape(0), m = r.shape(0);
  py::array_t<double> out({n, m});
  const double* in = u.data();
  const double* rr = r.data();
  double* o = out.mutable_data();
  {
    py::gil_scoped_release release;
    std::vector<double> s(s0.data(), s0.data() + m);
    for (py::ssize_t k = 0; k < n; ++k) {
      const double x = in[k];
      if (std::isfinite(x)) {
        for (py::ssize_t i = 0; i < m; ++i) s[i] = std::min(std::max(s[i], x - rr[i]), x + rr[i]);
      }
      std::copy(s.begin(), s.end(), o + k * m);
    }
  }
  return out;
}

// ------------------------------------------------------------------------------------------------
using PIdyn = pu::DynamicPI<double>;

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
      .def("start_at_rest",
           [](O& o, double vy, double vz, int settle_samples, double y_rest, double z_rest) {
             const pu::StartStatus s = o.start_at_rest(static_cast<Scalar>(vy), static_cast<Scalar>(vz), settle_samples,
                                                       static_cast<Scalar>(y_rest), static_cast<Scalar>(z_rest));
             if (s != pu::StartStatus::Ok) throw py::value_error(std::string("start_at_rest: ") + pu::to_string(s));
           },
           py::arg("vy"), py::arg("vz"), py::arg("settle_samples"),
           py::arg("y_rest") = std::numeric_limits<double>::quiet_NaN(),
           py::arg("z_rest") = std::numeric_limits<double>::quiet_NaN(),
           "Reset into the remanent state of an earlier excursion (vy, vz) [V] at rest, then settle_samples "
           "samples at U = 0 on the displacement at rest (y_rest, z_rest) [um] (NaN: the prediction).")
      .def("find_rest_excursion",
           [](O& o, double y, double z, const std::array<double, 2>& lo, const std::array<double, 2>& hi) {
             const Scalar l[2] = {static_cast<Scalar>(lo[0]), static_cast<Scalar>(lo[1])};
             const Scalar h[2] = {static_cast<Scalar>(hi[0]), static_cast<Scalar>(hi[1])};
             Scalar v[2] = {0, 0}, rem[2] = {0, 0};
             const pu::StartStatus s =
                 pu::find_rest_excursion(o.hysteresis(), static_cast<Scalar>(y), static_cast<Scalar>(z), l, h, v, rem);
             o.reset();
             if (s != pu::StartStatus::Ok) throw py::value_error(std::string("find_rest_excursion: ") + pu::to_string(s));
             return py::make_tuple(py::make_tuple(double(v[0]), double(v[1])), py::make_tuple(double(rem[0]), double(rem[1])));
           },
           py::arg("y"), py::arg("z"), py::arg("lo"), py::arg("hi"),
           "The earlier excursion (vy, vz) [V] in [lo, hi] whose remanent displacement explains (y, z) [um] "
           "at rest -> ((vy, vz), (rem_y, rem_z)); the observer is left reset.")
      .def_property_readonly("internal_size", &O::internal_size)
      .def_property_readonly("model_order", &O::model_order);
}

}  // namespace

void init_estimation(py::module_& m) {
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

  m.def("play_outputs", &play_outputs, py::arg("u"), py::arg("thresholds"), py::arg("initial"),
        "Play outputs (N, n) of Eq. 6 for u (N,), thresholds (n,) from the states initial (n,); a non-finite\n"
        "u[k] holds every play (bit for bit piezo_uio.hysteresis.play.play_outputs's scan).");

  m.def("InversePrandtlIshlinskii",
        [](const Eigen::VectorXd& thresholds, const Eigen::VectorXd& weights) { return inverse_of(make_pi(thresholds, weights)); },
        py::arg("thresholds"), py::arg("weights"),
        "The inverse (a PrandtlIshlinskii) of the PI with these thresholds and weights, for feedforward compensation.");

  bind_plant<double, pu::PaperPlant<double>, false>(m, "PlantPaper");
  bind_plant<float, pu::PaperPlant<float>, false>(m, "PlantPaperFloat");
  bind_plant<double, pu::DynamicPlant<double>, false>(m, "PlantDynamic");
  bind_observer<double, pu::PaperObserver<double>, false>(m, "ObserverPaper");
  bind_observer<float, pu::PaperObserver<float>, false>(m, "ObserverPaperFloat");
  bind_observer<double, pu::DynamicObserver<double>, false>(m, "ObserverDynamic");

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
  py::class_<TransferOp>(m, "HysteresisTransfer",
                         "One transfer's operator of the front end (Hysteresis): a pi / api / preisach / everett operator and\n"
                         "optional creep, from one transfer dict and Ts [s]; start(prefix) leads it into the state of an\n"
                         "earlier excursion (piezo_uio.hysteresis.initial_state).")
      .def(py::init(&make_transfer), py::arg("transfer"), py::arg("Ts"))
      .def("start", &start_transfer, py::arg("prefix"),
           "Reset, run the prefix (N,) [V], then the creep modes at their fixed point (settle); an empty prefix: reset.")
      .def("step", [](TransferOp& op, double u) { return op.step(u); }, py::arg("u"),
           "One sample: u [V] -> g [um] (a non-finite u holds the hysteresis, the creep runs on).")
      .def("run", &run_transfer, py::arg("u"), "Batch: u (N,) [V] -> g (N,) [um]; state carries over.")
      .def("run_rows", &run_transfer_rows, py::arg("u"), py::arg("filter_b"), py::arg("filter_a"), py::arg("rows"),
           "Batch: u (N,) [V] -> D[g] at rows (len(rows),) [um], D = (b, a) at rest on g[0] before the first sample\n"
           "(g[0] + lfilter(b, a, g - g[0])); state carries over.")
      .def("reset", &TransferOp::reset)
      .def_property_readonly("output", &TransferOp::output)
      .def_property_readonly("kind", [](const TransferOp& op) { return kind_name(op.kind()); })
      .def_property_readonly("creep_state", [](const TransferOp& op) {
        return op.has_creep() ? Eigen::VectorXd(op.creep().state()) : Eigen::VectorXd(0);
      });
  bind_plant<double, pu::DynamicGeneralPlant<double>, true>(m, "PlantGeneral");
  bind_plant<float, pu::GeneralPlant<float>, true>(m, "PlantGeneralFloat");
  bind_observer<double, pu::DynamicGeneralObserver<double>, true>(m, "ObserverGeneral");
  bind_observer<float, pu::GeneralObserver<float>, true>(m, "ObserverGeneralFloat");
}

}  // namespace piezo_uio_bindings
