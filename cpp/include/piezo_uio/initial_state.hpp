// piezo_uio: the remanent initial state of a log that starts at rest (docs/calibration.md, "The initial state"): the
// hysteresis memory state of an earlier excursion, and the search for the excursion whose remanent
// displacement explains the displacement measured at rest.
#pragma once

#include <Eigen/Core>

#include <limits>

#include "detail/common.hpp"

namespace piezo_uio {

//! Lead a front end (HysteresisMatrix, FrontEnd, the flash front end) from its demagnetised state into
//! the state of an earlier excursion v = (v_y, v_z) [V], now at rest at U = 0: the inputs 0 -> v -> 0
//! (the operators are rate independent: one sample per turning point), then the creep modes at their
//! fixed point (the actuator rested long enough for the creep to end). An input with v_j = 0 is not
//! stepped at all (held): its transfers stay in the demagnetised state of reset(). The caller checks v.
template <typename FE, typename Scalar>
inline void set_excursion(FE& fe, Scalar vy, Scalar vz) noexcept {
  constexpr Scalar kHeld = std::numeric_limits<Scalar>::quiet_NaN();
  fe.reset();
  for (int k = 0; k < 2; ++k) {  // (one step call site: the step is inlined, firmware flash is small)
    const Scalar a = k == 0 ? vy : Scalar(0), b = k == 0 ? vz : Scalar(0);
    fe.step(vy != Scalar(0) ? a : kHeld, vz != Scalar(0) ? b : kHeld);
  }
  fe.settle();
}

//! The displacement at rest [um] of the state of the excursion (vy, vz): sum_j Gamma_ij (D has unit DC
//! gain). Leaves `fe` in that state.
template <typename FE, typename Scalar>
inline void rest_displacement(FE& fe, Scalar vy, Scalar vz, Scalar (&d)[2]) noexcept {
  set_excursion(fe, vy, vz);
  const auto& g = fe.output();
  d[0] = g(0) + g(1);
  d[1] = g(2) + g(3);
}

//! Grid points of the search: kRestGrid per input on the first level, then kRestRefine levels of
//! kRestFine points over +-1 step of the best point (each level a quarter of the previous step).
inline constexpr int kRestGrid = 17;
inline constexpr int kRestFine = 9;
inline constexpr int kRestRefine = 5;

//! The earlier excursion v = (v_y, v_z) [V] within [lo_j, hi_j] (extended to contain 0) whose remanent
//! displacement rem [um] is closest (least squares over y, z) to the displacement measured at rest
//! (y, z) [um]; among equally close excursions the smallest (a remanent plateau: the most modest
//! history). The two inputs are searched together: a grid of kRestGrid points per input, then
//! kRestRefine finer grids around the best point (resolution (hi - lo) / 16 / 4^5, ~1 mV over 20 V).
//! The transfers of one input share its grid, so each level costs one excursion per grid point
//! (rest_displacement on the diagonal (v_y[i], v_z[i])) and the pairs are summed from the per-input
//! parts: 17 + 5 x 9 excursions in all; stack 4 x 17 scalars; no heap. Leaves `fe` in the state of
//! the last excursion tried (Observer::start_at_rest resets it); on an error status nothing is changed. The caller judges whether |rem - (y, z)| is within its noise.
template <typename FE, typename Scalar>
inline StartStatus find_rest_excursion(FE& fe, Scalar y, Scalar z, const Scalar (&lo)[2], const Scalar (&hi)[2],
                                       Scalar (&v)[2], Scalar (&rem)[2]) noexcept {
  if (!fe.configured()) return StartStatus::NotConfigured;
  if (!detail::usable(y) || !detail::usable(z)) return StartStatus::BadMeasurement;
  for (int j = 0; j < 2; ++j)
    if (!detail::usable(lo[j]) || !detail::usable(hi[j]) || lo[j] > hi[j]) return StartStatus::BadExcursion;
  Scalar a[2], step[2];
  int count = kRestGrid;
  for (int j = 0; j < 2; ++j) {
    a[j] = lo[j] < Scalar(0) ? lo[j] : Scalar(0);
    const Scalar b = hi[j] > Scalar(0) ? hi[j] : Scalar(0);
    step[j] = (b - a[j]) / Scalar(kRestGrid - 1);
  }
  Scalar best_v[2] = {Scalar(0), Scalar(0)};
  Scalar best = Scalar(-1), best_n = Scalar(0);  // (the best over every level)
  for (int level = 0; level <= kRestRefine; ++level) {
    // per input j and grid point i: the parts of y and z it drives (transfers yj, zj)
    Scalar py[kRestGrid], pz[kRestGrid], qy[kRestGrid], qz[kRestGrid];
    for (int i = 0; i < count; ++i) {
      set_excursion(fe, a[0] + step[0] * Scalar(i), a[1] + step[1] * Scalar(i));
      const auto& g = fe.output();
      py[i] = g(0);  // Gamma_yy(vy)
      pz[i] = g(2);  // Gamma_zy(vy)
      qy[i] = g(1);  // Gamma_yz(vz)
      qz[i] = g(3);  // Gamma_zz(vz)
    }
    for (int i = 0; i < count; ++i) {
      const Scalar vy = a[0] + step[0] * Scalar(i);
      for (int k = 0; k < count; ++k) {
        const Scalar vz = a[1] + step[1] * Scalar(k);
        const Scalar ey = py[i] + qy[k] - y, ez = pz[i] + qz[k] - z;
        const Scalar c = ey * ey + ez * ez;
        const Scalar n = vy * vy + vz * vz;
        const Scalar tie = Scalar(1e-9) * (Scalar(1e-6) + best);
        if (best < Scalar(0) || c < best - tie || (c <= best + tie && n < best_n)) {
          best = c;
          best_n = n;
          best_v[0] = vy;
          best_v[1] = vz;
          rem[0] = py[i] + qy[k];  // (= rest_displacement of (vy, vz): the transfers of one input are separable)
          rem[1] = pz[i] + qz[k];
        }
      }
    }
    // the next level: kRestFine points over +-1 step of the best point, inside [lo, hi]
    count = kRestFine;
    for (int j = 0; j < 2; ++j) {
      const Scalar b0 = lo[j] < Scalar(0) ? lo[j] : Scalar(0), b1 = hi[j] > Scalar(0) ? hi[j] : Scalar(0);
      Scalar s0 = best_v[j] - step[j], s1 = best_v[j] + step[j];
      s0 = s0 < b0 ? b0 : s0;
      s1 = s1 > b1 ? b1 : s1;
      a[j] = s0;
      step[j] = (s1 - s0) / Scalar(kRestFine - 1);
    }
  }
  v[0] = best_v[0];
  v[1] = best_v[1];
  return StartStatus::Ok;
}

}  // namespace piezo_uio
