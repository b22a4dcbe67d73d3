// Step-cost driver for instruction counting (tools/firmware_check.sh, under qemu-arm): reads up to N
// samples of (Uy, Uz, y, z) little-endian doubles into memory first, then runs N C API steps with no
// I/O in the loop, and prints a checksum of the estimates (so the loop is not optimised away). The
// instruction count of a run with N1 steps minus one with N0 steps, over N1 - N0, is the cost of a step.
//   piezo_uio_step_count IN.bin N
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "piezo_uio_c.h"

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: %s IN.bin N\n", argv[0]);
    return 2;
  }
  const long n = std::strtol(argv[2], nullptr, 10);
  std::FILE* in = std::fopen(argv[1], "rb");
  if (in == nullptr || n < 0) {
    std::fprintf(stderr, "%s: cannot open for reading (or N < 0)\n", argv[1]);
    return 1;
  }
  std::vector<piezo_uio_real> s(static_cast<std::size_t>(4 * n));
  double row[4];
  long got = 0;
  while (got < n && std::fread(row, sizeof(double), 4, in) == 4) {
    for (int j = 0; j < 4; ++j) s[static_cast<std::size_t>(4 * got + j)] = static_cast<piezo_uio_real>(row[j]);
    ++got;
  }
  std::fclose(in);
  piezo_uio_ctx* obs = nullptr;
  if (piezo_uio_init(&obs) != PIEZO_UIO_OK) return 1;
  double sum = 0;
  for (long k = 0; k < got; ++k) {
    piezo_uio_real fy = 0, fz = 0;
    const piezo_uio_real* r = &s[static_cast<std::size_t>(4 * k)];
    piezo_uio_step(obs, r[0], r[1], r[2], r[3], &fy, &fz);
    sum += static_cast<double>(fy) + static_cast<double>(fz);
  }
  std::printf("step_count: %ld steps, checksum %.6g\n", got, sum);
  piezo_uio_release(obs);
  return 0;
}
