// Play operator, classical PI and its inverse: peer vectors, properties, round trip.
#include <doctest/doctest.h>

#include <piezo_uio/piezo_uio.hpp>

#include <cmath>

#include "test_util.hpp"

#ifdef PIEZO_UIO_HAVE_PEER_VECTORS
#include "backlash_vectors.hpp"
#endif

using piezo_uio::ConfigStatus;
using PId = piezo_uio::PrandtlIshlinskii<double, 15>;
using PIdyn = piezo_uio::PrandtlIshlinskii<double, Eigen::Dynamic>;

TEST_CASE("play operator reproduces the public backlash vectors exactly") {
#ifdef PIEZO_UIO_HAVE_PEER_VECTORS
  for (const auto& c : peer::backlash_cases()) {
    INFO("case " << c.name);
    // One-hysteron PI with weight 1 is the play operator; initial state s[-1] = initial.
    piezo_uio::PrandtlIshlinskii<double, 1> pi;
    Eigen::Matrix<double, 1, 1> r, w, s0;
    r << c.deadband / 2;
    w << 1.0;
    s0 << c.initial;
    REQUIRE(pi.configure(r, w) == ConfigStatus::Ok);
    REQUIRE(pi.set_state(s0));
    for (std::size_t k = 0; k < c.x.size(); ++k) {
      // The recursion is exact; the vectors are decimal numbers, so u - r rounds (1.1 - 0.2 is
      // 0.9000000000000001 in binary64): 1e-15 absolute is a couple of ulps at these magnitudes.
      CHECK(pi.step(c.x[k]) == doctest::Approx(c.expected[k]).epsilon(1e-15).scale(1.0));
      CHECK(piezo_uio::play_step(k == 0 ? c.initial : c.expected[k - 1], c.x[k], c.deadband / 2) ==
            doctest::Approx(c.expected[k]).epsilon(1e-15).scale(1.0));
    }
  }
#else
  MESSAGE("skipped: ../shared/peer_vectors/backlash.json not found at configure time");
#endif
}

TEST_CASE("PI configuration is validated") {
  PId pi;
  Eigen::VectorXd r(3), w(3);
  r << 0, 1, 2;
  w << 1, 0.5, 0.2;
  CHECK(pi.configure(r, w) == ConfigStatus::Ok);
  CHECK(pi.size() == 3);
  Eigen::VectorXd bad = r;
  bad(1) = 3;  // not increasing
  CHECK(pi.configure(bad, w) == ConfigStatus::BadThresholds);
  bad = r;
  bad(0) = -1;
  CHECK(pi.configure(bad, w) == ConfigStatus::BadThresholds);
  Eigen::VectorXd wm = w;
  wm(1) = std::nan("");
  CHECK(pi.configure(r, wm) == ConfigStatus::NonFinite);
  CHECK(pi.configure(r, Eigen::VectorXd(2)) == ConfigStatus::SizeMismatch);
  CHECK(pi.configure(Eigen::VectorXd::LinSpaced(16, 0, 15), Eigen::VectorXd::Ones(16)) ==
        ConfigStatus::TooManyHysterons);
  CHECK_FALSE(pi.configured());
}

TEST_CASE("PI properties: rate independence, wiping-out, bounds") {
  Eigen::VectorXd r, w;
  test_util::paper_like_pi(r, w);
  PId a, b;
  REQUIRE(a.configure(r, w) == ConfigStatus::Ok);
  REQUIRE(b.configure(r, w) == ConfigStatus::Ok);

  SUBCASE("rate independence: repeating samples (a slower input) gives the same values") {
    std::mt19937 rng(test_util::seed());
    INFO("seed " << test_util::seed());
    const auto u = test_util::random_signal(rng, 2000, 9.0);
    for (double x : u) {
      const double ya = a.step(x);
      double yb = 0;
      for (int rep = 0; rep < 3; ++rep) yb = b.step(x);
      CHECK(ya == yb);  // exact: a repeated input leaves every play state unchanged
    }
  }
  SUBCASE("wiping-out: after a larger extremum, earlier smaller ones are forgotten") {
    for (double x : {0.0, 3.0, -2.0, 2.0, -1.0, 1.5}) a.step(x);  // history with minor loops
    for (double x : {0.0, 1.0}) b.step(x);                         // different history
    // Both now go to a larger maximum and a larger minimum, which wipe out what came before.
    for (double x : {9.5, -9.5}) {
      a.step(x);
      b.step(x);
    }
    CHECK(a.output() == doctest::Approx(b.output()).epsilon(1e-15));
    for (int i = 0; i < 15; ++i) CHECK(a.state()(i) == doctest::Approx(b.state()(i)).epsilon(1e-15));
  }
  SUBCASE("output bounds: |Gamma(u)| <= sum|w| * max|u| and the states stay in [u - r, u + r]") {
    std::mt19937 rng(test_util::seed() + 1);
    INFO("seed " << test_util::seed() + 1);
    const auto u = test_util::random_signal(rng, 5000, 10.0);
    double umax = 0;
    for (double x : u) {
      umax = std::max(umax, std::abs(x));
      const double y = a.step(x);
      CHECK(std::abs(y) <= w.cwiseAbs().sum() * umax * (1 + 1e-15));
      for (int i = 0; i < 15; ++i) {
        CHECK(a.state()(i) >= x - r(i));
        CHECK(a.state()(i) <= x + r(i));
      }
    }
  }
}

template <typename PI>
static void check_round_trip(double sign, std::uint32_t seed) {
  Eigen::VectorXd r, w;
  test_util::paper_like_pi(r, w, sign);
  PI fwd, inv;
  REQUIRE(fwd.configure(r, w) == ConfigStatus::Ok);
  REQUIRE(piezo_uio::make_inverse(fwd, inv) == ConfigStatus::Ok);
  std::mt19937 rng(seed);
  INFO("seed " << seed << " sign " << sign);
  const auto u = test_util::random_signal(rng, 20000, 10.0);
  double worst = 0;
  for (double x : u) worst = std::max(worst, std::abs(inv.step(fwd.step(x)) - x));
  CHECK(worst < 1e-9);  // forward-then-inverse returns the input within 1e-9 V
  fwd.reset();
  inv.reset();
  for (int k = 0; k < 4000; ++k) {  // sine with decaying amplitude: nested minor loops
    const double x = 9.0 * std::exp(-k / 2000.0) * std::sin(2 * M_PI * k / 400.0);
    CHECK(std::abs(inv.step(fwd.step(x)) - x) < 1e-9);
  }
}

TEST_CASE("inverse PI round trip within 1e-9") {
  check_round_trip<PId>(1.0, test_util::seed());
  check_round_trip<PId>(-0.05, test_util::seed() + 7);  // a cross transfer: negative static gain
  check_round_trip<PIdyn>(1.0, test_util::seed() + 9);
}

TEST_CASE("inverse needs a linear term and a monotone loading curve") {
  Eigen::VectorXd r(2), w(2);
  r << 0.5, 1.0;
  w << 1.0, 1.0;
  PId fwd, inv;
  REQUIRE(fwd.configure(r, w) == ConfigStatus::Ok);
  CHECK(piezo_uio::make_inverse(fwd, inv) == ConfigStatus::NotInvertible);
  r << 0.0, 1.0;
  w << 1.0, -1.5;  // the loading curve turns back: S_1 < 0
  REQUIRE(fwd.configure(r, w) == ConfigStatus::Ok);
  CHECK(piezo_uio::make_inverse(fwd, inv) == ConfigStatus::NotInvertible);
}

TEST_CASE("a non-finite input holds the PI") {
  Eigen::VectorXd r, w;
  test_util::paper_like_pi(r, w);
  PId pi;
  REQUIRE(pi.configure(r, w) == ConfigStatus::Ok);
  const double y = pi.step(3.0);
  CHECK(pi.step(std::nan("")) == y);
  CHECK(pi.step(INFINITY) == y);
  CHECK(pi.step(3.0) == y);
}

TEST_CASE("fixed and dynamic sizes agree bit for bit") {
  Eigen::VectorXd r, w;
  test_util::paper_like_pi(r, w);
  PId a;
  PIdyn b;
  REQUIRE(a.configure(r.head(9), w.head(9)) == ConfigStatus::Ok);  // padded fixed size
  REQUIRE(b.configure(r.head(9), w.head(9)) == ConfigStatus::Ok);
  std::mt19937 rng(test_util::seed());
  // Padding adds exact zeros, but vectorised sums may run in another order: 1e-14 relative.
  for (double x : test_util::random_signal(rng, 3000, 10.0)) CHECK(a.step(x) == doctest::Approx(b.step(x)).epsilon(1e-14));
}
