// Hostile samples through the C API (docs/robustness.md): one huge but finite sample (3e38 in the float build,
// 1e308 / 1.7e308 in the double build) in any input is invalid like a NaN (flagged, voltage held or
// displacement predicted): the outputs stay finite, and afterwards the context runs exactly as a twin
// context that got NaN at that sample. Built twice: with PIEZO_UIO_DOUBLE and without (float).
#include <doctest/doctest.h>

#include <cmath>
#include <limits>
#include <string>

#include "piezo_uio_c.h"

namespace {

using real = piezo_uio_real;

struct Ctx {
  piezo_uio_ctx* c{nullptr};
  Ctx() { REQUIRE(piezo_uio_init(&c) == PIEZO_UIO_OK); }
  ~Ctx() { piezo_uio_release(c); }
};

// the huge values of this build's scalar
constexpr real kHuge[] = {
#if defined(PIEZO_UIO_DOUBLE)
    real(1e308), real(1.7e308), real(-1.7e308), std::numeric_limits<real>::max(),
#else
    real(3e38), real(-3e38), std::numeric_limits<real>::max(), real(1e7),
#endif
};

}  // namespace

TEST_CASE("C API: a huge finite sample is invalid like NaN, the state stays finite and recovers") {
  const real nan = std::numeric_limits<real>::quiet_NaN();
  for (real huge : kHuge) {
    for (int which = 0; which < 5; ++which) {  // Uy, Uz, y, z, all four
      INFO("value " << static_cast<double>(huge) << ", input " << which);
      Ctx a, b;  // a gets the huge value, b a NaN at the same sample
      for (int k = 0; k < 400; ++k) {
        real in[4] = {real(3 * std::sin(k * 0.01)), real(2 * std::cos(k * 0.007)), real(0.5 * std::sin(k * 0.02)),
                      real(0.3)};
        real ina[4] = {in[0], in[1], in[2], in[3]}, inb[4] = {in[0], in[1], in[2], in[3]};
        if (k == 100) {
          for (int i = 0; i < 4; ++i) {
            if (which == i || which == 4) {
              ina[i] = huge;
              inb[i] = nan;
            }
          }
        }
        real fa[2], fb[2];
        const int sa = piezo_uio_step(a.c, ina[0], ina[1], ina[2], ina[3], &fa[0], &fa[1]);
        const int sb = piezo_uio_step(b.c, inb[0], inb[1], inb[2], inb[3], &fb[0], &fb[1]);
        INFO("sample " << k);
        REQUIRE(sa == sb);  // flagged exactly as the NaN sample
        if (k == 100) {
          CHECK(sa != PIEZO_UIO_OK);
          CHECK(sa < PIEZO_UIO_NOT_CONFIGURED);  // a warning, the outputs are estimates
        }
        REQUIRE(std::isfinite(fa[0]));
        REQUIRE(std::isfinite(fa[1]));
        // bit-identical: the same arithmetic on the same values
        REQUIRE(fa[0] == fb[0]);
        REQUIRE(fa[1] == fb[1]);
        real ya, za;
        REQUIRE(piezo_uio_displacement(a.c, &ya, &za) == PIEZO_UIO_OK);
        REQUIRE(std::isfinite(ya));
        REQUIRE(std::isfinite(za));
      }
    }
  }
  CHECK(std::string(piezo_uio_status_string(PIEZO_UIO_OVERFLOW)).find("overflow") != std::string::npos);
}
