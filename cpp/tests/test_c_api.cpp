// The C API (cpp/src/piezo_uio_c.h) on the host, with the hand-written fixture c_api_test_params.hpp:
// it reproduces piezo_uio::Observer step for step (non-finite inputs included), resets, refuses bad
// arguments, and draws its contexts from the static pool (PIEZO_UIO_MAX_CONTEXTS = 2 in this build).
// Built with EIGEN_RUNTIME_NO_MALLOC and without NDEBUG: any allocation in init or step aborts.
//   piezo_uio_c_api_tests [doctest options] [-- --seed N --count N]
#include <doctest/doctest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <random>

#include <piezo_uio/exported_observer.hpp>
#include <piezo_uio/flash_observer.hpp>
#include "piezo_uio_c.h"

extern "C" int c_api_smoke_from_c(void);  // test_c_api_c.c: the header used from C

namespace {

unsigned arg_value(const char* name, unsigned fallback) {
  // seed and count from the environment (PIEZO_UIO_TEST_SEED / _COUNT), so a failing input can be replayed
  const char* v = std::getenv(name);
  return v != nullptr ? static_cast<unsigned>(std::strtoul(v, nullptr, 10)) : fallback;
}

struct Released {
  piezo_uio_ctx* ctx{nullptr};
  ~Released() { piezo_uio_release(ctx); }
};

}  // namespace

TEST_CASE("C API: the header compiles and works from C") { CHECK(c_api_smoke_from_c() == 0); }

TEST_CASE("C API: init, design information, status strings") {
  Released a;
  REQUIRE(piezo_uio_init(&a.ctx) == PIEZO_UIO_OK);
  REQUIRE(a.ctx != nullptr);
  CHECK(piezo_uio_sample_time() == doctest::Approx(5e-5));
  CHECK(std::strcmp(piezo_uio_method(), "test") == 0);
  CHECK(piezo_uio_internal_states() == 4);
  CHECK(std::strcmp(piezo_uio_status_string(PIEZO_UIO_OK), "ok") == 0);
  CHECK(std::strcmp(piezo_uio_status_string(PIEZO_UIO_VOLTAGE_HELD | PIEZO_UIO_MEASUREMENT_PREDICTED),
                    "measurement not finite: predicted") == 0);
  CHECK(piezo_uio_status_string(12345) != nullptr);
}

TEST_CASE("C API: step for step equal to piezo_uio::ExportedObserver, non-finite inputs included") {
  const unsigned seed = arg_value("PIEZO_UIO_TEST_SEED", 6);
  const int count = static_cast<int>(arg_value("PIEZO_UIO_TEST_COUNT", 5000));
  INFO("seed " << seed << ", count " << count << " (PIEZO_UIO_TEST_SEED / PIEZO_UIO_TEST_COUNT)");
  piezo_uio::ExportedObserver<true> ref;  // the documented C++ path (owned matrices, the header's front end)
  REQUIRE(ref.configure() == piezo_uio::ConfigStatus::Ok);
  Released a;
  REQUIRE(piezo_uio_init(&a.ctx) == PIEZO_UIO_OK);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> volt(-6.0, 6.0), disp(-3.0, 3.0), coin(0.0, 1.0);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  double worst = 0;
  for (int k = 0; k < count; ++k) {
    double uy = volt(rng), uz = volt(rng), y = disp(rng), z = disp(rng);
    if (coin(rng) < 0.02) uy = nan;
    if (coin(rng) < 0.02) z = std::numeric_limits<double>::infinity();
    const auto s_ref = ref.step(uy, uz, y, z);
    double fy = 1, fz = 1, yh = 1, zh = 1;
    const int s = piezo_uio_step(a.ctx, uy, uz, y, z, &fy, &fz);
    REQUIRE(piezo_uio_displacement(a.ctx, &yh, &zh) == PIEZO_UIO_OK);
    INFO("sample " << k << ": U = (" << uy << ", " << uz << "), delta = (" << y << ", " << z << ")");
    REQUIRE(s == static_cast<int>(s_ref));
    const double e = std::fabs(fy - ref.force()(0)) + std::fabs(fz - ref.force()(1)) +
                     std::fabs(yh - ref.displacement()(0)) + std::fabs(zh - ref.displacement()(1));
    worst = std::max(worst, e);
    REQUIRE(e <= 1e-12 * (1.0 + ref.force().norm()));
  }
  MESSAGE("max |C API - Observer| = " << worst);
}

TEST_CASE("SparseFlashObserver (the C API's step) equals the dense FlashObserver, non-finite inputs included") {
  namespace ex = piezo_uio::exported;
  ex::FlashObserver dense;
  ex::SparseFlashObserver sparse;
  REQUIRE(ex::configure_exported(dense) == piezo_uio::ConfigStatus::Ok);
  REQUIRE(ex::configure_exported(sparse) == piezo_uio::ConfigStatus::Ok);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> volt(-6.0, 6.0), disp(-3.0, 3.0), coin(0.0, 1.0);
  for (int k = 0; k < 3000; ++k) {
    double uy = volt(rng), uz = volt(rng), y = disp(rng), z = disp(rng);
    if (coin(rng) < 0.03) uz = std::numeric_limits<double>::quiet_NaN();
    if (coin(rng) < 0.03) y = -std::numeric_limits<double>::infinity();
    INFO("sample " << k);
    REQUIRE(sparse.step(uy, uz, y, z) == dense.step(uy, uz, y, z));
    const double scale = 1.0 + dense.internal_state().norm() + dense.force().norm();
    REQUIRE((sparse.force() - dense.force()).norm() <= 1e-12 * scale);
    REQUIRE((sparse.displacement() - dense.displacement()).norm() <= 1e-12 * scale);
    REQUIRE((sparse.internal_state() - dense.internal_state()).norm() <= 1e-12 * scale);
  }
}

TEST_CASE("C API: reset returns to the initial state") {
  Released a;
  REQUIRE(piezo_uio_init(&a.ctx) == PIEZO_UIO_OK);
  double first[50][2], fy, fz;
  for (int k = 0; k < 50; ++k) {
    REQUIRE(piezo_uio_step(a.ctx, 3.0 * std::sin(0.1 * k), -2.0, 0.1 * k, 0.2, &first[k][0], &first[k][1]) ==
            PIEZO_UIO_OK);
  }
  REQUIRE(piezo_uio_reset(a.ctx) == PIEZO_UIO_OK);
  for (int k = 0; k < 50; ++k) {
    REQUIRE(piezo_uio_step(a.ctx, 3.0 * std::sin(0.1 * k), -2.0, 0.1 * k, 0.2, &fy, &fz) == PIEZO_UIO_OK);
    CHECK(fy == first[k][0]);
    CHECK(fz == first[k][1]);
  }
}

TEST_CASE("C API: bad arguments, released contexts and the static pool") {
  double fy = 7, fz = 7;
  CHECK(piezo_uio_init(nullptr) == PIEZO_UIO_INVALID_ARGUMENT);
  CHECK(piezo_uio_step(nullptr, 0, 0, 0, 0, &fy, &fz) == PIEZO_UIO_INVALID_ARGUMENT);
  CHECK(fy == 0);
  CHECK(fz == 0);
  CHECK(piezo_uio_reset(nullptr) == PIEZO_UIO_INVALID_ARGUMENT);
  piezo_uio_release(nullptr);  // no effect

  piezo_uio_ctx *a = nullptr, *b = nullptr, *c = reinterpret_cast<piezo_uio_ctx*>(&fy);
  REQUIRE(piezo_uio_init(&a) == PIEZO_UIO_OK);
  CHECK(piezo_uio_step(a, 0, 0, 0, 0, nullptr, &fz) == PIEZO_UIO_INVALID_ARGUMENT);
  REQUIRE(piezo_uio_init(&b) == PIEZO_UIO_OK);
  CHECK(a != b);
  CHECK(piezo_uio_init(&c) == PIEZO_UIO_NO_FREE_CONTEXT);
  CHECK(c == nullptr);
  piezo_uio_release(b);
  fy = fz = 7;
  CHECK(piezo_uio_step(b, 1, 1, 0, 0, &fy, &fz) == PIEZO_UIO_NOT_CONFIGURED);
  CHECK(fy == 0);
  CHECK(fz == 0);
  CHECK(piezo_uio_reset(b) == PIEZO_UIO_NOT_CONFIGURED);
  REQUIRE(piezo_uio_init(&c) == PIEZO_UIO_OK);
  CHECK(c == b);
  piezo_uio_release(a);
  piezo_uio_release(c);
}

#ifdef EIGEN_RUNTIME_NO_MALLOC
TEST_CASE("C API: no heap in init, step, reset") {
  Eigen::internal::set_is_malloc_allowed(false);
  Released a;
  REQUIRE(piezo_uio_init(&a.ctx) == PIEZO_UIO_OK);
  double fy, fz;
  for (int k = 0; k < 100; ++k) piezo_uio_step(a.ctx, 0.05 * k, -0.03 * k, 0.01, k % 7 ? 0.02 : NAN, &fy, &fz);
  piezo_uio_reset(a.ctx);
  Eigen::internal::set_is_malloc_allowed(true);
  CHECK(std::isfinite(fy));
}

TEST_CASE("ExportedObserver: no heap in configure, step, reset") {
  piezo_uio::ExportedObserver<true> obs;  // (constructed before: no heap after construction)
  Eigen::internal::set_is_malloc_allowed(false);
  const bool ok = obs.configure() == piezo_uio::ConfigStatus::Ok;
  for (int k = 0; k < 100; ++k) obs.step(0.05 * k, -0.03 * k, 0.01, k % 7 ? 0.02 : NAN);
  const double f = obs.force()(0) + obs.state()(0);
  obs.reset();
  Eigen::internal::set_is_malloc_allowed(true);
  CHECK(ok);
  CHECK(std::isfinite(f));
}
#endif

#if defined(PIEZO_UIO_PARAMS_HAS_FRONT_END)
TEST_CASE("C API with a version 2 front end: the exported front end is the one configured by hand") {
  namespace p = piezo_uio_params;
  using piezo_uio::ConfigStatus;
  // time constants of the fixture's creep rates: b = 1 - exp(-Ts / tau) for tau = 0.01, 0.1 (yy), 0.02 (zz)
  piezo_uio::FrontEnd<double, Eigen::Dynamic, Eigen::Dynamic, 4> fe;
  Eigen::VectorXd e_yy(5), e_zz(4), w_yy(10), w_zz(6), r_yz(2), wt_yz(2), r_zy(3), wt_zy(3);
  e_yy << -6, -3, 0, 3, 6;
  e_zz << -5, -1, 1, 5;
  w_yy << 1.5, 0.3, 1.4, 0.1, 0.25, 1.6, 0.05, 0.1, 0.2, 1.2;
  w_zz << 2.0, 0.4, 1.0, 0.1, 0.3, 2.2;
  r_yz << 0.0, 0.5;
  wt_yz << 0.05, 0.01;
  r_zy << 0.0, 1.0, 2.5;
  wt_zy << -0.04, -0.01, -0.005;
  #if defined(PIEZO_UIO_PARAMS_HAS_EVERETT)
  REQUIRE(fe.configure_everett(0, e_yy, w_yy, 0.5) == ConfigStatus::Ok);  // kEverettLinear[0]
#else
  REQUIRE(fe.configure_preisach(0, e_yy, w_yy, 0.5) == ConfigStatus::Ok);  // kPreisachLinear[0]
#endif
  REQUIRE(fe.configure_creep(0, Eigen::Vector2d(0.01, 0.1), Eigen::Vector2d(0.05, 0.02), p::kTs) == ConfigStatus::Ok);
  REQUIRE(fe.configure_pi(1, r_yz, wt_yz) == ConfigStatus::Ok);
  REQUIRE(fe.configure_api(2, r_zy, wt_zy, Eigen::Vector2d(0.003, -0.0004)) == ConfigStatus::Ok);
  REQUIRE(fe.configure_preisach(3, e_zz, w_zz) == ConfigStatus::Ok);
  Eigen::VectorXd tau_zz(1), c_zz(1);
  tau_zz << 0.02;
  c_zz << -0.03;
  REQUIRE(fe.configure_creep(3, tau_zz, c_zz, p::kTs) == ConfigStatus::Ok);
  piezo_uio::exported::BasicObserver<true> obs;
  REQUIRE(piezo_uio::exported::configure_exported(obs) == ConfigStatus::Ok);
#if defined(PIEZO_UIO_PARAMS_HAS_EVERETT)
  CHECK(obs.hysteresis()[0].kind() == piezo_uio::HysteresisKind::Everett);
  CHECK(obs.hysteresis()[3].kind() == piezo_uio::HysteresisKind::Preisach);
#else
  CHECK(obs.hysteresis()[0].kind() == piezo_uio::HysteresisKind::Preisach);
#endif
  CHECK(obs.hysteresis()[2].kind() == piezo_uio::HysteresisKind::API);
  CHECK(obs.hysteresis()[3].has_creep());
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> volt(-8.0, 8.0);
  for (int k = 0; k < 3000; ++k) {
    const double uy = k % 50 == 0 ? NAN : volt(rng), uz = volt(rng);
    obs.step(uy, uz, 0.1, 0.2);
    if (std::isfinite(uy)) fe.step(uy, uz); else fe.hold();  // the observer holds both U on a non-finite one
    INFO("sample " << k);
    // rates given vs computed from tau (expm1 in both, rounded once to double): ~1e-16 relative
    for (int t = 0; t < 4; ++t) REQUIRE(obs.hysteresis().output()(t) == doctest::Approx(fe.output()(t)).epsilon(1e-13));
  }
}
#endif

TEST_CASE("C API: the remanent start equals the C++ path (search, excursion, settling), then step for step") {
  piezo_uio::ExportedObserver<true> ref;
  REQUIRE(ref.configure() == piezo_uio::ConfigStatus::Ok);
  Released a;
  REQUIRE(piezo_uio_init(&a.ctx) == PIEZO_UIO_OK);
  const int n = piezo_uio_settle_samples();
  CHECK(n > 0);
  // a displacement at rest that an excursion explains: the rest of the excursion (2.2 V, -1.3 V)
  double d[2];
  piezo_uio::rest_displacement(ref.hysteresis(), 2.2, -1.3, d);
  double v[2] = {0, 0}, rem[2] = {0, 0};
  REQUIRE(piezo_uio_start_at_rest(a.ctx, d[0], d[1], v, rem) == PIEZO_UIO_OK);
  CHECK(rem[0] == doctest::Approx(d[0]).scale(1).epsilon(1e-3));  // (the search's grid: ~1 mV)
  CHECK(rem[1] == doctest::Approx(d[1]).scale(1).epsilon(1e-3));
  const double lo[2] = {-10, -10}, hi[2] = {10, 10};  // (the fixtures carry no voltage range: +-10 V)
  double vr[2], rr[2];
  REQUIRE(piezo_uio::find_rest_excursion(ref.hysteresis(), d[0], d[1], lo, hi, vr, rr) == piezo_uio::StartStatus::Ok);
  CHECK(vr[0] == v[0]);
  CHECK(vr[1] == v[1]);
  REQUIRE(ref.start_at_rest(vr[0], vr[1], n, d[0], d[1]) == piezo_uio::StartStatus::Ok);
  for (int k = 0; k < 500; ++k) {
    const double uy = 3 * std::sin(0.01 * k), uz = -2 * std::sin(0.013 * k), y = d[0] + 0.01 * k, z = d[1];
    ref.step(uy, uz, y, z);
    double fy, fz;
    piezo_uio_step(a.ctx, uy, uz, y, z, &fy, &fz);
    REQUIRE(std::fabs(fy - ref.force()(0)) + std::fabs(fz - ref.force()(1)) <= 1e-12 * (1.0 + ref.force().norm()));
  }
  // a known excursion, settled on the prediction; (0, 0) is the reset state
  REQUIRE(piezo_uio_set_initial_state(a.ctx, 0.0, 0.0) == PIEZO_UIO_OK);
  double fy = 1, fz = 1;
  piezo_uio::ExportedObserver<true> fresh;
  REQUIRE(fresh.configure() == piezo_uio::ConfigStatus::Ok);
  fresh.step(1.0, 1.0, 0.5, 0.5);
  piezo_uio_step(a.ctx, 1.0, 1.0, 0.5, 0.5, &fy, &fz);
  CHECK(fy == doctest::Approx(fresh.force()(0)).epsilon(1e-12));
  REQUIRE(piezo_uio_set_initial_state(a.ctx, 4.0, -4.0) == PIEZO_UIO_OK);
  // refusals
  const double nan = std::numeric_limits<double>::quiet_NaN();
  CHECK(piezo_uio_set_initial_state(a.ctx, nan, 0.0) == PIEZO_UIO_INVALID_ARGUMENT);
  CHECK(piezo_uio_set_initial_state(nullptr, 0.0, 0.0) == PIEZO_UIO_INVALID_ARGUMENT);
  CHECK(piezo_uio_start_at_rest(a.ctx, nan, 0.0, nullptr, nullptr) == PIEZO_UIO_INVALID_ARGUMENT);
  CHECK(piezo_uio_start_at_rest(nullptr, 0.0, 0.0, nullptr, nullptr) == PIEZO_UIO_INVALID_ARGUMENT);
  CHECK(piezo_uio_start_at_rest(a.ctx, 0.0, 0.0, nullptr, nullptr) == PIEZO_UIO_OK);
}
