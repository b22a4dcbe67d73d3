#include <piezo_uio/exported_observer.hpp>  // with "observer_params.hpp" from piezo-uio export-header

#include <cstdio>

int main() {
  // The exported design, whatever the model's hysteresis (pi, api, preisach, everett, with or without
  // creep): fixed sizes from the header, no heap, configured from its constexpr arrays.
  piezo_uio::ExportedObserver<> obs;
  if (obs.configure() != piezo_uio::ConfigStatus::Ok) return 1;
  // Every Ts (piezo_uio_params::kTs, 50 us for paper): the applied voltages [V], the measured
  // displacements [um].
  for (int k = 0; k < 2000; ++k) {
    const piezo_uio::StepStatus s = obs.step(5.0, 0.0, 27.6, -0.36);
    if (s != piezo_uio::StepStatus::Ok) std::printf("step %d: status %d\n", k, static_cast<int>(s));
  }
  const auto F = obs.force();  // [mN]
  std::printf("F_hat = %.3f, %.3f mN\n", static_cast<double>(F(0)), static_cast<double>(F(1)));
  return 0;
}
