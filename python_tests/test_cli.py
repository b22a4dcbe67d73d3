"""The command-line tool: simulate against an exact zero-order-hold computation, demo, and the error
contract (one line on stderr, non-zero exit, no output file)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from piezo_uio.cli import main
from piezo_uio.reference.plant import second_order_step, zoh_response_from_step

TS = 5e-5


def _hand_model(path):
    """A hand-written model file: second-order D_ij with known closed-form step responses, linear PIs
    (one hysteron at r = 0) with the static gains, a compliance."""
    wn = {"yy": 2 * np.pi * 505, "yz": 2 * np.pi * 498, "zy": 2 * np.pi * 512, "zz": 2 * np.pi * 445}
    zeta = {"yy": 0.05, "yz": 0.08, "zy": 0.1, "zz": 0.04}
    gain = {"yy": 5.52, "yz": -0.325, "zy": -0.0713, "zz": 4.98}
    d = {
        "format": "piezo_uio.model", "version": 1, "sample_time": TS,
        "units": {"time": "s", "voltage": "V", "displacement": "um", "force": "mN", "compliance": "um/mN"},
        "dynamics": {k: {"num": [wn[k] ** 2], "den": [1.0, 2 * zeta[k] * wn[k], wn[k] ** 2]} for k in wn},
        "compliance": [[0.8, 0.03], [0.02, 1.0]],
        "hysteresis": {k: {"thresholds": [0.0], "weights": [gain[k]]} for k in wn},
        "metadata": {"note": "hand-written for the CLI test"},
    }
    path.write_text(json.dumps(d))
    return wn, zeta, gain


def test_simulate_matches_exact_zoh(tmp_path):
    wn, zeta, gain = _hand_model(tmp_path / "m.json")
    n = 4000
    t = np.arange(n) * TS
    U = np.zeros((n, 2))
    U[200:, 0] = 5.0
    U[1500:, 1] = -3.0
    U[2500:, 0] = np.linspace(5, -2, n - 2500)
    F = np.zeros((n, 2))
    F[800:, 0] = 4.0
    F[3000:, 1] = 2.5
    with open(tmp_path / "in.csv", "w") as f:
        f.write("# hand-written input\nt,Uy,Uz,Fy,Fz\n")
        for k in range(n):
            f.write(",".join(repr(float(v)) for v in (t[k], U[k, 0], U[k, 1], F[k, 0], F[k, 1])) + "\n")
    assert main(["simulate", str(tmp_path / "m.json"), str(tmp_path / "in.csv"), "-o", str(tmp_path / "out.csv"),
                 "-q"]) == 0
    out = np.genfromtxt(tmp_path / "out.csv", delimiter=",", names=True, comments="#")
    s = [[0.8, 0.03], [0.02, 1.0]]

    def resp(key, v):
        return zoh_response_from_step(lambda tt: second_order_step(wn[key], zeta[key], tt), v, TS)

    y = resp("yy", gain["yy"] * U[:, 0] - s[0][0] * F[:, 0]) + resp("yz", gain["yz"] * U[:, 1] - s[0][1] * F[:, 1])
    z = resp("zy", gain["zy"] * U[:, 0] - s[1][0] * F[:, 0]) + resp("zz", gain["zz"] * U[:, 1] - s[1][1] * F[:, 1])
    # issue 2: agrees with an exact zero-order-hold computation to 1e-6 um (the CSV carries 17 digits).
    assert np.max(np.abs(out["y"] - y)) <= 1e-6
    assert np.max(np.abs(out["z"] - z)) <= 1e-6
    np.testing.assert_array_equal(out["Uy"], U[:, 0])


def test_simulate_without_force_columns(tmp_path):
    _hand_model(tmp_path / "m.json")
    (tmp_path / "in.csv").write_text("t,Uy,Uz\n" + "".join(f"{float(k * TS)!r},1.0,0.0\n" for k in range(100)))
    assert main(["simulate", str(tmp_path / "m.json"), str(tmp_path / "in.csv"), "-o", str(tmp_path / "o.csv"), "-q"]) == 0
    out = np.genfromtxt(tmp_path / "o.csv", delimiter=",", names=True)
    assert np.all(out["Fy"] == 0) and np.all(out["Fz"] == 0)
    assert out["y"][-1] > 0


@pytest.mark.parametrize(
    "content, needle",
    [
        ("t,Uy\n0,1\n", "Uz"),                      # a missing required column is named
        ("t,Uy,Uz\n0,1,0\n5e-05,abc,0\n", "line 3"),  # a non-numeric cell: its line
        ("", "empty"),
    ],
)
def test_simulate_bad_input_one_line_error_no_output(tmp_path, capsys, content, needle):
    (tmp_path / "in.csv").write_text(content)
    rc = main(["simulate", "paper", str(tmp_path / "in.csv"), "-o", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err.strip()
    assert rc == 1
    assert len(err.splitlines()) == 1 and needle in err and "in.csv" in err
    assert not (tmp_path / "o.csv").exists()
    assert list(tmp_path.iterdir()) == [tmp_path / "in.csv"]  # no temporary file left either


def test_bad_model_file_is_one_line(tmp_path, capsys):
    (tmp_path / "m.json").write_text(json.dumps({"format": "piezo_uio.model", "version": 1}))
    (tmp_path / "in.csv").write_text("t,Uy,Uz\n0,0,0\n")
    assert main(["simulate", str(tmp_path / "m.json"), str(tmp_path / "in.csv"), "-o", str(tmp_path / "o.csv")]) == 1
    err = capsys.readouterr().err.strip()
    assert "m.json" in err and len(err.splitlines()) == 1


def test_demo_calibration_part(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--no-estimation"]) == 0
    out = capsys.readouterr().out
    assert "Fig. 2" in out and "Fig. 3" in out
    assert (tmp_path / "fig2_step_responses.png").stat().st_size > 10_000
    assert (tmp_path / "fig3_hysteresis.png").stat().st_size > 10_000


def test_console_script_help():
    r = subprocess.run([sys.executable, "-m", "piezo_uio.cli", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "simulate" in r.stdout and "estimate" in r.stdout
