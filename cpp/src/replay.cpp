// Replay a log through the C API: reads N samples of (Uy, Uz, y, z) as little-endian doubles, writes N
// samples of (Fy, Fz, status) as doubles. Built for the host, and for 32-bit ARM Linux (run under
// qemu-arm) to compare the float build with the x86 double estimate (tools/firmware_check.sh).
//   piezo_uio_replay IN.bin OUT.bin [REST]
// REST > 0: start as the firmware does (firmware_main.cpp): the mean displacement of the first REST
// samples to piezo_uio_start_at_rest, then every sample from the first is stepped.
#include <cstdio>
#include <cstdlib>

#include "piezo_uio_c.h"

int main(int argc, char** argv) {
  if (argc != 3 && argc != 4) {
    std::fprintf(stderr, "usage: %s IN.bin OUT.bin [REST]  (IN: N x 4 doubles Uy Uz y z; OUT: N x 3 doubles Fy Fz "
                 "status; REST: samples averaged for the start at rest)\n", argv[0]);
    return 2;
  }
  std::FILE* in = std::fopen(argv[1], "rb");
  if (in == nullptr) {
    std::fprintf(stderr, "%s: cannot open for reading\n", argv[1]);
    return 1;
  }
  std::FILE* out = std::fopen(argv[2], "wb");
  if (out == nullptr) {
    std::fprintf(stderr, "%s: cannot open for writing\n", argv[2]);
    std::fclose(in);
    return 1;
  }
  piezo_uio_ctx* obs = nullptr;
  int st = piezo_uio_init(&obs);
  if (st != PIEZO_UIO_OK) {
    std::fprintf(stderr, "piezo_uio_init: %s\n", piezo_uio_status_string(st));
    return 1;
  }
  double row[4];
  const long rest = argc == 4 ? std::strtol(argv[3], nullptr, 10) : 0;
  if (rest > 0) {
    double sum[2] = {0, 0};
    long k = 0;
    for (; k < rest && std::fread(row, sizeof(double), 4, in) == 4; ++k) {
      sum[0] += row[2];
      sum[1] += row[3];
    }
    piezo_uio_real v[2], rem[2];
    st = piezo_uio_start_at_rest(obs, static_cast<piezo_uio_real>(sum[0] / k), static_cast<piezo_uio_real>(sum[1] / k),
                                 v, rem);
    if (st != PIEZO_UIO_OK) {
      std::fprintf(stderr, "piezo_uio_start_at_rest: %s\n", piezo_uio_status_string(st));
      return 1;
    }
    std::printf("replay: start at rest over %ld samples: excursion %g / %g V, remanent %g / %g um\n", k,
                static_cast<double>(v[0]), static_cast<double>(v[1]), static_cast<double>(rem[0]),
                static_cast<double>(rem[1]));
    std::rewind(in);
  }
  long n = 0;
  long flagged = 0;
  while (std::fread(row, sizeof(double), 4, in) == 4) {
    piezo_uio_real fy = 0, fz = 0;
    st = piezo_uio_step(obs, static_cast<piezo_uio_real>(row[0]), static_cast<piezo_uio_real>(row[1]),
                        static_cast<piezo_uio_real>(row[2]), static_cast<piezo_uio_real>(row[3]), &fy, &fz);
    if (st >= PIEZO_UIO_NOT_CONFIGURED) {
      std::fprintf(stderr, "sample %ld: %s\n", n, piezo_uio_status_string(st));
      return 1;
    }
    flagged += st != PIEZO_UIO_OK;
    const double o[3] = {static_cast<double>(fy), static_cast<double>(fz), static_cast<double>(st)};
    if (std::fwrite(o, sizeof(double), 3, out) != 3) {
      std::fprintf(stderr, "%s: write failed\n", argv[2]);
      return 1;
    }
    ++n;
  }
  std::fclose(in);
  if (std::fclose(out) != 0) {
    std::fprintf(stderr, "%s: write failed\n", argv[2]);
    return 1;
  }
  piezo_uio_release(obs);
  std::printf("replay: %ld samples (%ld flagged), method %s, nw %d, scalar %s\n", n, flagged, piezo_uio_method(),
              piezo_uio_internal_states(), sizeof(piezo_uio_real) == 4 ? "float" : "double");
  return 0;
}
