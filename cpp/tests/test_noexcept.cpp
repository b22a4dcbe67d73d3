// Built with -fno-exceptions -fno-rtti: the core must compile and run as in a firmware build.
#include <piezo_uio/piezo_uio.hpp>

#include <cmath>
#include <cstdio>

int main() {
  piezo_uio::PaperPlantf plant;
  Eigen::Matrix<float, 12, 12> ad = Eigen::Matrix<float, 12, 12>::Identity() * 0.9f;
  Eigen::Matrix<float, 12, 4> bd = Eigen::Matrix<float, 12, 4>::Constant(0.1f);
  Eigen::Matrix<float, 2, 12> c = Eigen::Matrix<float, 2, 12>::Constant(0.1f);
  Eigen::Matrix<float, 4, 2> e = Eigen::Matrix<float, 4, 2>::Constant(-0.5f);
  if (plant.configure(ad, bd, c, e) != piezo_uio::ConfigStatus::Ok) return 1;
  Eigen::Matrix<float, 15, 1> r = Eigen::Matrix<float, 15, 1>::LinSpaced(15, 0.f, 9.f);
  Eigen::Matrix<float, 15, 1> w = Eigen::Matrix<float, 15, 1>::Constant(0.3f);
  for (int t = 0; t < 4; ++t)
    if (plant.hysteresis().configure(t, r, w) != piezo_uio::ConfigStatus::Ok) return 1;
  for (int k = 0; k < 1000; ++k) plant.step(5.f, 0.f, 0.f, 0.f);
  // Steady state: every state x_i = 0.1 (v_yy + v_yz + v_zy + v_zz) / (1 - 0.9) with v_yy = v_zy = g,
  // g = 0.3 sum_k max(0, 5 - r_k) (Uy = 5 V loaded from rest) and v_yz = v_zz = 0 (Uz = 0): y = 2.4 g.
  float g = 0;
  for (int k = 0; k < 15; ++k) g += 0.3f * (5.f - r(k) > 0.f ? 5.f - r(k) : 0.f);
  const float y = plant.displacement()(0);
  if (!(std::fabs(y - 2.4f * g) < 1e-4f * 2.4f * g)) {
    std::printf("noexcept build: y = %g um, expected %g\n", static_cast<double>(y), static_cast<double>(2.4f * g));
    return 1;
  }
  // The general front end (Preisach + creep, asymmetric PI, everett) in the same build.
  piezo_uio::GeneralPlant<float> gplant;
  if (gplant.configure(ad, bd, c, e) != piezo_uio::ConfigStatus::Ok) return 1;
  const Eigen::Matrix<float, 21, 1> edges = Eigen::Matrix<float, 21, 1>::LinSpaced(21, -10.f, 10.f);
  const Eigen::Matrix<float, 210, 1> mu = Eigen::Matrix<float, 210, 1>::Constant(0.01f);
  const Eigen::Vector2f tau(0.01f, 0.1f), cg(0.05f, 0.02f), poly(0.01f, 0.f);
  for (int t = 0; t < 4; ++t) {
    if (gplant.hysteresis().configure_preisach(t, edges, mu) != piezo_uio::ConfigStatus::Ok) return 1;
    if (gplant.hysteresis().configure_creep(t, tau, cg, 5e-5) != piezo_uio::ConfigStatus::Ok) return 1;
  }
  if (gplant.hysteresis().configure_api(1, r, w, poly) != piezo_uio::ConfigStatus::Ok) return 1;
  if (gplant.hysteresis().configure_everett(2, edges, mu, 0.1) != piezo_uio::ConfigStatus::Ok) return 1;
  for (int k = 0; k < 1000; ++k) gplant.step(5.f * std::sin(0.01f * k), 1.f, 0.f, 0.f);
  if (!std::isfinite(gplant.displacement()(0))) return 1;
  std::printf("noexcept build ok: y = %g um (paper PI), %g um (general front end)\n",
              static_cast<double>(plant.displacement()(0)), static_cast<double>(gplant.displacement()(0)));
  return 0;
}
