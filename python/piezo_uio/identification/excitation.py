"""The recommended calibration voltage profiles (``piezo-uio excitation``; docs/calibration.md).

Six profiles, one per calibration log that ``piezo-uio identify`` reads (U (N, 2) at the sample time):

* ``quasistatic_y`` / ``quasistatic_z`` (for ``--quasistatic-y`` / ``--quasistatic-z``): from rest, held voltage
  steps (creep: +A, -A, +A / 2, 0, each held ``hold`` s), then a decaying-amplitude sine
  A (1 - t / T) sin(2 pi f t) over ``periods`` periods back to rest. The decaying sine's turning points
  are nested (every maximum lower, every minimum higher than the one before), so each half period is a
  reversal curve starting inside the previous one: the Preisach triangle is covered down to small
  loops, and the actuator ends demagnetised at 0 V (the state every model starts from, so that the
  next log starts "at rest" in the model's sense too);
* ``step_y`` / ``step_z``: a ``step`` V step from rest (D(s));
* ``push_y`` / ``push_z``: U = 0 for the push protocol (slow pushes with the reference force sensor,
  levels in the file's comment);
* ``demagnetise_y`` / ``demagnetise_z`` (not a calibration log): a decaying alternating voltage
  A (1 - t / T) sin(2 pi f t), :data:`DEMAGNETISE_CYCLES` cycles at :data:`DEMAGNETISE_FREQUENCY` Hz,
  then rest: the standard way to bring a ferroelectric back to its demagnetised state (the state every
  model, the observer and the firmware start from); play it before the calibration and before a log
  the observer reads from rest.

:func:`write_profiles` writes them as CSV (t, Uy, Uz), .npy, .mat (From Workspace ready) or .parquet,
atomically.
"""

from __future__ import annotations

import math
import os

import numpy as np

from piezo_uio.errors import PiezoUIOError

__all__ = ["PROFILES", "MIN_REST_SAMPLES", "quasistatic_profile", "step_profile", "push_profile",
           "demagnetise_profile", "profiles", "write_profiles", "DEFAULTS", "check_profiles", "MAX_PROFILE_SAMPLES",
           "MIN_LOG_SAMPLES", "MIN_AMPLITUDE_V", "MIN_PRE_SAMPLES", "MAX_SINE_HZ"]

STEP_RISE_S = 0.02  #: [s] raised-cosine ramp of the held steps
#: leading samples at u = 0 that make a quasi-static log start "at rest": the hysteresis fit then takes
#: the displacement baseline from them and starts every operator from its rest state
MIN_REST_SAMPLES = 20

PROFILES = ("quasistatic_y", "quasistatic_z", "step_y", "step_z", "push_y", "push_z", "demagnetise_y",
            "demagnetise_z")
DEMAGNETISE_FREQUENCY = 2.0  #: [Hz] of the demagnetising profile: quasi-static for the dynamics, short
DEMAGNETISE_CYCLES = 20  #: cycles of its decaying amplitude (each peak 5 % below the one before)

#: what ``identify`` needs of a calibration log (identification.checks takes them from here): a profile
#: that would not pass is refused when it is generated, not after the experiment
MIN_LOG_SAMPLES = 100  #: samples of every log
MIN_AMPLITUDE_V = 0.5  #: smallest usable excitation (quasi-static amplitude, step) [V]
MIN_PRE_SAMPLES = 20  #: samples before a step (baseline)
MAX_SINE_HZ = 2.0  #: a "quasi-static" sine
MIN_SAMPLES_PER_PERIOD = 20  #: of the decaying sine
#: samples of one profile at most: 10 M (500 s at 20 kHz, about 0.4 GB of CSV), checked before anything
#: is allocated (a profile is held in memory while it is written)
MAX_PROFILE_SAMPLES = 10_000_000

#: the recommended protocol (docs/calibration.md)
DEFAULTS = {"sample_time": 5e-5, "amplitude": 7.0, "frequency": 0.1, "periods": 5.0, "hold": 1.5,
            "rest": 0.25, "step": 5.0, "push_levels": (5.0, 10.0, 15.0, 7.5, 0.0)}


def _check(name, v, lo=0.0, hi=math.inf, strict=True):
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise PiezoUIOError(f"excitation: {name} must be a number, got {v!r}") from None
    if not math.isfinite(x) or (x <= lo if strict else x < lo) or x > hi:
        raise PiezoUIOError(f"excitation: {name} must be in {'(' if strict else '['}{lo:g}, {hi:g}], got {v!r}")
    return x


def quasistatic_profile(Ts: float, amplitude: float = 7.0, frequency: float = 0.1, periods: float = 5.0,
                        hold: float = 1.5, rest: float = 0.25) -> np.ndarray:
    """u (N,) [V]: rest, held steps (+A, -A, +A / 2, 0; ``hold`` s each), a decaying sine of
    ``periods`` periods at ``frequency`` Hz from ``amplitude`` down to 0, rest."""
    Ts = _check("sample_time", Ts, hi=1.0)
    A = _check("amplitude", amplitude, hi=1000.0)
    f = _check("frequency", frequency, hi=2.0)
    P = _check("periods", periods, lo=1.0, strict=False, hi=1000.0)
    hold = _check("hold", hold, lo=0.0, strict=False, hi=3600.0)
    rest = _check("rest", rest, hi=3600.0)
    nrest = max(int(round(rest / Ts)), MIN_REST_SAMPLES)
    parts = [np.zeros(nrest)]
    if hold > 0:
        nh = int(round(hold / Ts))
        nr = max(int(round(STEP_RISE_S / Ts)), 1)
        ramp = 0.5 * (1 - np.cos(np.pi * np.arange(1, nr + 1) / nr))
        prev = 0.0
        for lv in (1.0, -1.0, 0.5, 0.0):
            # a raised-cosine ramp of STEP_RISE_S: no ringing of the ~0.5 kHz resonance (a raw 2 A step
            # rings for ~0.1 s and can overrange the sensor), still a step for the creep
            parts.append(prev + (lv * A - prev) * ramp)
            parts.append(np.full(max(nh - nr, 1), lv * A))
            prev = lv * A
    T = P / f
    t = np.arange(int(round(T / Ts)) + 1) * Ts
    parts.append(A * (1.0 - t / T) * np.sin(2 * math.pi * f * t))
    parts.append(np.zeros(nrest))
    u = np.concatenate(parts)
    u[np.abs(u) < 1e-12] = 0.0
    return u


def demagnetise_profile(Ts: float, amplitude: float = 7.0, frequency: float = DEMAGNETISE_FREQUENCY,
                        cycles: float = DEMAGNETISE_CYCLES, rest: float = 0.25) -> np.ndarray:
    """u (N,) [V]: a decaying alternating voltage A (1 - t / T) sin(2 pi f t) over ``cycles`` cycles at
    ``frequency`` Hz (T = cycles / f) from ``amplitude`` down to 0, then ``rest`` s at 0 V."""
    Ts = _check("sample_time", Ts, hi=1.0)
    A = _check("amplitude", amplitude, hi=1000.0)
    f = _check("frequency", frequency, hi=0.05 / Ts)
    n = _check("cycles", cycles, lo=1.0, strict=False, hi=10_000.0)
    rest = _check("rest", rest, lo=0.0, strict=False, hi=3600.0)
    T = n / f
    t = np.arange(int(round(T / Ts)) + 1) * Ts
    u = np.r_[A * (1.0 - t / T) * np.sin(2 * math.pi * f * t), np.zeros(int(round(rest / Ts)))]
    u[np.abs(u) < 1e-12] = 0.0
    return u


def step_profile(Ts: float, step: float = 5.0, before: float = 0.02, after: float = 0.13) -> np.ndarray:
    Ts = _check("sample_time", Ts, hi=1.0)
    step = _check("step", step, lo=-1000.0, hi=1000.0)
    if step == 0:
        raise PiezoUIOError("excitation: step must not be 0")
    u = np.zeros(int(round((before + after) / Ts)))
    u[int(round(before / Ts)):] = step
    return u


def push_profile(Ts: float, levels=(5.0, 10.0, 15.0, 7.5, 0.0), rise: float = 0.1, hold: float = 0.15):
    """(U (N,) = 0, F (N,) the force levels [mN] of the push protocol, raised-cosine ramps)."""
    Ts = _check("sample_time", Ts, hi=1.0)
    n = int(round((0.05 + len(levels) * (rise + hold) + 0.1) / Ts))
    t = np.arange(n) * Ts
    F = np.zeros(n)
    prev, t0 = 0.0, 0.05
    for lv in levels:
        a = np.clip((t - t0) / rise, 0.0, 1.0)
        F += (lv - prev) * 0.5 * (1 - np.cos(math.pi * a))
        prev, t0 = lv, t0 + rise + hold
    return np.zeros(n), F


def _step_times() -> tuple[float, float]:
    """(before, after) [s] of the step profile: step_profile's defaults."""
    return step_profile.__defaults__[1], step_profile.__defaults__[2]


def _sine_peak(Ts: float, A: float, f: float, P: float) -> float:
    """max |u| of the decaying sine A (1 - t / T) sin(2 pi f t), T = P / f, at the sample instants of its
    first half period (where its largest lobe is; at most 1 M samples evaluated: beyond, the continuous
    peak on as fine a grid)."""
    n = int(min(round(0.5 / (f * Ts)) + 1, 1_000_000))
    t = np.arange(n) * (Ts if n < 1_000_000 else 0.5 / f / (n - 1))
    return float(np.max(np.abs(A * (1.0 - t * f / P) * np.sin(2 * math.pi * f * t))))


def check_profiles(sample_time, amplitude, frequency, periods, hold, step, push_levels) -> None:
    """Refuse (PiezoUIOError, one line naming the option) profiles that are too large to hold (more than
    MAX_PROFILE_SAMPLES samples, counted before anything is allocated) or that ``identify`` would refuse:
    fewer than MIN_LOG_SAMPLES samples, no rest before the step, a step or an amplitude too small to
    measure, a sine sampled too coarsely."""
    Ts = _check("sample_time", sample_time, hi=1.0)
    A = _check("amplitude", amplitude, hi=1000.0)
    f = _check("frequency", frequency, hi=MAX_SINE_HZ)
    P = _check("periods", periods, lo=1.0, strict=False, hi=1000.0)
    hold = _check("hold", hold, lo=0.0, strict=False, hi=3600.0)
    step = _check("step", step, lo=-1000.0, hi=1000.0)
    if A < MIN_AMPLITUDE_V:
        raise PiezoUIOError(f"excitation: --amplitude {A:g} V is below {MIN_AMPLITUDE_V:g} V: identify needs a "
                            "measurable excitation")
    if abs(step) < MIN_AMPLITUDE_V:
        raise PiezoUIOError(f"excitation: --step {step:g} V is below {MIN_AMPLITUDE_V:g} V in magnitude: identify "
                            "needs a measurable step")
    if 1.0 / (f * Ts) < MIN_SAMPLES_PER_PERIOD:
        raise PiezoUIOError(f"excitation: --sample-time {Ts:g} s gives {1.0 / (f * Ts):.3g} samples per period of "
                            f"the {f:g} Hz sine (at least {MIN_SAMPLES_PER_PERIOD})")
    before, after = _step_times()
    if round(before / Ts) < MIN_PRE_SAMPLES:
        raise PiezoUIOError(f"excitation: --sample-time {Ts:g} s leaves {int(round(before / Ts))} samples at rest "
                            f"before the step (identify needs {MIN_PRE_SAMPLES}: at most "
                            f"{before / MIN_PRE_SAMPLES:g} s)")
    counts = {"quasistatic": 2 * max(round(DEFAULTS["rest"] / Ts), MIN_REST_SAMPLES)
              + (4 * max(round(hold / Ts), 1 + max(round(STEP_RISE_S / Ts), 1)) if hold > 0 else 0)
              + (P / f) / Ts + 1,
              "step": (before + after) / Ts,
              "push": (0.05 + len(push_levels) * 0.25 + 0.1) / Ts}
    for name, n in counts.items():
        if n > MAX_PROFILE_SAMPLES:
            raise PiezoUIOError(f"excitation: the {name} profile would have {n:.3g} samples (more than "
                                f"{MAX_PROFILE_SAMPLES}): raise --sample-time, or shorten --hold / --periods / "
                                "raise --frequency")
        if n < MIN_LOG_SAMPLES:
            raise PiezoUIOError(f"excitation: the {name} profile would have {int(n)} samples at --sample-time {Ts:g} s "
                                f"(identify needs {MIN_LOG_SAMPLES})")
    if hold == 0:  # the excitation is the decaying sine alone: its sampled first peak is below A
        peak = _sine_peak(Ts, A, f, P)
        if peak < MIN_AMPLITUDE_V:
            raise PiezoUIOError(f"excitation: with --hold 0 the decaying sine peaks at {peak:.3g} V, below the "
                                f"{MIN_AMPLITUDE_V:g} V identify needs: raise --amplitude (or hold the steps)")


def profiles(sample_time: float = DEFAULTS["sample_time"], amplitude: float = DEFAULTS["amplitude"],
             frequency: float = DEFAULTS["frequency"], periods: float = DEFAULTS["periods"],
             hold: float = DEFAULTS["hold"], step: float = DEFAULTS["step"],
             push_levels=DEFAULTS["push_levels"]) -> dict:
    """{name: (U (N, 2), F (N, 2) or None, comment)} for every name of PROFILES (:func:`check_profiles`
    first)."""
    check_profiles(sample_time, amplitude, frequency, periods, hold, step, push_levels)
    out = {}
    for j, ax in enumerate("yz"):
        u = quasistatic_profile(sample_time, amplitude, frequency, periods, hold)
        U = np.zeros((u.size, 2))
        U[:, j] = u
        out[f"quasistatic_{ax}"] = (U, None, f"quasi-static excitation of U{ax} (identify --quasistatic-{ax}): held steps "
                                    f"+-{amplitude:g} V ({hold:g} s each, creep), then a decaying sine "
                                    f"{amplitude:g} V -> 0 over {periods:g} periods at {frequency:g} Hz")
        s = step_profile(sample_time, step)
        U = np.zeros((s.size, 2))
        U[:, j] = s
        out[f"step_{ax}"] = (U, None, f"{step:g} V step on U{ax} from rest (identify --step-{ax})")
        u0, F = push_profile(sample_time, push_levels)
        FF = np.zeros((F.size, 2))
        FF[:, j] = F
        out[f"push_{ax}"] = (np.zeros((F.size, 2)), FF,
                             f"U = 0; push F{ax} slowly to " + ", ".join(f"{x:g}" for x in push_levels)
                             + f" mN (the planned force is the F{ax} column; identify --push-{ax})")
        d = demagnetise_profile(sample_time, amplitude)
        U = np.zeros((d.size, 2))
        U[:, j] = d
        out[f"demagnetise_{ax}"] = (U, None, f"demagnetising U{ax}: a decaying alternating voltage {amplitude:g} V -> 0 "
                                    f"over {DEMAGNETISE_CYCLES} cycles at {DEMAGNETISE_FREQUENCY:g} Hz (play it before "
                                    "the calibration and before a log the observer reads from rest)")
    return out


def write_profiles(output: str, profile: str | None = None, digits: int = 10, **options) -> list[str]:
    """Write the profiles (t, Uy, Uz; the push profiles add the planned Fy, Fz): ``output`` a folder
    (every profile, ``NAME.csv``) or one file by its extension, ``.csv``, ``.npy``, ``.mat`` or
    ``.parquet`` (the profile named by ``profile``, default quasistatic_y), or ``-`` (that profile as CSV on
    standard output). A ``.mat`` file holds the
    columns as variables and, for a Simulink From Workspace block, the matrix ``[t Uy Uz]`` named as the
    profile (``quasistatic_y``). Another extension is refused. Returns the paths written."""
    from piezo_uio.files.outputs import check_writable
    from piezo_uio.logs.table_writer import TABLE_EXTENSIONS, write_table

    Ts = options.get("sample_time", DEFAULTS["sample_time"])
    if profile is not None and profile.replace("-", "_") not in PROFILES:
        raise PiezoUIOError(f"excitation: unknown profile {profile!r} (expected one of "
                            f"{', '.join(p.replace('_', '-') for p in PROFILES)})")
    output = os.fspath(output)
    ext = os.path.splitext(output)[1].lower()
    single = ext in TABLE_EXTENSIONS or output == "-"  # ("-": one profile, CSV on standard output)
    bare = output.rstrip("/" + os.sep)
    if bare != output and os.path.splitext(bare)[1].lower() in TABLE_EXTENSIONS and not os.path.isdir(output):
        raise PiezoUIOError(f"-o {output}: a folder named like a file ({os.path.splitext(bare)[1]}): give the file "
                            f"{bare}, or a folder name without an extension")
    if ext and not single and not os.path.isdir(output):
        raise PiezoUIOError(f"-o {output}: unknown output extension {ext!r} (expected a folder, or a file "
                            f"ending in {', '.join(sorted(TABLE_EXTENSIONS))})")
    if single:
        names = [(profile or "quasistatic_y").replace("-", "_")]
        paths = [str(output)]
    else:
        if profile is not None:
            names = [profile.replace("-", "_")]
        else:
            names = list(PROFILES)
        if os.path.exists(output) and not os.path.isdir(output):
            raise PiezoUIOError(f"{output}: exists and is not a folder (give a folder, or a file ending in "
                                f"{', '.join(sorted(TABLE_EXTENSIONS))})")
        paths = [os.path.join(output, f"{n}.csv") for n in names]
    # every output writable (its folder created by this command) before the profiles are computed
    check_writable([("-o", p) for p in paths], make_dirs=not single)
    table = profiles(**options)
    if not single:
        os.makedirs(output, exist_ok=True)
    for name, path in zip(names, paths):
        U, F, comment = table[name]
        t = np.arange(U.shape[0]) * float(Ts)
        cols, header = [t, U[:, 0], U[:, 1]], ["t", "Uy", "Uz"]
        if F is not None:
            cols += [F[:, 0], F[:, 1]]
            header += ["Fy", "Fz"]
        write_table(path, header, [np.column_stack(cols)], digits=digits,
                    comments=[f"piezo_uio excitation: {name}", comment],
                    extra={name: np.column_stack([t, U])})
    return paths
