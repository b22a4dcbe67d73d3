// Test fixture for the C API: a small observer in the format of `piezo-uio export-header` (see
// python/piezo_uio/export/header.py), written by hand: nw = 4 stable internal states, nx = 1, PIs of 3 and 2
// hysterons. Not a physical design: it only has to exercise every entry of the runtime form.
#pragma once

#define PIEZO_UIO_PARAMS_HAS_SPARSE 1
#if defined(PIEZO_UIO_DOUBLE)
#define PIEZO_UIO_PARAMS_SCALAR_IS_DOUBLE 1
#else
#define PIEZO_UIO_PARAMS_SCALAR_IS_DOUBLE 0
#endif

namespace piezo_uio_params {

// the same values as double or float (the float C API build: test_c_api_overflow.cpp)
#if defined(PIEZO_UIO_DOUBLE)
using Scalar = double;
#else
using Scalar = float;
#endif
inline constexpr const char kMethod[] = "test";
inline constexpr const char kBasis[] = "design";
inline constexpr double kTs = 5e-05;
inline constexpr int kNw = 4;
inline constexpr int kNx = 1;
inline constexpr int kNu = 6;
inline constexpr int kNout = 5;
inline constexpr int kNh = 3;

inline constexpr Scalar kAo[kNw * kNw] = {
    0.9, 0.05, 0.0, -0.02,
    -0.1, 0.8, 0.03, 0.0,
    0.0, 0.02, 0.7, 0.1,
    0.01, 0.0, -0.05, 0.95,
};
inline constexpr Scalar kBo[kNw * kNu] = {
    1.0, 0.0, 0.1, 0.0, -0.2, 0.0,
    0.0, 1.0, 0.0, 0.3, 0.0, -0.1,
    0.5, -0.5, 0.2, 0.2, 0.1, 0.1,
    -0.3, 0.2, 0.0, -0.1, 0.4, 0.05,
};
inline constexpr Scalar kCo[kNout * kNw] = {
    2.0, -1.0, 0.5, 0.0,
    0.0, 1.5, -0.5, 1.0,
    0.1, 0.2, 0.3, 0.4,
    -0.4, 0.3, -0.2, 0.1,
    1.0, 1.0, 1.0, 1.0,
};
inline constexpr Scalar kDo[kNout * kNu] = {
    -80.0, 0.5, 3.0, -1.0, 0.2, 0.0,
    1.0, -85.0, 0.0, 2.0, -0.5, 1.5,
    0.5, 0.0, 0.1, 0.0, 0.0, 0.0,
    0.0, 0.5, 0.0, 0.0, 0.0, 0.1,
    0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
};
inline constexpr Scalar kCp[2 * kNw] = {
    0.3, 0.0, -0.1, 0.2,
    0.0, 0.4, 0.1, -0.2,
};
inline constexpr Scalar kDp[2 * 4] = {
    0.8, 0.1, 0.0, 0.0,
    0.0, 0.0, 0.05, 0.6,
};

inline constexpr int kPiCount[4] = {3, 2, 3, 2};
inline constexpr Scalar kPiThresholds[4 * kNh] = {
    0.0, 1.0, 2.5,
    0.0, 0.5, 0.5,
    0.0, 1.0, 2.5,
    0.0, 0.5, 0.5,
};
inline constexpr Scalar kPiWeights[4 * kNh] = {
    0.5, 0.2, 0.1,
    0.05, 0.01, 0.0,
    -0.04, -0.01, -0.005,
    0.6, 0.25, 0.0,
};


//! CSR of the stacked [Ao Bo; Co(0:4) Do(0:4)] (what export.py writes; checked against the arrays above
//! by flash_observer.hpp at compile time).
inline constexpr int kSpRows = kNw + 4;
inline constexpr int kSpCols = kNw + 6;
inline constexpr int kSpNnz = 57;
inline constexpr int kSpRowStart[kSpRows + 1] = {0, 6, 12, 21, 29, 37, 45, 51, 57};
inline constexpr int kSpColIndex[kSpNnz] = {0, 1, 3, 4, 6, 8, 0, 1, 2, 5, 7, 9, 1, 2, 3, 4, 5, 6, 7, 8, 9, 0, 2, 3, 4, 5, 7, 8, 9, 0, 1, 2, 4, 5, 6, 7, 8, 1, 2, 3, 4, 5, 7, 8, 9, 0, 1, 2, 3, 4, 6, 0, 1, 2, 3, 5, 9};
inline constexpr Scalar kSpValue[kSpNnz] = {0.9, 0.05, -0.02, 1.0, 0.1, -0.2, -0.1, 0.8, 0.03, 1.0, 0.3, -0.1, 0.02, 0.7, 0.1, 0.5, -0.5, 0.2, 0.2, 0.1, 0.1, 0.01, -0.05, 0.95, -0.3, 0.2, -0.1, 0.4, 0.05, 2.0, -1.0, 0.5, -80.0, 0.5, 3.0, -1.0, 0.2, 1.5, -0.5, 1.0, 1.0, -85.0, 2.0, -0.5, 1.5, 0.1, 0.2, 0.3, 0.4, 0.5, 0.1, -0.4, 0.3, -0.2, 0.1, 0.5, 0.1};

}  // namespace piezo_uio_params
