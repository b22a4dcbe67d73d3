// The front-end operators of model-file version 2 (docs/hysteresis.md): Preisach (against a brute-force
// relay implementation and against a PI with the equivalent weights), return-point memory, saturation,
// creep step response, asymmetric PI, non-finite inputs, and the general front end in the observer.
#include <doctest/doctest.h>

#include <piezo_uio/piezo_uio.hpp>

#include <cmath>
#include <random>
#include <vector>

#include "test_util.hpp"

using piezo_uio::ConfigStatus;
using piezo_uio::HysteresisKind;

namespace {

//! The relays of docs/hysteresis.md one by one (N x N triangle): the definition, not the prefix form.
struct BruteForcePreisach {
  std::vector<double> c, mu;
  std::vector<int> r, r0;
  int n = 0;
  BruteForcePreisach(const Eigen::VectorXd& edges, const Eigen::VectorXd& weights) {
    n = static_cast<int>(edges.size()) - 1;
    for (int i = 0; i < n; ++i) c.push_back((edges(i) + edges(i + 1)) / 2);
    for (int i = 0; i < n; ++i)
      for (int j = 0; j <= i; ++j) {
        mu.push_back(weights(static_cast<Eigen::Index>(mu.size())));
        r0.push_back(c[i] + c[j] < 0 ? 1 : 0);
      }
    r = r0;
  }
  double step(double u) {
    double g = 0;
    int k = 0;
    for (int i = 0; i < n; ++i)
      for (int j = 0; j <= i; ++j, ++k) {
        if (u >= c[i]) r[k] = 1;
        else if (u <= c[j]) r[k] = 0;
        g += mu[k] * (r[k] - r0[k]);
      }
    return g;
  }
};

Eigen::VectorXd uniform_edges(int n, double lo, double hi) { return Eigen::VectorXd::LinSpaced(n + 1, lo, hi); }

Eigen::VectorXd random_weights(std::mt19937& rng, int n) {
  std::uniform_real_distribution<double> d(-0.2, 1.0);
  Eigen::VectorXd w(n * (n + 1) / 2);
  for (Eigen::Index k = 0; k < w.size(); ++k) w(k) = d(rng);
  return w;
}

//! Random walk, sine and steps, with values exactly on centres and edges and outside the grid.
std::vector<double> hard_input(std::mt19937& rng, int n, double amp) {
  std::vector<double> u = test_util::random_signal(rng, n, amp);
  for (int k = 0; k < n; ++k) {
    if (k % 7 == 0) u[static_cast<std::size_t>(k)] = std::round(u[static_cast<std::size_t>(k)] * 2) / 2;  // grid values
    if (k % 500 < 100) u[static_cast<std::size_t>(k)] = 1.3 * amp * std::sin(0.05 * k);                  // beyond the grid
    if (k % 1000 == 999) u[static_cast<std::size_t>(k)] = -u[static_cast<std::size_t>(k)];               // steps
  }
  return u;
}

}  // namespace

TEST_CASE("Preisach prefix form equals the relay definition (random grids, weights, inputs)") {
  INFO("seed " << test_util::seed());
  std::mt19937 rng(test_util::seed());
  const int cases = test_util::count(20);
  for (int c = 0; c < cases; ++c) {
    const int n = 1 + c % 24;
    Eigen::VectorXd e = uniform_edges(n, -10, 10);
    std::uniform_real_distribution<double> jitter(-0.3, 0.3);
    for (int i = 1; i < n; ++i) e(i) += jitter(rng) * 20.0 / n;  // non-uniform, still increasing
    const Eigen::VectorXd w = random_weights(rng, n);
    piezo_uio::Preisach<double, 24> fixed;
    piezo_uio::Preisach<double, Eigen::Dynamic> dyn;
    REQUIRE(fixed.configure(e, w) == ConfigStatus::Ok);
    REQUIRE(dyn.configure(e, w) == ConfigStatus::Ok);
    BruteForcePreisach ref(e, w);
    const std::vector<double> u = hard_input(rng, 3000, 10.0);
    for (std::size_t k = 0; k < u.size(); ++k) {
      const double g = ref.step(u[k]);
      INFO("case " << c << " n " << n << " sample " << k << " u " << u[k]);
      // sums of <= 300 weights below 1 in another order: 1e-12 um is ~1000 ulp at these magnitudes
      REQUIRE(fixed.step(u[k]) == doctest::Approx(g).epsilon(0).scale(1).epsilon(1e-12));
      REQUIRE(dyn.step(u[k]) == fixed.output());
    }
  }
}

TEST_CASE("Preisach with PI-equivalent weights is that PI on grid inputs") {
  // Play radius r = m h (h the cell width) is the diagonal i - j = 2m of relays, each with weight h w_m,
  // exactly when the input sits on the edges e_0..e_N (docs/hysteresis.md's demagnetised state is the
  // plays' s[-1] = 0).
  const int n = 20;
  const Eigen::VectorXd e = uniform_edges(n, -10, 10);
  const double h = 1.0;
  Eigen::VectorXd r(4), wpi(4);
  r << 0, 1, 2, 3;
  wpi << 1.0, 0.5, 0.3, 0.2;
  Eigen::VectorXd mu = Eigen::VectorXd::Zero(n * (n + 1) / 2);
  int k = 0;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j <= i; ++j, ++k)
      if ((i - j) % 2 == 0 && (i - j) / 2 < 4) mu(k) = h * wpi((i - j) / 2);
  piezo_uio::Preisach<double, 20> pr;
  piezo_uio::PrandtlIshlinskii<double, 4> pi;
  REQUIRE(pr.configure(e, mu) == ConfigStatus::Ok);
  REQUIRE(pi.configure(r, wpi) == ConfigStatus::Ok);
  std::mt19937 rng(test_util::seed());
  std::uniform_int_distribution<int> stepd(-2, 2);
  int idx = n / 2;
  for (int s = 0; s < 20000; ++s) {
    idx = std::min(n, std::max(0, idx + stepd(rng)));
    const double u = e(idx);
    INFO("sample " << s << " u " << u);
    REQUIRE(pr.step(u) == doctest::Approx(pi.step(u)).epsilon(0).scale(1).epsilon(1e-12));
  }
}

TEST_CASE("Preisach: return-point memory, wiping out, saturation outside the grid") {
  std::mt19937 rng(test_util::seed() + 1);
  const int n = 16;
  const Eigen::VectorXd e = uniform_edges(n, -10, 10);
  const Eigen::VectorXd w = random_weights(rng, n);
  piezo_uio::Preisach<double, 16> p;
  REQUIRE(p.configure(e, w) == ConfigStatus::Ok);
  CHECK(p.output() == 0.0);
  // a path up to 6 V, down to -4 V: then a minor loop inside (-4, 6) returns to the same output at -4 V
  for (double u = 0; u <= 6; u += 0.25) p.step(u);
  for (double u = 6; u >= -4; u -= 0.25) p.step(u);
  const double at_b = p.output();
  const Eigen::VectorXi k_b = p.counters();
  for (double u = -4; u <= 3; u += 0.1) p.step(u);
  for (double u = 3; u >= -2; u -= 0.1) p.step(u);
  for (double u = -2; u >= -4; u -= 0.1) p.step(u);
  p.step(-4.0);
  CHECK(p.output() == at_b);  // exact: the same relays are up
  CHECK(p.counters() == k_b);
  // wiping out: above every centre, the history is erased; the output is the all-up one
  double all_up = 0;
  for (Eigen::Index i = 0; i < w.size(); ++i) all_up += w(i);
  piezo_uio::Preisach<double, 16> fresh;
  REQUIRE(fresh.configure(e, w) == ConfigStatus::Ok);
  const double g_top = p.step(9.5);  // above c_15 = 9.375: every relay up
  CHECK(fresh.step(9.5) == g_top);
  CHECK(p.step(50.0) == g_top);     // saturated: no change further out
  CHECK(p.step(1e30) == g_top);
  // all relays down below c_0
  const double g_bottom = p.step(-9.5);
  CHECK(p.step(-1e30) == g_bottom);
  double initially_up = 0;
  int kk = 0;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j <= i; ++j, ++kk)
      if ((e(i) + e(i + 1)) / 2 + (e(j) + e(j + 1)) / 2 < 0) initially_up += w(kk);
  CHECK(g_bottom == doctest::Approx(-initially_up).epsilon(1e-14));
  CHECK(g_top == doctest::Approx(all_up - initially_up).epsilon(1e-14));
  // non-finite input: relays and output held
  CHECK(p.step(NAN) == g_bottom);
  CHECK(p.step(INFINITY) == g_bottom);
  p.reset();
  CHECK(p.output() == 0.0);
}

TEST_CASE("Preisach configuration is validated") {
  piezo_uio::Preisach<double, 8> p;
  Eigen::VectorXd e = uniform_edges(4, -1, 1);
  CHECK(p.configure(e, Eigen::VectorXd::Ones(10)) == ConfigStatus::Ok);
  CHECK(p.configured());
  CHECK(p.configure(e, Eigen::VectorXd::Ones(9)) == ConfigStatus::SizeMismatch);
  CHECK_FALSE(p.configured());
  CHECK(p.configure(Eigen::VectorXd::Ones(1), Eigen::VectorXd::Ones(0)) == ConfigStatus::SizeMismatch);
  Eigen::VectorXd bad = e;
  bad(2) = bad(1);
  CHECK(p.configure(bad, Eigen::VectorXd::Ones(10)) == ConfigStatus::BadEdges);
  bad(2) = NAN;
  CHECK(p.configure(bad, Eigen::VectorXd::Ones(10)) == ConfigStatus::NonFinite);
  Eigen::VectorXd wn = Eigen::VectorXd::Ones(10);
  wn(3) = INFINITY;
  CHECK(p.configure(e, wn) == ConfigStatus::NonFinite);
  CHECK(p.configure(uniform_edges(9, -1, 1), Eigen::VectorXd::Ones(45)) == ConfigStatus::TooManyCells);
  CHECK(p.step(1.0) == 0.0);  // unconfigured: output stays 0
}

TEST_CASE("creep step response is the analytic sum of first-order modes") {
  const double ts = 5e-5;
  Eigen::Vector3d tau(0.01, 0.1, 1.0), c(0.02, 0.03, -0.01);
  piezo_uio::Creep<double, 4> cr;
  REQUIRE(cr.configure(tau, c, ts) == ConfigStatus::Ok);
  for (int k = 0; k < 40000; ++k) {
    const double g = cr.step(2.0);
    double expect = 2.0;
    for (int m = 0; m < 3; ++m) expect += c(m) * 2.0 * (1 - std::pow(std::exp(-ts / tau(m)), k + 1));
    INFO("k " << k);
    REQUIRE(g == doctest::Approx(expect).epsilon(0).scale(1).epsilon(1e-12));  // 4e4 recursions: ~1e-13
  }
  CHECK(cr.configure(tau, c, 0.0) == ConfigStatus::BadTimeConstants);
  Eigen::Vector3d bad_tau(0.01, -1, 1);
  CHECK(cr.configure(bad_tau, c, ts) == ConfigStatus::BadTimeConstants);
  CHECK(cr.configure(Eigen::VectorXd::Ones(5), Eigen::VectorXd::Ones(5), ts) == ConfigStatus::TooManyModes);
  CHECK(cr.configure(tau, Eigen::Vector2d(1, 1), ts) == ConfigStatus::SizeMismatch);
  Eigen::Vector3d rates(0.5, 0.0, 0.1);
  CHECK(cr.configure_rates(rates, c) == ConfigStatus::BadTimeConstants);
  rates(1) = 1.5;
  CHECK(cr.configure_rates(rates, c) == ConfigStatus::BadTimeConstants);
  REQUIRE(cr.configure(Eigen::VectorXd(0), Eigen::VectorXd(0), ts) == ConfigStatus::Ok);
  CHECK(cr.step(3.0) == 3.0);  // no modes: the identity
}

TEST_CASE("asymmetric PI is the PI plus its polynomial") {
  Eigen::VectorXd r, w;
  test_util::paper_like_pi(r, w);
  Eigen::Vector3d poly(0.01, -0.002, 1e-4);
  piezo_uio::AsymmetricPI<double, 15> api;
  piezo_uio::PrandtlIshlinskii<double, 15> pi;
  REQUIRE(api.configure(r, w, poly) == ConfigStatus::Ok);
  REQUIRE(pi.configure(r, w) == ConfigStatus::Ok);
  std::mt19937 rng(test_util::seed());
  for (double u : test_util::random_signal(rng, 5000, 10.0)) {
    const double p = 0.01 * u * u - 0.002 * u * u * u + 1e-4 * u * u * u * u;
    REQUIRE(api.step(u) == doctest::Approx(pi.step(u) + p).epsilon(0).scale(1).epsilon(1e-12));
  }
  const double held = api.output();
  CHECK(api.step(NAN) == held);
  CHECK(api.configure(r, w, Eigen::Vector4d::Ones()) == ConfigStatus::SizeMismatch);
  CHECK(api.configure(r, w, Eigen::Vector2d(1, NAN)) == ConfigStatus::NonFinite);
}

TEST_CASE("hysteresis operator: kinds, creep after any kind, a non-finite input holds h while creep runs") {
  using Op = piezo_uio::HysteresisOperator<double, 15, 24, 4>;
  Op op;
  CHECK_FALSE(op.configured());
  Eigen::VectorXd r(1), w(1);
  r << 0;
  w << 1;
  REQUIRE(op.configure_pi(r, w) == ConfigStatus::Ok);
  CHECK(op.kind() == HysteresisKind::PI);
  const double ts = 1e-3;
  Eigen::Vector2d tau(0.01, 0.05), c(0.1, 0.05);
  REQUIRE(op.configure_creep(tau, c, ts) == ConfigStatus::Ok);
  CHECK(op.has_creep());
  op.step(1.0);
  const double h = op.hysteresis_output();
  CHECK(h == 1.0);
  // NaN input: h held at 1 V, creep keeps converging to (1 + 0.15) h
  double g = 0;
  for (int k = 0; k < 2000; ++k) g = op.step(NAN);
  CHECK(op.hysteresis_output() == 1.0);
  CHECK(g == doctest::Approx(1.15).epsilon(1e-12));
  // failed creep configuration: no creep
  CHECK(op.configure_creep(Eigen::Vector2d(-1, 1), c, ts) == ConfigStatus::BadTimeConstants);
  CHECK_FALSE(op.has_creep());
  // preisach kind
  const Eigen::VectorXd e = uniform_edges(20, -10, 10);
  REQUIRE(op.configure_preisach(e, Eigen::VectorXd::Constant(210, 0.1)) == ConfigStatus::Ok);
  CHECK(op.kind() == HysteresisKind::Preisach);
  CHECK(op.configure_preisach(uniform_edges(25, -10, 10), Eigen::VectorXd::Constant(325, 0.1)) ==
        ConfigStatus::TooManyCells);
  CHECK_FALSE(op.configured());
  // a build without Preisach / PI / creep storage refuses those kinds
  piezo_uio::HysteresisOperator<float, 4, 0, 0> small;
  CHECK(small.configure_preisach(e, Eigen::VectorXd::Constant(210, 0.1)) == ConfigStatus::TooManyCells);
  CHECK(small.configure_creep(tau, c, ts) == ConfigStatus::TooManyModes);
  CHECK(small.configure_creep(Eigen::VectorXd(0), Eigen::VectorXd(0), ts) == ConfigStatus::Ok);
  piezo_uio::HysteresisOperator<float, 0, 4, 1> nopi;
  CHECK(nopi.configure_pi(r, w) == ConfigStatus::TooManyHysterons);
  static_assert(sizeof(piezo_uio::HysteresisOperator<float, 0, 4, 0>) < sizeof(piezo_uio::HysteresisOperator<float, 16, 4, 0>),
                "a size-0 kind takes no storage");
}

TEST_CASE("front end with classical PIs is bit for bit the HysteresisMatrix, and in the observer too") {
  Eigen::VectorXd r, w;
  test_util::paper_like_pi(r, w);
  piezo_uio::HysteresisMatrix<double, 15> hm;
  piezo_uio::GeneralFrontEnd<double> fe;
  for (int t = 0; t < 4; ++t) {
    REQUIRE(hm.configure(t, r, w * (t + 1)) == ConfigStatus::Ok);
    REQUIRE(fe.configure(t, r, w * (t + 1)) == ConfigStatus::Ok);
  }
  std::mt19937 rng(test_util::seed());
  const auto uy = hard_input(rng, 5000, 10), uz = hard_input(rng, 5000, 10);
  for (std::size_t k = 0; k < uy.size(); ++k) {
    const double a = k % 301 == 0 ? NAN : uy[k], b = k % 307 == 0 ? INFINITY : uz[k];
    REQUIRE(hm.step(a, b) == fe.step(a, b));
  }
  // observer: default front end vs the general one configured as classical PIs
  const int nw = 7, nx = 5;
  std::srand(test_util::seed());
  const Eigen::MatrixXd ao = 0.9 * Eigen::MatrixXd::Random(nw, nw) / nw, bo = Eigen::MatrixXd::Random(nw, 6),
                        co = Eigen::MatrixXd::Random(4 + nx, nw), d_o = Eigen::MatrixXd::Random(4 + nx, 6),
                        cp = Eigen::MatrixXd::Random(2, nw), dp = Eigen::MatrixXd::Random(2, 4);
  piezo_uio::PaperObserverd paper;
  piezo_uio::GeneralObserver<double> general;
  REQUIRE(paper.configure(ao, bo, co, d_o, cp, dp) == ConfigStatus::Ok);
  REQUIRE(general.configure(ao, bo, co, d_o, cp, dp) == ConfigStatus::Ok);
  for (int t = 0; t < 4; ++t) {
    REQUIRE(paper.hysteresis().configure(t, r, w) == ConfigStatus::Ok);
    REQUIRE(general.hysteresis().configure(t, r, w) == ConfigStatus::Ok);
  }
  paper.reset();
  general.reset();
  for (std::size_t k = 0; k < uy.size(); ++k) {
    const double a = k % 301 == 0 ? NAN : uy[k], y = k % 409 == 0 ? NAN : 0.1 * uz[k];
    REQUIRE(paper.step(a, uz[k], y, 0.2) == general.step(a, uz[k], y, 0.2));
    REQUIRE(paper.force() == general.force());
    REQUIRE(paper.state() == general.state());
  }
}

TEST_CASE("front end: each input drives its two transfers, a non-finite one holds only those") {
  piezo_uio::FrontEnd<double, Eigen::Dynamic, Eigen::Dynamic, 4> fe;
  const Eigen::VectorXd e = uniform_edges(20, -10, 10);
  std::mt19937 rng(7);
  const Eigen::VectorXd mu = random_weights(rng, 20);
  Eigen::VectorXd r, w;
  test_util::paper_like_pi(r, w);
  REQUIRE(fe.configure_preisach(piezo_uio::kYY, e, mu) == ConfigStatus::Ok);
  REQUIRE(fe.configure_pi(piezo_uio::kYZ, r, w * -0.05) == ConfigStatus::Ok);
  REQUIRE(fe.configure_api(piezo_uio::kZY, r, w * 0.02, Eigen::Vector2d(0.01, 0.001)) == ConfigStatus::Ok);
  REQUIRE(fe.configure_preisach(piezo_uio::kZZ, e, mu * 0.9) == ConfigStatus::Ok);
  REQUIRE(fe.configure_creep(piezo_uio::kZZ, Eigen::Vector2d(0.02, 0.3), Eigen::Vector2d(0.05, 0.02), 5e-5) ==
          ConfigStatus::Ok);
  CHECK(fe.configured());
  CHECK(fe.configure_pi(4, r, w) == ConfigStatus::SizeMismatch);
  piezo_uio::Preisach<double, Eigen::Dynamic> yy, zz;
  piezo_uio::PrandtlIshlinskii<double, Eigen::Dynamic> yz;
  piezo_uio::AsymmetricPI<double, Eigen::Dynamic> zy;
  piezo_uio::Creep<double, 2> zz_creep;
  REQUIRE(yy.configure(e, mu) == ConfigStatus::Ok);
  REQUIRE(zz.configure(e, mu * 0.9) == ConfigStatus::Ok);
  REQUIRE(yz.configure(r, w * -0.05) == ConfigStatus::Ok);
  REQUIRE(zy.configure(r, w * 0.02, Eigen::Vector2d(0.01, 0.001)) == ConfigStatus::Ok);
  REQUIRE(zz_creep.configure(Eigen::Vector2d(0.02, 0.3), Eigen::Vector2d(0.05, 0.02), 5e-5) == ConfigStatus::Ok);
  const auto uy = hard_input(rng, 5000, 10), uz = hard_input(rng, 5000, 10);
  for (std::size_t k = 0; k < uy.size(); ++k) {
    const double a = k % 301 < 3 ? NAN : uy[k], b = k % 307 < 2 ? -INFINITY : uz[k];
    const Eigen::Vector4d g = fe.step(a, b);
    const double hzz = zz.step(b);  // (held on a non-finite b; the creep runs on the held value)
    REQUIRE(g(0) == yy.step(a));
    REQUIRE(g(1) == yz.step(b));
    REQUIRE(g(2) == zy.step(a));
    REQUIRE(g(3) == doctest::Approx(zz_creep.step(hzz)).epsilon(0).scale(1).epsilon(1e-14));
  }
  fe.reset();
  CHECK(fe.output() == Eigen::Vector4d::Zero());
}

TEST_CASE("float build of the general front end follows double within float rounding") {
  piezo_uio::GeneralFrontEnd<float> ff;
  piezo_uio::GeneralFrontEnd<double> fd;
  const Eigen::VectorXd e = uniform_edges(24, -10, 10);
  std::mt19937 rng(3);
  const Eigen::VectorXd mu = random_weights(rng, 24) * 0.1;
  for (int t = 0; t < 4; ++t) {
    REQUIRE(ff.configure_preisach(t, e.cast<float>(), mu.cast<float>()) == ConfigStatus::Ok);
    REQUIRE(fd.configure_preisach(t, e, mu) == ConfigStatus::Ok);
    REQUIRE(ff.configure_creep(t, Eigen::Vector2d(0.02, 0.3), Eigen::Vector2d(0.05, 0.02), 5e-5) == ConfigStatus::Ok);
    REQUIRE(fd.configure_creep(t, Eigen::Vector2d(0.02, 0.3), Eigen::Vector2d(0.05, 0.02), 5e-5) == ConfigStatus::Ok);
  }
  const auto u = hard_input(rng, 20000, 10);
  double worst = 0;
  for (double x : u) {
    // centres in float can round across an input that double puts on the other side: keep inputs off
    // the centres by more than float resolution
    const double xr = std::round(x * 1.2 + 0.5) / 1.2 - 0.5 / 1.2 + 0.01;
    const auto gf = ff.step(static_cast<float>(xr), static_cast<float>(xr));
    const auto gd = fd.step(xr, xr);
    worst = std::max(worst, (gf.cast<double>() - gd).cwiseAbs().maxCoeff());
  }
  CHECK(worst < 1e-4);  // outputs ~10 um, 300 float additions: ~1e-5 um
}
