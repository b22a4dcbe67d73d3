// The continuous Preisach operator ("everett", docs/hysteresis.md) against a direct relay-area
// definition: the up region of the Preisach triangle from the whole input history (a relay (alpha, beta)
// is up when the input reached alpha and never fell to beta since), its mass integrated exactly cell by
// cell with the uniform densities. No turning points, no Everett function, no tables: an independent
// computation of the same operator. Plus the Everett function against its defining sums, the memory
// capacity, non-finite inputs and the kind in the general front end.
#include <doctest/doctest.h>

#include <piezo_uio/piezo_uio.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "test_util.hpp"

using piezo_uio::ConfigStatus;
using piezo_uio::HysteresisKind;

namespace {

//! The mass of the up relays after the clipped inputs x[0..], from negative saturation (all down).
struct RelayArea {
  std::vector<double> e, mu;
  int n = 0;
  std::vector<double> hist;
  RelayArea(const Eigen::VectorXd& edges, const Eigen::VectorXd& weights) {
    n = static_cast<int>(edges.size()) - 1;
    e.assign(edges.data(), edges.data() + edges.size());
    mu.assign(weights.data(), weights.data() + weights.size());
  }
  double clip(double u) const { return std::min(std::max(u, e.front()), e.back()); }
  void push(double u) { hist.push_back(clip(u)); }
  //! The up region is {beta < L(alpha), beta <= alpha}; L is constant on each alpha interval
  //! (v_k, v_{k+1}] between sorted distinct input values: L = min of the inputs after the last one
  //! >= v_{k+1} (+inf when that is the last sample); alpha above every input: nothing is up.
  double mass() const {
    std::vector<double> v(hist);
    v.push_back(e.front());  // alpha <= e_0: the lower end
    std::sort(v.begin(), v.end());
    v.erase(std::unique(v.begin(), v.end()), v.end());
    double total = 0;
    for (std::size_t k = 0; k + 1 < v.size(); ++k) {
      const double lo = v[k], hi = v[k + 1];
      int last = -1;
      for (int s = static_cast<int>(hist.size()) - 1; s >= 0; --s)
        if (hist[static_cast<std::size_t>(s)] >= hi) { last = s; break; }
      if (last < 0) continue;
      double L = std::numeric_limits<double>::infinity();
      for (std::size_t s = static_cast<std::size_t>(last) + 1; s < hist.size(); ++s) L = std::min(L, hist[s]);
      total += strip(lo, hi, L);
    }
    return total;
  }
  //! Mass of {lo < alpha <= hi, beta < min(L, alpha)} over all cells.
  double strip(double lo, double hi, double L) const {
    double m = 0;
    int w = 0;
    for (int i = 0; i < n; ++i)
      for (int j = 0; j <= i; ++j, ++w) {
        const double a0 = std::max(lo, e[i]), a1 = std::min(hi, e[i + 1]);
        if (!(a1 > a0)) continue;
        const double hi_ = e[i + 1] - e[i], hj = e[j + 1] - e[j];
        if (i > j) {
          const double len = std::max(std::min(e[j + 1], L) - e[j], 0.0);
          m += mu[w] * (a1 - a0) * len / (hi_ * hj);
        } else {  // beta in [e_i, min(alpha, L)]: integrate over alpha, split at alpha = L
          auto part = [&](double x0, double x1) {  // integral of max(min(alpha, L) - e_i, 0)
            if (!(x1 > x0)) return 0.0;
            if (L >= x1) return ((x1 - e[i]) * (x1 - e[i]) - (x0 - e[i]) * (x0 - e[i])) / 2;
            if (L <= x0) return std::max(L - e[i], 0.0) * (x1 - x0);
            return ((L - e[i]) * (L - e[i]) - (x0 - e[i]) * (x0 - e[i])) / 2 + std::max(L - e[i], 0.0) * (x1 - L);
          };
          m += mu[w] * part(a0, a1) / (hi_ * hi_ / 2);
        }
      }
    return m;
  }
  //! The demagnetising inputs of docs/hysteresis.md (the decaying alternation over the edges, then 0).
  void demagnetise() {
    for (int k = 0; k + 1 <= n; ++k) {
      if (!(e[static_cast<std::size_t>(n - k)] > 0)) break;
      push(e[static_cast<std::size_t>(n - k)]);
      if (!(e[static_cast<std::size_t>(k + 1)] < 0)) break;
      push(e[static_cast<std::size_t>(k + 1)]);
    }
    push(0.0);
  }
};

Eigen::VectorXd grid(std::mt19937& rng, int n, double lo, double hi, bool uniform) {
  Eigen::VectorXd e = Eigen::VectorXd::LinSpaced(n + 1, lo, hi);
  std::uniform_real_distribution<double> d(-0.35, 0.35);
  if (!uniform)
    for (int i = 1; i < n; ++i) e(i) += d(rng) * (hi - lo) / n;
  return e;
}

Eigen::VectorXd weights(std::mt19937& rng, int n) {
  std::uniform_real_distribution<double> d(-0.3, 1.0);
  Eigen::VectorXd w(n * (n + 1) / 2);
  for (Eigen::Index k = 0; k < w.size(); ++k) w(k) = d(rng);
  return w;
}

//! E(a, b) from its defining sums (docs/hysteresis.md), for a >= b.
double everett_sums(const Eigen::VectorXd& e, const Eigen::VectorXd& mu, double a, double b) {
  const int n = static_cast<int>(e.size()) - 1;
  auto s = [&](int i, double x) { return std::min(std::max((x - e(i)) / (e(i + 1) - e(i)), 0.0), 1.0); };
  auto r = [&](int j, double x) { return std::min(std::max((e(j + 1) - x) / (e(j + 1) - e(j)), 0.0), 1.0); };
  double E = 0;
  int w = 0;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j <= i; ++j, ++w) {
      if (i > j) E += mu(w) * s(i, a) * r(j, b);
      else E += mu(w) * std::pow(std::max(s(i, a) - (1 - r(i, b)), 0.0), 2);
    }
  return E;
}

}  // namespace

TEST_CASE("Everett function: the bilinear prefix-table form equals its defining sums") {
  INFO("seed " << test_util::seed());
  std::mt19937 rng(test_util::seed());
  for (int trial = 0; trial < 20; ++trial) {
    const int n = 1 + trial % 9;
    const Eigen::VectorXd e = grid(rng, n, -3.0 - trial % 3, 4.0, trial % 2 == 0), mu = weights(rng, n);
    piezo_uio::EverettPreisach<double, 12> op;
    REQUIRE(op.configure(e, mu) == ConfigStatus::Ok);
    std::uniform_real_distribution<double> d(e(0), e(n));
    for (int k = 0; k < 300; ++k) {
      double a = d(rng), b = d(rng);
      if (k % 5 == 0) a = e(static_cast<Eigen::Index>(k) % (n + 1));  // exactly on edges
      if (k % 7 == 0) b = e(static_cast<Eigen::Index>(k / 7) % (n + 1));
      if (a < b) std::swap(a, b);
      // 1e-12: sums of <= 45 terms of size ~1, rounding ~1e-15
      const double ref = everett_sums(e, mu, a, b);
      INFO("a " << a << " b " << b);
      REQUIRE(std::abs(op.everett(a, b) - ref) <= 1e-12 * (1 + std::abs(ref)));
      CHECK(std::abs(op.everett(a, a)) <= 1e-13);
    }
    // the whole triangle: the total mass
    CHECK(op.everett(e(n), e(0)) == doctest::Approx(mu.sum()).epsilon(1e-12));
  }
}

TEST_CASE("Everett operator equals the relay-area definition (small grids, random walks and steps)") {
  INFO("seed " << test_util::seed());
  std::mt19937 rng(test_util::seed());
  const int cases = test_util::count(12);
  for (int trial = 0; trial < cases; ++trial) {
    const int n = 2 + trial % 6;
    const bool unipolar = trial % 4 == 3;
    const double lo = unipolar ? 0.0 : -4.0 + 0.3 * (trial % 3), hi = 5.0;
    const Eigen::VectorXd e = grid(rng, n, lo, hi, trial % 2 == 1), mu = weights(rng, n);
    const double a1 = trial % 3 == 0 ? 0.7 : 0.0;
    INFO("trial " << trial << " n " << n);
    piezo_uio::EverettPreisach<double, 8> fixed;
    piezo_uio::EverettPreisach<double, Eigen::Dynamic> dyn;
    REQUIRE(fixed.configure(e, mu, a1) == ConfigStatus::Ok);
    REQUIRE(dyn.configure(e, mu, a1) == ConfigStatus::Ok);
    RelayArea ref(e, mu);
    ref.demagnetise();
    const double F0 = ref.mass();
    CHECK(fixed.initial_state() == doctest::Approx(F0).epsilon(1e-12));
    CHECK(fixed.output() == 0.0);
    // at most a few nested reversals (the memory never overflows here: the history is the truth)
    std::vector<double> u = test_util::random_signal(rng, 400, 6.0);
    for (std::size_t k = 0; k < u.size(); ++k) {
      if (k % 50 == 25) u[k] = -u[k];                       // steps past older turning points
      if (k % 11 == 0) u[k] = std::round(u[k]);             // on the edges of the uniform grids
      if (k % 97 == 0) u[k] = 9.0 * (k % 2 ? 1 : -1);       // beyond the grid
    }
    for (std::size_t k = 0; k < u.size(); ++k) {
      ref.push(u[k]);
      const double g_ref = a1 * u[k] + ref.mass() - F0;
      const double g = fixed.step(u[k]);
      INFO("k " << k << " u " << u[k]);
      REQUIRE(g == doctest::Approx(g_ref).scale(1).epsilon(1e-11));  // ~20 terms of ~1: 1e-11 absolute
      REQUIRE(dyn.step(u[k]) == g);
      REQUIRE(fixed.turning_points().size() <= fixed.capacity());
    }
  }
}

TEST_CASE("Everett: rate independence, return-point memory, saturation, non-finite inputs hold") {
  std::mt19937 rng(test_util::seed());
  const Eigen::VectorXd e = grid(rng, 10, -8, 8, false), mu = weights(rng, 10).cwiseAbs();
  piezo_uio::EverettPreisach<double, 10> p, q;
  REQUIRE(p.configure(e, mu, 0.3) == ConfigStatus::Ok);
  REQUIRE(q.configure(e, mu, 0.3) == ConfigStatus::Ok);
  // rate independence: a ramp in 1 or in 100 samples ends at the same output
  for (int k = 1; k <= 100; ++k) p.step(5.0 * k / 100);
  CHECK(q.step(5.0) == doctest::Approx(p.output()).epsilon(1e-13));
  // return-point memory: 5 -> -2 -> 3 -> -2 closes the minor loop: output back to the first -2
  const double at_m2 = p.step(-2.0);
  const auto points = p.turning_points().size();
  p.step(3.0);
  p.step(1.0);
  CHECK(p.turning_points().size() == points + 2);  // the minor loop's turning points 3 and 1
  CHECK(p.step(-2.0) == doctest::Approx(at_m2).epsilon(1e-13));
  CHECK(p.turning_points().size() == points);  // wiped out again
  // saturation: beyond the grid only the linear term changes
  const double s1 = p.step(9.0), s2 = p.step(20.0);
  CHECK(s2 - s1 == doctest::Approx(0.3 * 11).epsilon(1e-13));
  // non-finite inputs hold output and memory
  const double held = p.step(std::numeric_limits<double>::quiet_NaN());
  CHECK(held == s2);
  CHECK(p.step(INFINITY) == s2);
  CHECK(p.step(-INFINITY) == s2);
  CHECK(p.step(20.0) == s2);
  // reset: back to the demagnetised state
  p.reset();
  CHECK(p.output() == 0.0);
  CHECK(p.step(0.0) == 0.0);
}

TEST_CASE("Everett memory overflow forgets the innermost loop, bounded by its mass") {
  std::mt19937 rng(test_util::seed());
  const int n = 6;
  const Eigen::VectorXd e = grid(rng, n, -6, 6, true), mu = weights(rng, n).cwiseAbs();
  piezo_uio::EverettPreisach<double, n> p;
  REQUIRE(p.configure(e, mu) == ConfigStatus::Ok);
  RelayArea ref(e, mu);
  ref.demagnetise();
  const double F0 = ref.mass();
  CHECK(p.capacity() == n + 34);
  // a slowly decaying alternation: 60 nested loops, more than the memory holds
  double max_dev = 0;
  for (int k = 0; k < 120; ++k) {
    const double amp = 5.5 * (1.0 - k / 130.0);
    const double u = (k % 2 ? -1 : 1) * amp;
    ref.push(u);
    const double g = p.step(u);
    REQUIRE(p.turning_points().size() <= p.capacity());
    max_dev = std::max(max_dev, std::abs(g - (ref.mass() - F0)));
  }
  CHECK(p.turning_points().size() >= p.capacity() - 1);  // full (a forgetting reversal leaves M - 1)
  CHECK(max_dev > 0);                                 // something was forgotten
  CHECK(max_dev < 0.05 * mu.sum());                   // only the innermost loops (widths ~0.1 V of 12 V)
  // a large swing wipes everything: back to the definition exactly
  ref.push(7.0), ref.push(-7.0), ref.push(1.0);
  p.step(7.0), p.step(-7.0);
  CHECK(p.step(1.0) == doctest::Approx(ref.mass() - F0).epsilon(1e-12));
}

TEST_CASE("Everett configuration is validated") {
  piezo_uio::EverettPreisach<double, 4> p;
  CHECK(p.configure(Eigen::VectorXd::LinSpaced(6, 0, 1), Eigen::VectorXd::Ones(15)) == ConfigStatus::TooManyCells);
  CHECK(p.configure(Eigen::VectorXd::LinSpaced(1, 0, 1), Eigen::VectorXd::Ones(0)) == ConfigStatus::SizeMismatch);
  CHECK(p.configure(Eigen::VectorXd::LinSpaced(4, 0, 1), Eigen::VectorXd::Ones(5)) == ConfigStatus::SizeMismatch);
  Eigen::VectorXd e = Eigen::VectorXd::LinSpaced(4, 0, 1);
  e(2) = e(1);
  CHECK(p.configure(e, Eigen::VectorXd::Ones(6)) == ConfigStatus::BadEdges);
  Eigen::VectorXd w = Eigen::VectorXd::Ones(6);
  w(3) = NAN;
  CHECK(p.configure(Eigen::VectorXd::LinSpaced(4, 0, 1), w) == ConfigStatus::NonFinite);
  CHECK(p.configure(Eigen::VectorXd::LinSpaced(4, 0, 1), Eigen::VectorXd::Ones(6), INFINITY) == ConfigStatus::NonFinite);
  CHECK_FALSE(p.configured());
  CHECK(p.step(1.0) == 0.0);  // a refused configuration outputs 0
}

TEST_CASE("everett kind in the general front end: creep after it, a size-0 build refuses it") {
  std::mt19937 rng(test_util::seed());
  const Eigen::VectorXd e = grid(rng, 20, -10, 10, false), mu = weights(rng, 20).cwiseAbs();
  piezo_uio::GeneralFrontEnd<double> fe;
  Eigen::VectorXd r(1), w(1);
  r << 0;
  w << 1;
  for (int t = 0; t < 4; ++t) REQUIRE(fe.configure_pi(t, r, w) == ConfigStatus::Ok);
  REQUIRE(fe.configure_everett(piezo_uio::kYY, e, mu, 0.4) == ConfigStatus::Ok);
  REQUIRE(fe.configure_creep(piezo_uio::kYY, Eigen::Vector2d(0.01, 0.1), Eigen::Vector2d(0.05, 0.02), 5e-5) ==
          ConfigStatus::Ok);
  CHECK(fe[piezo_uio::kYY].kind() == HysteresisKind::Everett);
  CHECK(fe.configured());
  piezo_uio::EverettPreisach<double, Eigen::Dynamic> alone;
  REQUIRE(alone.configure(e, mu, 0.4) == ConfigStatus::Ok);
  piezo_uio::Creep<double, 4> creep;
  REQUIRE(creep.configure(Eigen::Vector2d(0.01, 0.1), Eigen::Vector2d(0.05, 0.02), 5e-5) == ConfigStatus::Ok);
  const auto u = test_util::random_signal(rng, 3000, 11);
  for (std::size_t k = 0; k < u.size(); ++k) {
    const double uy = k % 101 == 0 ? NAN : u[k];
    const double h = alone.step(uy);
    const double g = creep.step(h);
    REQUIRE(fe.step(uy, 0.0)(0) == g);  // the same arithmetic: bit for bit
  }
  piezo_uio::HysteresisOperator<double, 4, 8, 0, 0> no_everett;
  CHECK(no_everett.configure_everett(e, mu) == ConfigStatus::TooManyCells);
  piezo_uio::HysteresisOperator<double, 4, 8, 0, 4> small;
  CHECK(small.configure_everett(e, mu) == ConfigStatus::TooManyCells);  // 20 cells > 4
  static_assert(sizeof(piezo_uio::HysteresisOperator<double, 4, 8, 0, 0>) <
                    sizeof(piezo_uio::HysteresisOperator<double, 4, 8, 0, 8>),
                "a size-0 everett kind takes no storage");
}
