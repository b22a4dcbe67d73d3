#!/usr/bin/env bash
# Firmware check: the C API + the paper's observer in float
#  1. built for a Cortex-M4F (arm-none-eabi-g++, newlib nano, -Os): flash <= 16 KB, RAM <= 4 KB
#     (data + bss, the reserved stack included; the worst stack path of main + the sample interrupt,
#     from -fcallgraph-info, must fit the reservation), no malloc / free / new / delete in the link;
#  2. the replay built for 32-bit ARM Linux (arm-linux-gnueabihf-g++ -static) and run under qemu-arm
#     on a 10 s log (200k samples: voltage steps, pushes, 5 nm noise, from the paper model through
#     piezo_uio.Plant, the stack remanent after an earlier excursion the log does not hold), started as
#     the firmware starts (piezo_uio_start_at_rest on the mean of the first 400 samples at rest): float
#     estimate vs the x86 double estimate (piezo_uio.Estimator, the same start) <= 1e-3 mN.
# Three front ends, each checked as above: FRONT_END=pi (the paper's classical PI observer) and
# FRONT_END=preisach (the same observer on a model file version 2 front end: 20-cell Preisach with 2
# creep modes on yy and zz, the paper's PIs on the cross transfers; docs/hysteresis.md); FRONT_END=everett
# (the same with 20 everett cells: continuous Preisach, its Everett-function tables in flash);
# FRONT_END=identified (the model identify writes by default: everett+creep, 24 cells on yy and zz, 16 on
# the cross transfers, 3 creep modes each, from the lab simulator's logs by tools/lab_model.py, kept in
# build/lab-model/model.json; MODEL=FILE takes another model file), with its own targets: flash <= 32 KB,
# RAM <= 8 KB, <= 25 us per step estimated at 168 MHz (half the 50 us sample time). Default all four.
# Each also reports the cost of a step: ARMv7 thumb-2 instructions per step of the 32-bit ARM Linux
# build (-Os, counted with qemu-arm -singlestep -d exec over 1000 steps, without I/O: an estimate of
# the Cortex-M4F step, not a hardware measurement) and that count at 168 MHz, 1 cycle per instruction.
# One line per front end "firmware[KIND]: flash=N ram=N malloc=none float_vs_double_mN=X
# step_insns=N step_us_at_168MHz=X"; the last line is the paper's, in the summary format:
# "firmware: flash=N ram=N malloc=none float_vs_double_mN=X". Exit 1 when a target is missed. Installs
# the Debian cross tools when missing (needs root, as on CI).
#   tools/firmware_check.sh [--keep DIR]       (DIR keeps the work files; default: a temporary dir)
# The step is the sparse one (SparseFlashObserver: the product over the exported nonzeros); STEP=dense
# in the environment builds the dense FlashObserver instead (-DPIEZO_UIO_DENSE_STEP).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
PY=${PYTHON:-python3}
TOL_MN=1e-3

WORK=""
if [ "${1:-}" = "--keep" ] && [ -n "${2:-}" ]; then
  WORK=$2
  mkdir -p "$WORK"
else
  WORK=$(mktemp -d)
  TMPROOT=$WORK
  trap 'rm -rf "$TMPROOT"' EXIT
fi

need_pkgs=()
command -v arm-none-eabi-g++ >/dev/null || need_pkgs+=(gcc-arm-none-eabi libstdc++-arm-none-eabi-newlib libnewlib-arm-none-eabi)
[ -e /usr/lib/arm-none-eabi/newlib/thumb/v7e-m+fp/hard/libstdc++_nano.a ] ||
  [ -n "$(find /usr/lib/arm-none-eabi -name 'libstdc++_nano.a' 2>/dev/null | head -1)" ] ||
  need_pkgs+=(libstdc++-arm-none-eabi-newlib libnewlib-arm-none-eabi)
command -v arm-linux-gnueabihf-g++ >/dev/null || need_pkgs+=(g++-arm-linux-gnueabihf)
command -v qemu-arm >/dev/null || need_pkgs+=(qemu-user)
if [ ${#need_pkgs[@]} -gt 0 ]; then
  if [ "$(id -u)" -ne 0 ]; then
    echo "firmware_check: missing ${need_pkgs[*]} (install them, or run as root)" >&2
    exit 1
  fi
  echo "firmware_check: installing ${need_pkgs[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${need_pkgs[@]}" >/dev/null
fi

EIGEN_INC=${EIGEN_INC:-}
if [ -z "$EIGEN_INC" ]; then
  for d in /usr/include/eigen3 "$($PY -c 'import cmeel,os;print(os.path.join(cmeel.__path__[0],"..","cmeel.prefix","include","eigen3"))' 2>/dev/null || true)"; do
    if [ -n "$d" ] && [ -e "$d/Eigen/Core" ]; then EIGEN_INC=$d; break; fi
  done
fi
[ -n "$EIGEN_INC" ] || { echo "firmware_check: Eigen 3.4 headers not found (set EIGEN_INC)" >&2; exit 1; }

# The Python package: the installed one, else the source tree (with _core built in place).
if ! $PY -c 'import piezo_uio._core' 2>/dev/null; then
  export PYTHONPATH="$ROOT/python${PYTHONPATH:+:$PYTHONPATH}"
fi

FRONT_END=${FRONT_END:-all}
case "$FRONT_END" in
  all) KINDS=(preisach everett identified pi) ;;
  pi|preisach|everett|identified) KINDS=("$FRONT_END") ;;
  *) echo "firmware_check: FRONT_END must be pi, preisach, everett, identified or all, got $FRONT_END" >&2; exit 1 ;;
esac
MODEL=${MODEL:-}
if [[ " ${KINDS[*]} " == *" identified "* ]] && [ -z "$MODEL" ]; then
  MODEL=$ROOT/build/lab-model/model.json
  if [ ! -f "$MODEL" ]; then
    echo "== identify on the lab simulator's logs (tools/lab_model.py -> $MODEL; minutes)"
    mkdir -p "$(dirname "$MODEL")"
    $PY tools/lab_model.py "$MODEL"
  fi
fi
ROOTWORK=$WORK
fail=0
summary=()
for KIND in "${KINDS[@]}"; do
WORK=$ROOTWORK/$KIND
mkdir -p "$WORK"
echo "== [$KIND] design, export, 10 s log and the x86 double reference"
$PY - "$WORK" "$KIND" "$MODEL" <<'PYEOF'
import sys
import numpy as np
from piezo_uio.model.loader import load_model
from piezo_uio.observer.design import design_observer
from piezo_uio.runtime.plant import Plant, Estimator
from piezo_uio.export.header import export_header
from piezo_uio.sim import scenarios

work, kind = sys.argv[1], sys.argv[2]
model = load_model(sys.argv[3] if kind == "identified" else "paper")
obs = design_observer(model, method="auto" if kind == "identified" else "uio")
front_end = None  # (identified: the model's own front end, everett+creep)
if kind in ("preisach", "everett"):
    # a model file version 2 front end (docs/hysteresis.md): yy and zz a 20-cell Preisach (or everett)
    # over -10..10 V with two creep modes (30 ms, 0.5 s; 3 % and 2 %), the cross transfers the paper's PIs
    from piezo_uio.runtime.front_end import example_front_end
    from piezo_uio.model.model import Model
    front_end = example_front_end(model, cells=20, kind=kind)
    obs.model = Model.from_dict({**obs.model.to_dict(), "version": 2, "hysteresis": front_end})
obs.save(f"{work}/observer.json")
export_header(obs, f"{work}/observer_params_float.hpp", scalar="float")
export_header(obs, f"{work}/observer_params_double.hpp", scalar="double")

Ts = model.sample_time
N = 200_000  # 10 s at 20 kHz
t = np.arange(N) * Ts
U = np.zeros((N, 2))
levels_y = (1.0, -1.0, 0.0, 0.5, -0.5)
levels_z = (-1.0, 1.0, 0.5, 0.0, -0.5)
for i, ts in enumerate(np.arange(0.2, 10.0, 0.5)):  # +-5 V voltage steps, z 0.13 s after y
    U[t >= ts, 0] = 5.0 * levels_y[i % 5]
    U[t >= ts + 0.13, 1] = 5.0 * levels_z[i % 5]
F = np.zeros((N, 2))
F[:, 0] = scenarios._smooth_push(t, 1.0, 0.3, 0.6, 10.0) + scenarios._smooth_push(t, 6.0, 0.3, 0.6, 8.0)
F[:, 1] = scenarios._smooth_push(t, 3.0, 0.3, 0.6, 10.0) + scenarios._smooth_push(t, 7.5, 0.3, 0.4, -6.0)
# the stack starts where an earlier excursion (3 V / -2 V, not in the log) left it: remanent
from piezo_uio.runtime.initial_state import excursion_input, search_range, settle_samples
est = Estimator(obs)
H = excursion_input((3.0, -2.0), Ts, est.front_end)
delta = Plant(model, front_end=front_end).simulate(np.r_[H, U], np.r_[np.zeros_like(H), F])[H.shape[0]:]
delta += 0.005 * np.random.default_rng(6).standard_normal((N, 2))
np.column_stack([U, delta]).astype("<f8").tofile(f"{work}/log.bin")
# the firmware's start (piezo_uio_start_at_rest over the first 400 samples) in double: the core's search
# over the header's voltage range, then the settling on the mean displacement at rest
rest = delta[:400].mean(axis=0)
(ly, hy), (lz, hz) = search_range(est.front_end, getattr(obs.model, "voltage_range", None))
(vy, vz), rem = est._core.find_rest_excursion(float(rest[0]), float(rest[1]), (ly, lz), (hy, hz))
est._core.start_at_rest(vy, vz, settle_samples(obs), float(rest[0]), float(rest[1]))
ref = est.run(U, delta, with_state=False)
print(f"start at rest: excursion {vy:.4g} / {vz:.4g} V, remanent {rem[0]:.4g} / {rem[1]:.4g} um "
      f"(measured {rest[0]:.4g} / {rest[1]:.4g})")
ref.F_hat.astype("<f8").tofile(f"{work}/ref_double.bin")
print(f"observer {obs.method}, nw {obs.nw}, front end {kind} ({type(est._core).__name__}), {N} samples, "
      f"|F| max {np.abs(F).max():.3g} mN")
PYEOF

SRC=$ROOT/cpp/src
COMMON=(-std=c++17 -I"$ROOT/cpp/include" -I"$EIGEN_INC" -I"$WORK" -DNDEBUG -DEIGEN_NO_DEBUG -DEIGEN_NO_MALLOC
        -DPIEZO_UIO_PARAMS_HEADER='"observer_params_float.hpp"' -fno-exceptions -fno-rtti -Wall -Wextra -Werror)
STEP=${STEP:-sparse}
case "$STEP" in
  sparse) ;;
  dense) COMMON+=(-DPIEZO_UIO_DENSE_STEP) ;;
  *) echo "firmware_check: STEP must be sparse or dense, got $STEP" >&2; exit 1 ;;
esac
echo "== step: $STEP product (STEP=sparse|dense)"

FLASH_MAX=16384 RAM_MAX=4096 STEP_US_MAX=""
[ "$KIND" != identified ] || { FLASH_MAX=32768; RAM_MAX=8192; STEP_US_MAX=25; }
echo "== [$KIND] Cortex-M4F build (arm-none-eabi-g++ -Os, newlib nano; flash $FLASH_MAX, RAM $RAM_MAX bytes)"
M4=(-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os -ffunction-sections -fdata-sections
    -fno-threadsafe-statics -fcallgraph-info=su)
(cd "$WORK" && arm-none-eabi-g++ "${M4[@]}" "${COMMON[@]}" \
  "$SRC/piezo_uio_c.cpp" "$SRC/firmware_main.cpp" "$SRC/startup_cortex_m4f.cpp" \
  -T "$SRC/cortex_m4f.ld" -nostartfiles --specs=nano.specs -Wl,--gc-sections -Wl,-Map=firmware.map \
  -Wl,--defsym=_flash_size=$FLASH_MAX,--defsym=_ram_size=$RAM_MAX \
  -o firmware.elf)
arm-none-eabi-size "$WORK/firmware.elf"
read -r text data bss _ < <(arm-none-eabi-size "$WORK/firmware.elf" | tail -1)
flash=$((text + data))
ram=$((data + bss))
stack_reserved=$(arm-none-eabi-size -A "$WORK/firmware.elf" | awk '$1 == ".stack" {print $2}')
heap_syms=$(arm-none-eabi-nm "$WORK/firmware.elf" | awk '{print $NF}' |
  grep -E '^(malloc|free|calloc|realloc|_malloc_r|_free_r|_sbrk|_sbrk_r|_Znwj|_Znaj|_ZdlPv|_ZdaPv|_ZdlPvj|_ZdaPvj|_ZnwjRKSt9nothrow_t|_ZnajRKSt9nothrow_t|__cxa_allocate_exception|printf|puts|abort)$' || true)
malloc_state=none
[ -z "$heap_syms" ] || malloc_state="found:$(echo $heap_syms | tr ' ' ',')"

# Worst stack path: main, plus the sample interrupt on top of it (exception entry with the FP context
# pushes 26 words + alignment = 108 bytes), from the -fcallgraph-info=su graphs.
stack_line=$($PY - "$WORK" <<'PYEOF'
import glob, re, sys
nodes, edges = {}, {}
for f in glob.glob(f"{sys.argv[1]}/*.ci"):
    txt = open(f).read()
    for m in re.finditer(r'node: \{ title: "([^"]+)" label: "([^"]*)"', txt):
        b = re.search(r"(\d+) bytes \((static|dynamic[^)]*)\)", m.group(2))
        name = m.group(1).split(":")[-1]
        if b and "dynamic" in b.group(2) and "bounded" not in b.group(2):
            print("unbounded", name); sys.exit(0)
        nodes[name] = max(nodes.get(name, 0), int(b.group(1)) if b else 0)
    for m in re.finditer(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', txt):
        edges.setdefault(m.group(1).split(":")[-1], set()).add(m.group(2).split(":")[-1])
def depth(n, seen=()):
    if n in seen:
        raise SystemExit("recursion at " + n)
    return nodes.get(n, 0) + max((depth(c, seen + (n,)) for c in edges.get(n, ())), default=0)
# library leaves (memcpy, memset) are not in the graphs: 32 bytes allowance
m, i = depth("main"), depth("SysTick_Handler")
print(m + 108 + i + 32, f"(main {m} + exception entry 108 + SysTick_Handler {i} + library leaves 32)")
PYEOF
)
stack_need=${stack_line%% *}
echo "flash=$flash (text $text + data $data), ram=$ram (data $data + bss $bss, of which stack reserved $stack_reserved), worst stack path $stack_line, heap/io symbols: ${heap_syms:-none}"

echo "== [$KIND] 32-bit ARM Linux replay under qemu-arm"
(cd "$WORK" && arm-linux-gnueabihf-g++ -Os -mfpu=vfpv4-d16 -static "${COMMON[@]}" \
  "$SRC/piezo_uio_c.cpp" "$SRC/replay.cpp" -o replay_arm)
qemu-arm "$WORK/replay_arm" "$WORK/log.bin" "$WORK/est_float_arm.bin" 400
diff_mn=$($PY - "$WORK" <<'PYEOF'
import sys
import numpy as np
w = sys.argv[1]
ref = np.fromfile(f"{w}/ref_double.bin", "<f8").reshape(-1, 2)
est = np.fromfile(f"{w}/est_float_arm.bin", "<f8").reshape(-1, 3)
assert est.shape[0] == ref.shape[0], (est.shape, ref.shape)
print(f"{np.max(np.abs(est[:, :2] - ref)):.3g}")
PYEOF
)

echo "== [$KIND] step cost: instructions per step under qemu-arm (1000 steps, no I/O in the loop)"
(cd "$WORK" && arm-linux-gnueabihf-g++ -Os -mfpu=vfpv4-d16 -static "${COMMON[@]}" \
  "$SRC/piezo_uio_c.cpp" "$SRC/step_count.cpp" -o step_count_arm)
count_insns() {  # instructions executed by step_count_arm for N steps (one translation block each)
  qemu-arm -singlestep -d exec,nochain -D "$WORK/exec.log" "$WORK/step_count_arm" "$WORK/log.bin" "$1" >/dev/null
  grep -c '^Trace' "$WORK/exec.log"
  rm -f "$WORK/exec.log"
}
i0=$(count_insns 200)
i1=$(count_insns 1200)
step_insns=$(( (i1 - i0) / 1000 ))
step_us=$($PY -c "print(f'{$step_insns / 168.0:.2f}')")

kfail=0
if [ -n "$STEP_US_MAX" ]; then
  $PY -c "import sys; sys.exit(0 if $step_us <= $STEP_US_MAX else 1)" ||
    { echo "FAIL: $step_us us per step at 168 MHz > $STEP_US_MAX"; kfail=1; }
fi
[ "$flash" -le "$FLASH_MAX" ] || { echo "FAIL: flash $flash > $FLASH_MAX"; kfail=1; }
[ "$ram" -le "$RAM_MAX" ] || { echo "FAIL: ram $ram > $RAM_MAX"; kfail=1; }
case "$stack_need" in
  ''|*[!0-9]*) echo "FAIL: stack analysis: $stack_need"; kfail=1 ;;
  *) [ "$stack_need" -le "$stack_reserved" ] || { echo "FAIL: stack path $stack_need > reserved $stack_reserved"; kfail=1; } ;;
esac
[ "$malloc_state" = none ] || { echo "FAIL: heap / io symbols in the firmware link: $heap_syms"; kfail=1; }
$PY -c "import sys; sys.exit(0 if float('$diff_mn') <= $TOL_MN else 1)" || { echo "FAIL: float vs double $diff_mn mN > $TOL_MN"; kfail=1; }
[ $kfail -eq 0 ] || fail=1
line="firmware[$KIND]: flash=$flash ram=$ram malloc=$malloc_state float_vs_double_mN=$diff_mn step_insns=$step_insns step_us_at_168MHz=$step_us"
echo "$line"
summary+=("$line")
last="firmware: flash=$flash ram=$ram malloc=$malloc_state float_vs_double_mN=$diff_mn"
done
echo "== summary"
for l in "${summary[@]}"; do echo "$l"; done
echo "$last"
exit $fail
