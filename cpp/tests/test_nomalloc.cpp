// No heap use in step(): built with EIGEN_RUNTIME_NO_MALLOC and without NDEBUG, the step loops run
// with Eigen's allocation switch off (any allocation inside Eigen then aborts the test).
#include <doctest/doctest.h>

#include <piezo_uio/piezo_uio.hpp>

#include <cmath>

#ifdef NDEBUG
#error "the no-malloc test must be built without NDEBUG (Eigen's check is off under NDEBUG)"
#endif

using piezo_uio::ConfigStatus;

namespace {

// The remanent start of ``obs`` (the search over its front end, then the settling): both Ok; its force.
template <typename ObsT>
double start_at_rest(ObsT& obs) {
  using S = typename ObsT::Vector2::Scalar;
  const S lo[2] = {S(-10), S(-10)}, hi[2] = {S(10), S(10)};
  S v[2] = {S(0), S(0)}, rem[2] = {S(0), S(0)};
  CHECK(piezo_uio::find_rest_excursion(obs.hysteresis(), S(0.3), S(-0.2), lo, hi, v, rem) ==
        piezo_uio::StartStatus::Ok);
  CHECK(obs.start_at_rest(v[0], v[1], 200, S(0.3), S(-0.2)) == piezo_uio::StartStatus::Ok);
  return double(obs.force()(0));
}

struct AllocationGuard {
  AllocationGuard() { Eigen::internal::set_is_malloc_allowed(false); }
  ~AllocationGuard() { Eigen::internal::set_is_malloc_allowed(true); }
};

template <typename PlantT, typename ObsT>
void run_without_heap(PlantT& plant, ObsT& obs) {
  const int n = 12, nw = 18;
  Eigen::MatrixXd ad = 0.5 * Eigen::MatrixXd::Identity(n, n), bd = Eigen::MatrixXd::Ones(n, 4) * 0.1;
  Eigen::MatrixXd c = Eigen::MatrixXd::Ones(2, n), e = Eigen::MatrixXd::Ones(4, 2);
  REQUIRE(plant.configure(ad, bd, c, e) == ConfigStatus::Ok);
  Eigen::VectorXd r = Eigen::VectorXd::LinSpaced(15, 0, 9.3), w = Eigen::VectorXd::Constant(15, 0.2);
  for (int t = 0; t < 4; ++t) {
    REQUIRE(plant.hysteresis().configure(t, r, w) == ConfigStatus::Ok);
    REQUIRE(obs.hysteresis().configure(t, r, w) == ConfigStatus::Ok);
  }
  REQUIRE(obs.configure(0.3 * Eigen::MatrixXd::Identity(nw, nw), Eigen::MatrixXd::Ones(nw, 6),
                        Eigen::MatrixXd::Ones(4 + n, nw), Eigen::MatrixXd::Ones(4 + n, 6),
                        Eigen::MatrixXd::Ones(2, nw), Eigen::MatrixXd::Ones(2, 4)) == ConfigStatus::Ok);
  double acc = 0;
  {
    AllocationGuard guard;
    for (int k = 0; k < 20000; ++k) {
      const double uy = 5 * std::sin(k * 1e-3), uz = 5 * std::cos(k * 1e-3);
      plant.step(uy, uz, 0.1, 0.2);
      const double y = (k % 997 == 0) ? NAN : plant.displacement()(0);  // exercise the prediction path
      obs.step(uy, (k % 1013 == 0) ? NAN : uz, y, plant.displacement()(1));
      acc += obs.force()(0) + obs.state()(0);
    }
    acc += start_at_rest(obs);  // the remanent start: the search and the settling allocate nothing either
    plant.reset();
    obs.reset();
  }
  CHECK(std::isfinite(acc));
}

}  // namespace

TEST_CASE("Eigen's malloc check is active in this build") {
  AllocationGuard guard;
  CHECK_FALSE(Eigen::internal::is_malloc_allowed());
}

TEST_CASE("plant and observer steps allocate nothing (fixed sizes, double and float)") {
  piezo_uio::PaperPlantd plant;
  piezo_uio::PaperObserverd obs;
  run_without_heap(plant, obs);
  piezo_uio::PaperPlantf plantf;
  piezo_uio::PaperObserverf obsf;
  run_without_heap(plantf, obsf);
}

TEST_CASE("dynamic sizes allocate at configure only, never in step") {
  piezo_uio::Plant<double, Eigen::Dynamic, Eigen::Dynamic> plant;
  piezo_uio::Observer<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic> obs;
  run_without_heap(plant, obs);
}

namespace {

template <typename ObsT>
int overflow_without_heap(ObsT& obs) {
  // an unstable design (Ao = 10 I): the state would overflow within a few hundred steps; the recovery
  // (prediction, then a restart from zero) runs with the allocation switch off
  const int n = 12, nw = 18;
  Eigen::VectorXd r = Eigen::VectorXd::LinSpaced(15, 0, 9.3), w = Eigen::VectorXd::Constant(15, 0.2);
  for (int t = 0; t < 4; ++t) REQUIRE(obs.hysteresis().configure(t, r, w) == ConfigStatus::Ok);
  REQUIRE(obs.configure(10.0 * Eigen::MatrixXd::Identity(nw, nw), Eigen::MatrixXd::Ones(nw, 6),
                        Eigen::MatrixXd::Ones(4 + n, nw), Eigen::MatrixXd::Ones(4 + n, 6),
                        Eigen::MatrixXd::Ones(2, nw), Eigen::MatrixXd::Ones(2, 4)) == ConfigStatus::Ok);
  int overflows = 0;
  AllocationGuard guard;
  for (int k = 0; k < 2000; ++k) {
    const auto s = obs.step(1.0, 2.0, (k % 101 == 0) ? 1e300 : 0.1, 0.2);
    overflows += piezo_uio::has(s, piezo_uio::StepStatus::Overflow) ? 1 : 0;
    if (!std::isfinite(obs.force()(0)) || !std::isfinite(obs.state()(0))) return -1;
  }
  return overflows;
}

//! Preisach + creep, asymmetric PI, PI and everett transfers configured (design time, may allocate for dynamic
//! sizes), then plant and observer stepped with the heap switched off.
template <typename PlantT, typename ObsT>
void run_front_end_without_heap(PlantT& plant, ObsT& obs) {
  const Eigen::VectorXd e = Eigen::VectorXd::LinSpaced(25, -10, 10);
  const Eigen::VectorXd mu = Eigen::VectorXd::Constant(300, 0.05);
  Eigen::VectorXd r = Eigen::VectorXd::LinSpaced(15, 0, 9.3), w = Eigen::VectorXd::Constant(15, 0.2);
  const Eigen::Vector2d tau(0.01, 0.2), c(0.05, 0.02), poly(0.01, -0.001);
  for (auto* fe : {&plant.hysteresis(), &obs.hysteresis()}) {
    REQUIRE(fe->configure_preisach(0, e, mu) == ConfigStatus::Ok);
    REQUIRE(fe->configure_creep(0, tau, c, 5e-5) == ConfigStatus::Ok);
    REQUIRE(fe->configure_pi(1, r, w) == ConfigStatus::Ok);
    REQUIRE(fe->configure_api(2, r, w, poly) == ConfigStatus::Ok);
    REQUIRE(fe->configure_everett(3, e, mu, 0.3) == ConfigStatus::Ok);
    REQUIRE(fe->configure_creep(3, tau, c, 5e-5) == ConfigStatus::Ok);
  }
  const int n = 12, nw = 18;
  REQUIRE(plant.configure(0.5 * Eigen::MatrixXd::Identity(n, n), Eigen::MatrixXd::Ones(n, 4) * 0.1,
                          Eigen::MatrixXd::Ones(2, n), Eigen::MatrixXd::Ones(4, 2)) == ConfigStatus::Ok);
  REQUIRE(obs.configure(0.3 * Eigen::MatrixXd::Identity(nw, nw), Eigen::MatrixXd::Ones(nw, 6),
                        Eigen::MatrixXd::Ones(4 + n, nw), Eigen::MatrixXd::Ones(4 + n, 6),
                        Eigen::MatrixXd::Ones(2, nw), Eigen::MatrixXd::Ones(2, 4)) == ConfigStatus::Ok);
  double acc = 0;
  {
    AllocationGuard guard;
    for (int k = 0; k < 20000; ++k) {
      // uz: nested reversals (fills the everett memory) and steps
      const double uy = 12 * std::sin(k * 1e-3), uz = 5 * std::cos(k * 1e-3) * (k % 2 ? 1 : -0.9) + (k % 500 == 0 ? 6 : 0);
      plant.step(k % 991 == 0 ? NAN : uy, uz, 0.1, 0.2);
      obs.step(uy, (k % 1013 == 0) ? NAN : uz, plant.displacement()(0), plant.displacement()(1));
      acc += obs.force()(0) + obs.state()(0);
    }
    acc += start_at_rest(obs);  // the remanent start: the search and the settling allocate nothing either
    plant.reset();
    obs.reset();
  }
  CHECK(std::isfinite(acc));
}

}  // namespace

TEST_CASE("the overflow recovery of step allocates nothing and keeps the state finite") {
  piezo_uio::PaperObserverd obs;
  CHECK(overflow_without_heap(obs) > 0);
  piezo_uio::PaperObserverf obsf;
  CHECK(overflow_without_heap(obsf) > 0);
  piezo_uio::Observer<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic> dyn;
  CHECK(overflow_without_heap(dyn) > 0);
}

TEST_CASE("general front end (Preisach, everett, creep, asymmetric PI): steps allocate nothing, fixed and dynamic") {
  piezo_uio::GeneralPlant<double> plant;
  piezo_uio::GeneralObserver<double> obs;
  run_front_end_without_heap(plant, obs);
  piezo_uio::GeneralPlant<float> plantf;
  piezo_uio::GeneralObserver<float> obsf;
  run_front_end_without_heap(plantf, obsf);
  using FE = piezo_uio::FrontEnd<double, Eigen::Dynamic, Eigen::Dynamic, 4>;
  piezo_uio::Plant<double, Eigen::Dynamic, Eigen::Dynamic, FE> plantd;
  piezo_uio::Observer<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic, FE> obsd;
  run_front_end_without_heap(plantd, obsd);
}
