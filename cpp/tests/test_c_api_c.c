/* The C API header used from a C translation unit (C99): init, the start at rest, a few steps, release. */
#include "piezo_uio_c.h"

int c_api_smoke_from_c(void) {
  piezo_uio_ctx* obs = 0;
  piezo_uio_real fy = 0, fz = 0, v[2], rem[2];
  int k;
  if (piezo_uio_init(&obs) != PIEZO_UIO_OK) return 1;
  if (piezo_uio_start_at_rest(obs, 0, 0, v, rem) != PIEZO_UIO_OK) return 4;
  if (piezo_uio_set_initial_state(obs, 0, 0) != PIEZO_UIO_OK) return 5;
  for (k = 0; k < 10; ++k) {
    if (piezo_uio_step(obs, (piezo_uio_real)k, 0, 0, 0, &fy, &fz) != PIEZO_UIO_OK) return 2;
  }
  if (!(fy == fy) || !(fz == fz)) return 3; /* NaN */
  piezo_uio_release(obs);
  return 0;
}
