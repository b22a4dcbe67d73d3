#!/usr/bin/env bash
# Extra CI checks (called by .ci/run when executable; a developer runs it the same way):
#   1. the C++ tests under AddressSanitizer + UndefinedBehaviorSanitizer (own build dir);
#   2. the C++ tests under valgrind memcheck (every test binary, --error-exitcode=1);
#   3. outside CMake projects against the INSTALLED package (cmake --install): examples/consumer (the
#      README's C++ example) and a C program on piezo_uio_add_c_api, for paper and an everett+creep model;
#   4. tools/firmware_check.sh (Cortex-M4F size / no-heap check, qemu-arm float-vs-double replay);
#   5. the compiled CSV parser and formatter tests against a portable build of the extension (without
#      -march=native: their SSE2 / plain 64-bit paths, which a native build on an AVX-512 machine skips).
# Skip parts with CI_EXTRA_SKIP="asan valgrind consumer firmware portable" (space separated).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
JOBS=$(nproc 2>/dev/null || echo 2)
OUT=${CI_EXTRA_BUILD:-$ROOT/build/ci-extra}
SKIP=" ${CI_EXTRA_SKIP:-} "
GEN=()
command -v ninja >/dev/null && GEN=(-G Ninja)
step() { printf '\n--- %s ---\n' "$*"; }
skipped() { [[ "$SKIP" == *" $1 "* ]] && { echo "(skipped: CI_EXTRA_SKIP)"; return 0; }; return 1; }
t0=$(date +%s)

step "C++ tests under ASan + UBSan"
if ! skipped asan; then
  cmake -S . -B "$OUT/asan" "${GEN[@]}" -DCMAKE_BUILD_TYPE=Debug \
    -DCMAKE_CXX_FLAGS="-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -O1" \
    -DCMAKE_C_FLAGS="-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -O1" \
    -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined" >/dev/null
  cmake --build "$OUT/asan" -j "$JOBS"
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:strict_string_checks=1 UBSAN_OPTIONS=print_stacktrace=1 \
    ctest --test-dir "$OUT/asan" --output-on-failure -j "$JOBS"
fi

step "C++ tests under valgrind memcheck"
if ! skipped valgrind; then
  command -v valgrind >/dev/null || { echo "valgrind not installed"; exit 1; }
  cmake -S . -B "$OUT/memcheck" "${GEN[@]}" -DCMAKE_BUILD_TYPE=RelWithDebInfo >/dev/null
  cmake --build "$OUT/memcheck" -j "$JOBS"
  # every test binary that ctest runs, under memcheck: any error or leak fails
  mapfile -t tests < <(ctest --test-dir "$OUT/memcheck" --show-only=json-v1 |
    python3 -c 'import json,sys; [print(t["command"][0]) for t in json.load(sys.stdin)["tests"]]')
  [ ${#tests[@]} -gt 0 ] || { echo "no tests found"; exit 1; }
  for exe in "${tests[@]}"; do
    echo "memcheck: $(basename "$exe")"
    valgrind --quiet --error-exitcode=1 --leak-check=full --errors-for-leak-kinds=definite,indirect \
      --track-origins=yes "$exe" >"$OUT/memcheck/$(basename "$exe").log" 2>&1 ||
      { cat "$OUT/memcheck/$(basename "$exe").log"; echo "memcheck failed: $exe"; exit 1; }
  done
fi

step "outside project against the installed package (examples/consumer)"
if ! skipped consumer; then
  PREFIX=$(mktemp -d)
  cmake -S . -B "$OUT/install" "${GEN[@]}" -DCMAKE_BUILD_TYPE=Release -DPIEZO_UIO_BUILD_TESTS=OFF >/dev/null
  cmake --build "$OUT/install" -j "$JOBS"
  cmake --install "$OUT/install" --prefix "$PREFIX" >/dev/null
  rm -rf "$OUT/consumer" "$OUT/consumer-params"
  mkdir -p "$OUT/consumer-params"
  # the README's C++ example: its parameter header from the README's export-header command
  # the same source for paper's PI and for an everett+creep model (the class identify chooses by default)
  PYTHONPATH="$ROOT/python_tests${PYTHONPATH:+:$PYTHONPATH}" python -c "
import sys
from test_front_end_core import everett_creep_model
from piezo_uio.model.loader import load_model
from piezo_uio.model.model import Model
Model.from_dict({**load_model('paper').to_dict(), 'version': 2, 'hysteresis': everett_creep_model()}).save(sys.argv[1])
" "$OUT/consumer-params/everett_creep.json"
  for src in paper "$OUT/consumer-params/everett_creep.json"; do
    rm -rf "$OUT/consumer" "$OUT/consumer-c"
    python -m piezo_uio export-header "$src" -o "$OUT/consumer-params/observer_params.hpp" --scalar double -q
    cmake -S examples/consumer -B "$OUT/consumer" "${GEN[@]}" -DCMAKE_PREFIX_PATH="$PREFIX" \
      -DPIEZO_UIO_PARAMS_DIR="$OUT/consumer-params" >/dev/null
    cmake --build "$OUT/consumer" -j "$JOBS"
    echo "consumer ($(basename "$src")): $("$OUT/consumer/consumer")"
    # the C API from the installed package (piezo_uio_add_c_api), linked into a C program
    mkdir -p "$OUT/consumer-c/src"
    printf '%s\n' 'cmake_minimum_required(VERSION 3.18)' 'project(c_app LANGUAGES C CXX)' \
      'find_package(piezo_uio 0.1 REQUIRED)' 'piezo_uio_add_c_api(observer_c HEADER "${PARAMS}")' \
      'add_executable(c_app main.c)' 'target_link_libraries(c_app PRIVATE observer_c)' >"$OUT/consumer-c/src/CMakeLists.txt"
    printf '%s\n' '#include <stdio.h>' '#include "piezo_uio_c.h"' 'int main(void) {' \
      '  piezo_uio_ctx* obs = 0; piezo_uio_real fy = 0, fz = 0; int k, st = 0;' \
      '  if (piezo_uio_init(&obs) != PIEZO_UIO_OK) return 1;' \
      '  for (k = 0; k < 2000; ++k) st |= piezo_uio_step(obs, 5.0, 0.0, 27.6, -0.36, &fy, &fz);' \
      '  printf("C API: F_hat = %.3f, %.3f mN, status %d\n", (double)fy, (double)fz, st);' \
      '  return st == 0 ? 0 : 1;' '}' >"$OUT/consumer-c/src/main.c"
    cmake -S "$OUT/consumer-c/src" -B "$OUT/consumer-c/build" "${GEN[@]}" -DCMAKE_PREFIX_PATH="$PREFIX" \
      -DPARAMS="$OUT/consumer-params/observer_params.hpp" >/dev/null
    cmake --build "$OUT/consumer-c/build" -j "$JOBS"
    "$OUT/consumer-c/build/c_app"
  done
  rm -rf "$PREFIX"
fi

step "firmware check (tools/firmware_check.sh)"
if ! skipped firmware; then
  tools/firmware_check.sh
fi

step "CSV parser and formatter tests, portable extension build (PIEZO_UIO_NATIVE=OFF)"
if ! skipped portable; then
  T=$(mktemp -d)
  python -m pip install -q --no-deps --target "$T" -C cmake.define.PIEZO_UIO_NATIVE=OFF \
    -C build-dir="$OUT/portable" .
  PYTHONPATH="$T" python -m pytest -q -p no:cacheprovider python_tests/test_estimate_speed_paths.py \
    python_tests/test_csv_cparser.py
  rm -rf "$T"
fi

echo "ci_extra: all passed in $(( $(date +%s) - t0 )) s"
