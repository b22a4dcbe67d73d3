// Test fixture for the C API with a model file version 2 front end, in the format of
// `piezo-uio export-header` (python/piezo_uio/export/header.py), written by hand: the observer of
// c_api_test_params.hpp with yy a 4-cell Preisach with 2 creep modes, yz the PI of 2 hysterons, zy an
// asymmetric PI (3 hysterons + a_2, a_3), zz a 3-cell Preisach with 1 creep mode.
#pragma once

#include "c_api_test_params.hpp"

namespace piezo_uio_params {

//! The general front end (model file version 2, docs/hysteresis.md), per transfer yy, yz, zy, zz.
#define PIEZO_UIO_PARAMS_HAS_FRONT_END 1
inline constexpr int kFeKind[4] = {3, 1, 2, 3};  //!< 1 pi, 2 api, 3 preisach (piezo_uio::HysteresisKind)
inline constexpr int kNp = 4;
inline constexpr int kNc = 2;
inline constexpr int kPolyCount[4] = {0, 0, 2, 0};
inline constexpr Scalar kPoly[4 * 3] = {
    0.0, 0.0, 0.0,
    0.0, 0.0, 0.0,
    0.003, -0.0004, 0.0,
    0.0, 0.0, 0.0,
};
inline constexpr int kPreisachCells[4] = {4, 0, 0, 3};
inline constexpr Scalar kPreisachEdges[kNp > 0 ? 4 * (kNp + 1) : 1] = {
    -6.0, -3.0, 0.0, 3.0, 6.0,
    0.0, 0.0, 0.0, 0.0, 0.0,
    0.0, 0.0, 0.0, 0.0, 0.0,
    -5.0, -1.0, 1.0, 5.0, 5.0,
};
inline constexpr Scalar kPreisachWeights[kNp > 0 ? 4 * (kNp * (kNp + 1) / 2) : 1] = {
    1.5, 0.3, 1.4, 0.1, 0.25, 1.6, 0.05, 0.1, 0.2, 1.2,
    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    2.0, 0.4, 1.0, 0.1, 0.3, 2.2, 0.0, 0.0, 0.0, 0.0,
};
inline constexpr Scalar kPreisachLinear[4] = {Scalar(0.5), Scalar(0), Scalar(0), Scalar(0)};
inline constexpr int kCreepCount[4] = {2, 0, 0, 1};
inline constexpr Scalar kCreepRate[kNc > 0 ? 4 * kNc : 1] = {
    0.004987520807317687, 0.0004998750208307294,
    0.0, 0.0,
    0.0, 0.0,
    0.002496877602539876, 0.0,
};
inline constexpr Scalar kCreepGain[kNc > 0 ? 4 * kNc : 1] = {
    0.05, 0.02,
    0.0, 0.0,
    0.0, 0.0,
    -0.03, 0.0,
};

}  // namespace piezo_uio_params
