// The observer runtime: it computes exactly its documented difference equation, validates its
// parameters, and survives non-finite samples.
#include <doctest/doctest.h>

#include <piezo_uio/piezo_uio.hpp>

#include <cmath>
#include <limits>
#include <random>
#include <type_traits>

#include "test_util.hpp"

using piezo_uio::ConfigStatus;
using piezo_uio::StepStatus;

namespace {

struct RandomDesign {
  int nw = 7, nx = 5;
  Eigen::MatrixXd ao, bo, co, d_o, cp, dp;
  explicit RandomDesign(std::uint32_t seed) {
    std::srand(seed);
    ao = 0.9 * Eigen::MatrixXd::Random(nw, nw) / nw;  // spectral radius < 0.9: stable
    bo = Eigen::MatrixXd::Random(nw, 6);
    co = Eigen::MatrixXd::Random(4 + nx, nw);
    d_o = Eigen::MatrixXd::Random(4 + nx, 6);
    cp = Eigen::MatrixXd::Random(2, nw);
    dp = Eigen::MatrixXd::Random(2, 4);
  }
};

template <typename Obs>
void configure(Obs& obs, const RandomDesign& d) {
  REQUIRE(obs.configure(d.ao, d.bo, d.co, d.d_o, d.cp, d.dp) == ConfigStatus::Ok);
  Eigen::VectorXd r, w;
  test_util::paper_like_pi(r, w);
  for (int t = 0; t < 4; ++t) REQUIRE(obs.hysteresis().configure(t, r, w * (t % 3 == 0 ? 1.0 : -0.05)) == ConfigStatus::Ok);
}

}  // namespace

TEST_CASE("observer step is its difference equation, fixed (padded) and dynamic") {
  const RandomDesign d(test_util::seed());
  INFO("seed " << test_util::seed());
  piezo_uio::Observer<double, 20, 12, 15> fixed;
  piezo_uio::Observer<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic> dyn;
  configure(fixed, d);
  configure(dyn, d);
  piezo_uio::HysteresisMatrix<double, 15> gamma;
  Eigen::VectorXd r, w;
  test_util::paper_like_pi(r, w);
  for (int t = 0; t < 4; ++t) gamma.configure(t, r, w * (t % 3 == 0 ? 1.0 : -0.05));
  Eigen::VectorXd wstate = Eigen::VectorXd::Zero(d.nw);
  std::mt19937 rng(test_util::seed());
  std::normal_distribution<double> n01;
  for (int k = 0; k < 3000; ++k) {
    const double uy = 8 * std::sin(k * 0.003), uz = 5 * std::sin(k * 0.0011 + 1), y = n01(rng), z = n01(rng);
    REQUIRE(fixed.step(uy, uz, y, z) == StepStatus::Ok);
    REQUIRE(dyn.step(uy, uz, y, z) == StepStatus::Ok);
    Eigen::Matrix<double, 6, 1> u;
    u << y, z, gamma.step(uy, uz);
    const Eigen::VectorXd out = d.co * wstate + d.d_o * u;
    wstate = (d.ao * wstate + d.bo * u).eval();
    // 1e-12: the same sums in another order (padding, vectorisation), on values of order 10.
    for (int i = 0; i < 2; ++i) {
      CHECK(fixed.force()(i) == doctest::Approx(out(i)).epsilon(1e-12).scale(1.0));
      CHECK(dyn.displacement()(i) == doctest::Approx(out(2 + i)).epsilon(1e-12).scale(1.0));
    }
    const auto xf = fixed.state();
    const auto xd = dyn.state();
    for (int i = 0; i < d.nx; ++i) {
      CHECK(xf(i) == doctest::Approx(out(4 + i)).epsilon(1e-12).scale(1.0));
      CHECK(xd(i) == doctest::Approx(out(4 + i)).epsilon(1e-12).scale(1.0));
    }
    for (int i = d.nx; i < 12; ++i) CHECK(xf(i) == 0.0);  // padded states stay exactly zero
  }
}

TEST_CASE("observer: non-finite measurement is predicted, non-finite voltage held") {
  const RandomDesign d(test_util::seed() + 3);
  piezo_uio::Observer<double, 20, 12, 15> obs;
  configure(obs, d);
  for (int k = 0; k < 50; ++k) obs.step(1.0, 2.0, 0.1, 0.2);
  const Eigen::VectorXd w = obs.internal_state().head(d.nw);
  piezo_uio::HysteresisMatrix<double, 15> gamma;  // g after 50 constant samples = g of the constant
  Eigen::VectorXd r, wt;
  test_util::paper_like_pi(r, wt);
  for (int t = 0; t < 4; ++t) gamma.configure(t, r, wt * (t % 3 == 0 ? 1.0 : -0.05));
  const Eigen::Vector4d g = gamma.step(1.0, 2.0);
  const Eigen::Vector2d pred = d.cp * w + d.dp * g;
  StepStatus s = obs.step(1.0, 2.0, NAN, 0.2);
  CHECK(s == StepStatus::MeasurementPredicted);
  Eigen::Matrix<double, 6, 1> u;
  u << pred, g;
  const Eigen::VectorXd out = d.co * w + d.d_o * u;
  CHECK(obs.force()(0) == doctest::Approx(out(0)).epsilon(1e-12));
  s = obs.step(INFINITY, 2.0, 0.1, 0.2);
  CHECK(s == StepStatus::VoltageHeld);
  s = obs.step(NAN, NAN, NAN, NAN);
  CHECK(piezo_uio::has(s, StepStatus::VoltageHeld));
  CHECK(piezo_uio::has(s, StepStatus::MeasurementPredicted));
  for (int k = 0; k < 10; ++k) CHECK(std::isfinite(obs.force()(0)));
}

TEST_CASE("observer validation") {
  const RandomDesign d(1);
  piezo_uio::Observer<double, 20, 12, 15> obs;
  CHECK(obs.step(0, 0, 0, 0) == StepStatus::NotConfigured);
  CHECK(obs.configure(d.ao, d.bo.leftCols(5), d.co, d.d_o, d.cp, d.dp) == ConfigStatus::SizeMismatch);
  Eigen::MatrixXd bad = d.ao;
  bad(2, 3) = NAN;
  CHECK(obs.configure(bad, d.bo, d.co, d.d_o, d.cp, d.dp) == ConfigStatus::NonFinite);
  const Eigen::MatrixXd big = Eigen::MatrixXd::Zero(21, 21);
  CHECK(obs.configure(big, Eigen::MatrixXd::Zero(21, 6), Eigen::MatrixXd::Zero(16, 21), Eigen::MatrixXd::Zero(16, 6),
                      Eigen::MatrixXd::Zero(2, 21), d.dp) == ConfigStatus::SizeMismatch);
  CHECK_FALSE(obs.configured());
}

TEST_CASE_TEMPLATE("observer: huge finite samples are invalid, an overflowing update is redone, the state stays finite",
                   Scalar, float, double) {
  const RandomDesign d(test_util::seed() + 5);
  const Scalar huge = std::is_same<Scalar, float>::value ? Scalar(3e38) : Scalar(1.7e308);
  const Scalar nan = std::numeric_limits<Scalar>::quiet_NaN();
  piezo_uio::Observer<Scalar, 20, 12, 15> a, b;
  configure(a, d);
  configure(b, d);
  for (int k = 0; k < 300; ++k) {
    const Scalar uy = Scalar(std::sin(k * 0.01)), y = Scalar(0.1 * std::cos(k * 0.03));
    const bool bad = k == 50 || k == 51;
    const StepStatus sa = a.step(k == 50 ? huge : uy, Scalar(1), k == 51 ? -huge : y, bad ? huge : Scalar(0.2));
    const StepStatus sb = b.step(k == 50 ? nan : uy, Scalar(1), k == 51 ? nan : y, bad ? nan : Scalar(0.2));
    INFO("sample " << k);
    REQUIRE(sa == sb);  // as a NaN sample: voltage held / measurement predicted, nothing else
    if (bad) CHECK(piezo_uio::has(sa, StepStatus::MeasurementPredicted));
    REQUIRE(a.force()(0) == b.force()(0));
    REQUIRE(a.displacement()(1) == b.displacement()(1));
    REQUIRE(piezo_uio::detail::all_finite(a.internal_state()));
  }
  // |y| = 1e6 is usable, but with gains of 1e300 (double) / 1e33 (float) the update overflows: it is redone
  // with the prediction (flagged Overflow), and the state stays finite
  RandomDesign g(test_util::seed() + 6);
  g.bo *= std::is_same<Scalar, float>::value ? 1e33 : 1e303;
  piezo_uio::Observer<Scalar, 20, 12, 15> c;
  configure(c, g);
  for (int k = 0; k < 20; ++k) c.step(Scalar(1), Scalar(1), Scalar(1e-3), Scalar(1e-3));
  const StepStatus s = c.step(Scalar(1), Scalar(1), Scalar(1e6), Scalar(0));
  CHECK(piezo_uio::has(s, StepStatus::Overflow));
  CHECK(piezo_uio::has(s, StepStatus::MeasurementPredicted));
  CHECK(piezo_uio::detail::all_finite(c.internal_state()));
  CHECK(std::isfinite(c.force()(0)));
  // an unstable design (spectral radius 10): the state would overflow; it is restarted, never inf / NaN
  RandomDesign u(test_util::seed() + 7);
  u.ao = 10.0 * Eigen::MatrixXd::Identity(u.nw, u.nw);
  piezo_uio::Observer<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic> e;
  configure(e, u);
  bool overflowed = false;
  for (int k = 0; k < 800; ++k) {
    const StepStatus se = e.step(Scalar(1), Scalar(2), Scalar(0.1), Scalar(0.2));
    overflowed = overflowed || piezo_uio::has(se, StepStatus::Overflow);
    REQUIRE(piezo_uio::detail::all_finite(e.internal_state()));
    REQUIRE(std::isfinite(e.force()(1)));
  }
  CHECK(overflowed);
}
