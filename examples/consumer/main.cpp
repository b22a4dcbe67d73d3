#include <piezo_uio/piezo_uio.hpp>

#include <cstdio>

#include "observer_params.hpp"  // piezo-uio export-header ... -o observer_params.hpp --scalar double

namespace p = piezo_uio_params;
template <int R, int C>
using RowMajor = Eigen::Map<const Eigen::Matrix<double, R, C, Eigen::RowMajor>>;

int main() {
  // The runtime form of every design: w[k+1] = Ao w[k] + Bo u[k], [F; delta] = Co w[k] + Do u[k],
  // u = [y, z, Gamma(U)]. NX = 0: the force and displacement outputs only (the first 4 rows of Co, Do).
  piezo_uio::Observer<double, p::kNw, 0, p::kNh> obs;
  if (obs.configure(RowMajor<p::kNw, p::kNw>(p::kAo), RowMajor<p::kNw, 6>(p::kBo),
                    RowMajor<4, p::kNw>(p::kCo), RowMajor<4, 6>(p::kDo),
                    RowMajor<2, p::kNw>(p::kCp), RowMajor<2, 4>(p::kDp)) != piezo_uio::ConfigStatus::Ok)
    return 1;
  for (int ij = 0; ij < 4; ++ij) {  // the four Prandtl-Ishlinskii operators Gamma_yy, _yz, _zy, _zz
    const Eigen::Map<const Eigen::VectorXd> r(p::kPiThresholds + ij * p::kNh, p::kPiCount[ij]);
    const Eigen::Map<const Eigen::VectorXd> w(p::kPiWeights + ij * p::kNh, p::kPiCount[ij]);
    if (obs.hysteresis().configure(ij, r, w) != piezo_uio::ConfigStatus::Ok) return 1;
  }
  obs.reset();
  // Every Ts (p::kTs = 50 us): the applied voltages [V] and the measured displacements [um].
  for (int k = 0; k < 2000; ++k) {
    const piezo_uio::StepStatus s = obs.step(5.0, 0.0, 27.6, -0.36);
    if (s != piezo_uio::StepStatus::Ok) std::printf("step %d: status %d\n", k, static_cast<int>(s));
  }
  const Eigen::Vector2d F = obs.force();  // [mN]
  std::printf("F_hat = %.3f, %.3f mN\n", F(0), F(1));
  return 0;
}
