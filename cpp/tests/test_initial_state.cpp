// The remanent initial state (initial_state.hpp, Observer::start_at_rest): the state of an earlier
// excursion is the one a slow ramp 0 -> v -> 0 and a long rest reach, the settling is the observer's own
// difference equation at rest, the search finds the excursion that explains a displacement at rest,
// and every call validates its arguments and reports a status.
#include <doctest/doctest.h>

#include <piezo_uio/piezo_uio.hpp>

#include <cmath>
#include <limits>

#include "test_util.hpp"

using piezo_uio::ConfigStatus;
using piezo_uio::StartStatus;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
using FE = piezo_uio::FrontEnd<double, 15, 12, 2, 12>;

//! yy: everett + creep, yz: PI, zy: Preisach, zz: PI + creep (every kind, both inputs).
void configure_front_end(FE& fe) {
  Eigen::VectorXd r, w;
  test_util::paper_like_pi(r, w);
  const Eigen::VectorXd edges = Eigen::VectorXd::LinSpaced(13, -10, 10);
  Eigen::VectorXd mu(12 * 13 / 2);
  for (Eigen::Index k = 0; k < mu.size(); ++k) mu(k) = 0.2 + 0.1 * std::sin(0.7 * static_cast<double>(k));
  REQUIRE(fe.configure_everett(piezo_uio::kYY, edges, mu, 1.5) == ConfigStatus::Ok);
  REQUIRE(fe.configure_pi(piezo_uio::kYZ, r, -0.05 * w) == ConfigStatus::Ok);
  REQUIRE(fe.configure_preisach(piezo_uio::kZY, edges, -0.02 * mu, 0.0) == ConfigStatus::Ok);
  REQUIRE(fe.configure_pi(piezo_uio::kZZ, r, w) == ConfigStatus::Ok);
  REQUIRE(fe.configure_creep(piezo_uio::kYY, Eigen::Vector2d(0.02, 0.3), Eigen::Vector2d(0.05, 0.02), 5e-5) ==
          ConfigStatus::Ok);
  REQUIRE(fe.configure_creep(piezo_uio::kZZ, Eigen::Vector2d(0.05, 0.5), Eigen::Vector2d(0.03, 0.01), 5e-5) ==
          ConfigStatus::Ok);
}

struct Design {
  int nw = 6, nx = 3;
  Eigen::MatrixXd ao, bo, co, d_o, cp, dp;
  Design() {
    std::srand(7);
    ao = 0.8 * Eigen::MatrixXd::Random(nw, nw) / nw;
    bo = Eigen::MatrixXd::Random(nw, 6);
    co = Eigen::MatrixXd::Random(4 + nx, nw);
    d_o = Eigen::MatrixXd::Random(4 + nx, 6);
    cp = Eigen::MatrixXd::Random(2, nw);
    dp = Eigen::MatrixXd::Random(2, 4);
  }
};

}  // namespace

TEST_CASE("set_excursion is the state of a slow ramp 0 -> v -> 0 and a long rest, every kind") {
  FE jump, ramp;
  configure_front_end(jump);
  configure_front_end(ramp);
  for (const double v : {3.7, -6.2, 0.0, 12.0}) {
    INFO("v = " << v);
    piezo_uio::set_excursion(jump, v, -0.6 * v);
    ramp.reset();
    const int n = 400;
    for (int k = 1; k <= n; ++k) ramp.step(v * k / n, -0.6 * v * k / n);
    for (int k = n - 1; k >= 0; --k) ramp.step(v * k / n, -0.6 * v * k / n);
    for (int k = 0; k < 400000; ++k) ramp.hold();  // 20 s of rest: the creep modes settle (tau <= 0.5 s)
    for (int t = 0; t < 4; ++t) CHECK(jump.output()(t) == doctest::Approx(ramp.output()(t)).epsilon(1e-9).scale(1));
    // and the next excursion continues from that state, not from the demagnetised one
    for (int k = 0; k < 50; ++k) {
      const double u = 4.0 * std::sin(0.1 * k);
      const auto& a = jump.step(u, -u);
      const auto& b = ramp.step(u, -u);
      for (int t = 0; t < 4; ++t) REQUIRE(a(t) == doctest::Approx(b(t)).epsilon(1e-9).scale(1));
    }
  }
}

TEST_CASE("start_at_rest: the front end in the excursion's state, w settled by the difference equation at rest") {
  Design d;
  piezo_uio::Observer<double, Eigen::Dynamic, Eigen::Dynamic, 15, FE> obs;
  REQUIRE(obs.configure(d.ao, d.bo, d.co, d.d_o, d.cp, d.dp) == ConfigStatus::Ok);
  configure_front_end(obs.hysteresis());
  FE ref;
  configure_front_end(ref);
  piezo_uio::set_excursion(ref, 2.5, -4.0);
  const Eigen::Vector4d g = ref.output();
  for (const bool measured : {false, true}) {
    INFO("settled on the measurement: " << measured);
    const double y0 = 0.7, z0 = -0.3;
    const int n = 300;
    REQUIRE(obs.start_at_rest(2.5, -4.0, n, measured ? y0 : kNaN, measured ? z0 : kNaN) == StartStatus::Ok);
    Eigen::VectorXd w = Eigen::VectorXd::Zero(d.nw);
    Eigen::Matrix<double, 6, 1> u;
    for (int k = 0; k < n; ++k) {
      u.tail<4>() = g;
      if (measured) u.head<2>() << y0, z0;
      else u.head<2>() << g(0) + g(1), g(2) + g(3);  // (the state's own remanent displacement)
      w = d.ao * w + d.bo * u;
    }
    for (Eigen::Index i = 0; i < d.nw; ++i)
      CHECK(obs.internal_state()(i) == doctest::Approx(w(i)).epsilon(1e-12).scale(1));
    for (int t = 0; t < 4; ++t) CHECK(obs.hysteresis().output()(t) == doctest::Approx(g(t)).epsilon(1e-12).scale(1));
  }
  // v = 0 by default is the demagnetised start of reset()
  REQUIRE(obs.start_at_rest(0.0, 0.0, 100) == StartStatus::Ok);
  CHECK(obs.internal_state().norm() == 0.0);
  CHECK(obs.hysteresis().output().norm() == 0.0);
}

TEST_CASE("start_at_rest validates and reports a status, changing nothing on an error") {
  Design d;
  piezo_uio::Observer<double, Eigen::Dynamic, Eigen::Dynamic, 15, FE> obs;
  CHECK(obs.start_at_rest(1.0, 1.0, 10) == StartStatus::NotConfigured);
  REQUIRE(obs.configure(d.ao, d.bo, d.co, d.d_o, d.cp, d.dp) == ConfigStatus::Ok);
  configure_front_end(obs.hysteresis());
  REQUIRE(obs.start_at_rest(3.0, 1.0, 50) == StartStatus::Ok);
  const Eigen::VectorXd w = obs.internal_state();
  CHECK(obs.start_at_rest(kNaN, 1.0, 10) == StartStatus::BadExcursion);
  CHECK(obs.start_at_rest(1.0, std::numeric_limits<double>::infinity(), 10) == StartStatus::BadExcursion);
  CHECK(obs.start_at_rest(1.0, 2e6, 10) == StartStatus::BadExcursion);
  CHECK(obs.start_at_rest(1.0, 1.0, -1) == StartStatus::BadSettle);
  CHECK((obs.internal_state() - w).norm() == 0.0);
  CHECK(std::string(piezo_uio::to_string(StartStatus::BadSettle)).find(">= 0") != std::string::npos);
  // an unstable Ao overflows while settling: reported, the state reset to zero
  piezo_uio::Observer<double, Eigen::Dynamic, Eigen::Dynamic, 15, FE> bad;
  REQUIRE(bad.configure(10.0 * Eigen::MatrixXd::Identity(d.nw, d.nw), d.bo, d.co, d.d_o, d.cp, d.dp) == ConfigStatus::Ok);
  configure_front_end(bad.hysteresis());
  CHECK(bad.start_at_rest(3.0, 1.0, 2000) == StartStatus::Overflow);
  CHECK(bad.internal_state().norm() == 0.0);
}

TEST_CASE("find_rest_excursion finds the excursion whose remanent displacement explains the rest") {
  FE fe;
  configure_front_end(fe);
  const double lo[2] = {-10, -10}, hi[2] = {10, 10};
  for (const auto& vt : {Eigen::Vector2d(3.1, -2.4), Eigen::Vector2d(-7.3, 5.55), Eigen::Vector2d(1.9, 0.0)}) {
    INFO("true excursion " << vt.transpose());
    double d[2];
    piezo_uio::rest_displacement(fe, vt(0), vt(1), d);
    double v[2], rem[2];
    REQUIRE(piezo_uio::find_rest_excursion(fe, d[0], d[1], lo, hi, v, rem) == StartStatus::Ok);
    CHECK(rem[0] == doctest::Approx(d[0]).scale(1).epsilon(2e-3));  // (grid resolution 20 V / 16 / 4^5 = 1.2 mV)
    CHECK(rem[1] == doctest::Approx(d[1]).scale(1).epsilon(2e-3));
    CHECK(std::abs(v[0] - vt(0)) < 0.02);
    CHECK(std::abs(v[1] - vt(1)) < 0.02);
    double back[2];
    FE again;
    configure_front_end(again);
    piezo_uio::rest_displacement(again, v[0], v[1], back);
    CHECK(back[0] == doctest::Approx(rem[0]).epsilon(1e-12));  // (rem is the rest of v)
    CHECK(back[1] == doctest::Approx(rem[1]).epsilon(1e-12));
  }
  // the demagnetised rest is found as v = 0 (the smallest excursion on a flat stretch)
  double v[2], rem[2];
  REQUIRE(piezo_uio::find_rest_excursion(fe, 0.0, 0.0, lo, hi, v, rem) == StartStatus::Ok);
  CHECK(std::abs(v[0]) < 1e-9);
  CHECK(std::abs(v[1]) < 1e-9);
  // validation
  const double bad_hi[2] = {-11, 10};
  CHECK(piezo_uio::find_rest_excursion(fe, kNaN, 0.0, lo, hi, v, rem) == StartStatus::BadMeasurement);
  CHECK(piezo_uio::find_rest_excursion(fe, 0.0, 0.0, lo, bad_hi, v, rem) == StartStatus::BadExcursion);
  FE unconfigured;
  CHECK(piezo_uio::find_rest_excursion(unconfigured, 0.0, 0.0, lo, hi, v, rem) == StartStatus::NotConfigured);
}
