"""The files a lab's tools write, each written here by its own library (scipy.io.savemat, asammdf, npTDMS,
h5py, pyarrow), read back to the same numbers as a plain CSV of the same data: bit for bit where the
file holds the float64 values as they are, and a test per refusal (ambiguous names, several time
bases, unknown units, a renamed file, a missing optional library)."""

from __future__ import annotations

import importlib
import os

import numpy as np
import pytest

from piezo_uio import logs
from piezo_uio.errors import LogError

N = 1000  # samples: several blocks at chunk_size 300, and several chunks of every library
COLS = ("t", "Uy", "Uz", "y", "z", "Fy", "Fz")


def _need(module):
    """The optional reader's library: skipped where it is not installed, but never in CI (the test extra
    brings it, so a missing one there is a failure)."""
    if os.environ.get("CI"):
        return importlib.import_module(module)
    return pytest.importorskip(module)


def _data(n=N, seed=5):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 5e-5 + 0.25  # the same expression as a TDMS waveform's time (wf_start_offset + k * dt)
    cols = {"t": t, "Uy": rng.uniform(-9, 9, n), "Uz": rng.normal(0, 3, n), "y": rng.normal(0, 20, n),
            "z": rng.normal(0, 20, n), "Fy": rng.normal(0, 1, n), "Fz": rng.normal(0, 5, n)}
    cols["y"][17] = np.nan
    cols["Fz"][3] = np.inf
    return cols


def _csv(path, cols, sep=",", decimal="."):
    lines = [sep.join(cols)] + [sep.join(repr(float(cols[c][k])).replace(".", decimal) for c in cols)
                                for k in range(len(cols["t"]))]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    cols = _data()
    return cols, logs.read_log(_csv(tmp_path_factory.mktemp("ref") / "ref.csv", cols))


def _same(path, reference, fmt=None, columns=None, exact=True):
    with logs.open_log(path, chunk_size=300, columns=columns) as r:
        ch = r.read_all()
        if fmt is not None:
            assert r.info.format == fmt
    for a, b in ((ch.t, reference.t), (ch.U, reference.U), (ch.delta, reference.delta), (ch.F, reference.F)):
        if exact:
            assert a.tobytes() == b.tobytes(), path  # bit for bit (NaN, inf and -0.0 included)
        else:
            np.testing.assert_allclose(a, b, rtol=4e-16, atol=0, err_msg=str(path))  # one multiplication: 1 ulp
    return r


def _raises(path, *parts, **kw):
    with pytest.raises(LogError) as ei:
        logs.read_log(path, **kw)
    msg = str(ei.value)
    assert "\n" not in msg
    for p in parts:
        assert p in msg, msg
    return msg


# ------------------------------------------------------------------------------------------ MATLAB .mat
def _controldesk(cols, units=None, xindex=None, names=None):
    units = units or {}
    Y = np.zeros((1, 6), dtype=[("Name", "O"), ("Type", "O"), ("Data", "O"), ("Unit", "O"), ("XIndex", "O")])
    for k, c in enumerate(COLS[1:]):
        name = (names or {}).get(c, f'"Model Root"/"Plant IO"/"{c}"')
        Y[0, k] = (name, "Output", cols[c][None, :], units.get(c, ""), (xindex or {}).get(c, 1))
    X = np.zeros((1, 2), dtype=[("Name", "O"), ("Type", "O"), ("Data", "O"), ("Unit", "O")])
    X[0, 0] = ("", "Time", cols["t"][None, :], "s")
    X[0, 1] = ("", "Time", cols["t"][None, :] * 2, "s")
    return {"X": X, "Y": Y, "Description": "a test", "Capture": "none"}


def test_controldesk_mat_reads_the_same_numbers_as_csv(tmp_path, ref):
    import scipy.io

    cols, reference = ref
    p = tmp_path / "rec.mat"
    scipy.io.savemat(p, {"rec_001": _controldesk(cols)}, do_compression=True)
    r = _same(p, reference, "mat-v5")
    assert r.info.columns["Uy"] == '"Model Root"/"Plant IO"/"Uy"'
    # a struct field path and the full path choose a signal too
    _same(p, reference, columns={"Uy": "rec_001.Y(1)", "y": '"Model Root"/"Plant IO"/"y"'})


def test_controldesk_units_are_converted(tmp_path, ref):
    import scipy.io

    cols, reference = ref
    c = dict(cols)
    c["y"] = cols["y"] * 1e-3  # mm
    p = tmp_path / "rec.mat"
    scipy.io.savemat(p, {"rec": _controldesk(c, units={"y": "mm", "Uy": "V"})})
    with logs.open_log(p) as r:
        ch = r.read_all()
        assert r.info.units == {"t": "s", "y": "mm", "Uy": "V"}
    np.testing.assert_allclose(ch.delta[:, 0], reference.delta[:, 0], rtol=4e-16)  # two roundings: 2 ulp
    scipy.io.savemat(p, {"rec": _controldesk(cols, units={"y": "furlong"})})
    _raises(p, "rec.mat", "signal", "y", "unknown unit 'furlong'")


def test_controldesk_several_time_bases_refused(tmp_path, ref):
    import scipy.io

    cols, _ = ref
    p = tmp_path / "rec.mat"
    scipy.io.savemat(p, {"rec": _controldesk(cols, xindex={"z": 2})})
    _raises(p, "2 time bases", "rec.X(1)", "rec.X(2): z")


def test_simulink_structure_with_time(tmp_path, ref):
    import scipy.io

    cols, reference = ref
    sig = np.zeros((1, 3), dtype=[("values", "O"), ("dimensions", "O"), ("label", "O"), ("blockName", "O")])
    sig[0, 0] = (np.c_[cols["Uy"], cols["Uz"]], 2, "U", "plant/To Workspace")
    sig[0, 1] = (np.c_[cols["y"], cols["z"]], 2, "", "plant/Sensors/delta")
    sig[0, 2] = (np.c_[cols["Fy"], cols["Fz"]], 2, "F", "plant/F")
    p = tmp_path / "sim.mat"
    scipy.io.savemat(p, {"simout": {"time": cols["t"][:, None], "signals": sig}})
    m = {"Uy": "U:1", "Uz": "U:2", "y": "plant/Sensors/delta:1", "z": "simout.signals(2).values:2",
         "Fy": "F:1", "Fz": "F:2"}
    _same(p, reference, "mat-v5", columns=m)
    # one signal per column, matched by label
    sig = np.zeros((1, 6), dtype=[("values", "O"), ("dimensions", "O"), ("label", "O"), ("blockName", "O")])
    for k, c in enumerate(COLS[1:]):
        sig[0, k] = (cols[c][:, None], 1, "", f"plant/Scopes/{c}")
    scipy.io.savemat(p, {"simout": {"time": cols["t"][:, None], "signals": sig}})
    _same(p, reference, "mat-v5")


def test_mat_matrix_by_position_and_by_index(tmp_path, ref):
    import scipy.io

    cols, reference = ref
    p = tmp_path / "m.mat"
    scipy.io.savemat(p, {"data": np.column_stack([cols[c] for c in COLS])})
    _same(p, reference, "mat-v5")
    order = ("t", "y", "z", "Uy", "Uz", "Fy", "Fz")
    scipy.io.savemat(p, {"data": np.column_stack([cols[c] for c in order])})
    m = {c: f"data:{order.index(c) + 1}" for c in COLS}
    _same(p, reference, columns=m)


# ------------------------------------------------------------------------------------------ MDF4
def _mdf(path, cols, groups=None, units=None):
    asammdf = _need("asammdf")
    mdf = asammdf.MDF(version="4.10")
    groups = groups or {0: COLS[1:]}
    for g, names in groups.items():
        t = cols["t"] if g == 0 else cols["t"] * 2
        mdf.append([asammdf.Signal(cols[c], t, name=f"Model Root/Plant IO/{c}", unit=(units or {}).get(c, ""))
                    for c in names], acq_name=f"raster {g}")
    mdf.save(path, overwrite=True)
    mdf.close()
    return path


def test_mdf4_reads_the_same_numbers_as_csv(tmp_path, ref):
    cols, reference = ref
    p = _mdf(tmp_path / "a.mf4", cols, units={"Uy": "V", "y": "um", "Fy": "mN"})
    r = _same(p, reference, "mdf")
    assert r.info.units["y"] == "um"


def test_mdf4_units_and_time_bases(tmp_path, ref):
    cols, reference = ref
    c = dict(cols)
    c["z"] = cols["z"] * 1e3  # nm
    p = _mdf(tmp_path / "nm.mf4", c, units={"z": "nm"})
    ch = logs.read_log(p)
    np.testing.assert_allclose(ch.delta[:, 1], reference.delta[:, 1], rtol=4e-16)  # two roundings: 2 ulp
    p = _mdf(tmp_path / "two.mf4", cols, groups={0: ("Uy", "Uz", "y"), 1: ("z", "Fy", "Fz")})
    _raises(p, "2 time bases", "group 0 (raster 0): Uy, Uz, y", "group 1 (raster 1): z")
    p = _mdf(tmp_path / "bad.mf4", cols, units={"Uy": "A"})
    _raises(p, "signal Model Root/Plant IO/Uy", "unknown unit 'A'")


def test_mdf_without_asammdf_names_the_extra(tmp_path, monkeypatch, ref):
    import sys

    cols, _ = ref
    p = _mdf(tmp_path / "a.mf4", cols)
    monkeypatch.setitem(sys.modules, "asammdf", None)
    _raises(p, "a.mf4", "needs asammdf", "pip install 'piezo_uio[lab]'")


# ------------------------------------------------------------------------------------------ TDMS
def _tdms(path, cols, increment=5e-5, units=None, group="Rig"):
    nptdms = _need("nptdms")
    with nptdms.TdmsWriter(path) as w:
        for part in (slice(0, 400), slice(400, None)):  # two segments
            objs = []
            for c in COLS[1:]:
                props = {"wf_increment": increment if c != "Fz" else increment, "wf_start_offset": 0.25,
                         "unit_string": (units or {}).get(c, "")}
                objs.append(nptdms.ChannelObject(group, c, cols[c][part], properties=props))
            w.write_segment(objs)
    return path


def test_tdms_waveforms_read_the_same_numbers_as_csv(tmp_path, ref):
    cols, reference = ref
    p = _tdms(tmp_path / "a.tdms", cols, units={"Uy": "V", "y": "um"})
    _same(p, reference, "tdms")


def test_tdms_units_and_rates(tmp_path, ref):
    cols, reference = ref
    c = dict(cols)
    c["Uz"] = cols["Uz"] * 1e3  # mV
    p = _tdms(tmp_path / "mv.tdms", c, units={"Uz": "mV"})
    np.testing.assert_allclose(logs.read_log(p).U[:, 1], reference.U[:, 1], rtol=4e-16)  # 2 roundings
    nptdms = _need("nptdms")
    p = tmp_path / "rates.tdms"
    with nptdms.TdmsWriter(p) as w:
        w.write_segment([nptdms.ChannelObject("Rig", c, cols[c], properties={
            "wf_increment": 5e-5 if c in ("Uy", "Uz") else 1e-4}) for c in COLS[1:]])
    _raises(p, "2 time bases", "wf_increment 5e-05 s", "wf_increment 0.0001 s")


# ------------------------------------------------------------------------------------------ HDF5
def test_hdf5_named_datasets_top_level_or_in_a_group(tmp_path, ref):
    import h5py

    cols, reference = ref
    p = tmp_path / "a.h5"
    with h5py.File(p, "w") as f:
        f.create_dataset("time", data=cols["t"])
        g = f.create_group("rig/sensors")
        for c in COLS[1:]:
            ds = g.create_dataset(c, data=cols[c][:, None], chunks=(128, 1))
            ds.attrs["unit"] = {"Uy": "V", "Uz": "V", "y": "um", "z": "um"}.get(c, "mN")
    _same(p, reference, "hdf5")
    with h5py.File(p, "a") as f:
        f.create_dataset("other/y", data=cols["y"])
    _raises(p, "'y' (for y) matches 2 signals", "'other/y'", "'rig/sensors/y'")
    _same(p, reference, columns={"y": "rig/sensors/y"})


# ------------------------------------------------------------------------------------------ Parquet / Feather
def test_parquet_and_feather(tmp_path, ref):
    import pyarrow as pa
    import pyarrow.feather as feather
    import pyarrow.parquet as pq

    cols, reference = ref
    table = pa.table({c: cols[c] for c in COLS})
    p = tmp_path / "a.parquet"
    pq.write_table(table, p, row_group_size=256)
    _same(p, reference, "parquet")
    f = tmp_path / "a.feather"
    feather.write_feather(table, f, chunksize=256)
    _same(f, reference, "feather")
    # a unit in the field's metadata, or in the name
    fields = [pa.field(c, pa.float64(), metadata={"unit": "mm"} if c == "y" else None) for c in COLS]
    data = {c: cols[c] * (1e-3 if c == "y" else 1) for c in COLS}
    pq.write_table(pa.table(data, schema=pa.schema(fields)), p)
    np.testing.assert_allclose(logs.read_log(p).delta[:, 0], reference.delta[:, 0], rtol=4e-16)  # 2 ulp
    named = {("z [nm]" if c == "z" else c): cols[c] * (1e3 if c == "z" else 1) for c in COLS}
    pq.write_table(pa.table(named), p)
    np.testing.assert_allclose(logs.read_log(p).delta[:, 1], reference.delta[:, 1], rtol=4e-16)  # 2 ulp


# ------------------------------------------------------------------------------------------ CSV
def test_csv_semicolons_and_decimal_commas(tmp_path, ref):
    cols, reference = ref
    p = _csv(tmp_path / "eu.csv", cols, sep=";", decimal=",")
    _same(p, reference, "csv")
    p = tmp_path / "mixed.csv"
    text = _csv(tmp_path / "x.csv", cols, sep=";", decimal=",").read_text().splitlines()
    text[5] = text[5].replace(",", ".", 1)
    p.write_text("\n".join(text) + "\n")
    _raises(p, "line 6", "not a number", "decimal commas")
    p = tmp_path / "comma.csv"
    p.write_text("t,Uy,Uz,y,z\n0,1,2,3,4\n0.1,1,2,-0,0061,4\n")
    _raises(p, "line 3", "long row")
    p.write_text("t,Uy,Uz,y,z\n0,1,2,3,4\n0.1,1,2,\"-0,0061\",4\n")
    _raises(p, "line 3", "'-0,0061'", "decimal comma")


def test_csv_unit_row_and_unit_headers(tmp_path, ref):
    cols, reference = ref
    c = dict(cols)
    c["y"] = cols["y"] * 1e-3
    c["t"] = cols["t"] * 1e3
    lines = ["t;Uy [V];Uz;y (mm);z;Fy;Fz", "ms;;V;mm;um;mN;mN"]
    lines += [";".join(repr(float(c[k][i])) for k in COLS) for i in range(N)]
    p = tmp_path / "u.csv"
    p.write_text("\n".join(lines) + "\n")
    with logs.open_log(p) as r:
        ch = r.read_all()
        assert r.info.units == {"t": "ms", "Uy": "V", "Uz": "V", "y": "mm", "z": "um", "Fy": "mN", "Fz": "mN"}
        assert r.info.columns["y"] == "y (mm)"
    np.testing.assert_allclose(ch.delta[:, 0], reference.delta[:, 0], rtol=4e-16)  # 2 roundings: 2 ulp
    np.testing.assert_allclose(ch.t, reference.t, rtol=4e-16)
    assert ch.U.tobytes() == reference.U.tobytes()  # in V already: untouched
    p.write_text("t,Uy,Uz,y [inch],z\n0,1,2,3,4\n1,1,2,3,4\n")
    _raises(p, "line 1, column y [inch]", "unknown unit 'inch'", "m, mm, um, nm")
    p.write_text("t,Uy,Uz,y,z\ns,V,V,ms,um\n0,1,2,3,4\n1,1,2,3,4\n")
    _raises(p, "column y", "'ms' is not a unit of y")
    p.write_text("t,Uy,Uz,y [mm],z\ns,V,V,um,um\n0,1,2,3,4\n1,1,2,3,4\n")
    _raises(p, "line 2", "'um' in the unit row, 'mm' in the header")


# ------------------------------------------------------------------------------------------ no silent misread
def test_no_unit_and_implausible_magnitudes_warn(tmp_path, ref):
    cols, _ = ref
    c = dict(cols)
    c["y"] = cols["y"] * 1e-6  # metres, written without a unit
    with logs.open_log(_csv(tmp_path / "m.csv", c)) as r:
        r.read_all()
        w = " ".join(r.warnings)
    assert "column y: no unit given" in w and "m or mm" in w
    with logs.open_log(_csv(tmp_path / "ok.csv", cols)) as r:
        r.read_all()
        assert r.warnings == []


def test_npy_columns_in_another_order_warn(tmp_path, ref):
    cols, reference = ref
    c = dict(cols)
    for k in ("y", "z"):
        c[k] = cols[k] * 3  # up to ~100 um: beyond any drive voltage
    swapped = np.column_stack([c[k] for k in ("t", "y", "z", "Uy", "Uz")])
    p = tmp_path / "s.npy"
    np.save(p, swapped)
    with logs.open_log(p) as r:
        r.read_all()
        assert any("read by position" in w and "another order" in w for w in r.warnings), r.warnings
    np.save(p, np.column_stack([c[k] for k in ("t", "Uy", "Uz", "y", "z")]))
    with logs.open_log(p) as r:
        r.read_all()
        assert not any("read by position" in w for w in r.warnings)


def test_renamed_files_and_unknown_extensions_refused(tmp_path, ref):
    cols, _ = ref
    p = tmp_path / "a.npy"
    np.save(p, np.column_stack([cols[c] for c in COLS]))
    q = tmp_path / "a.parquet"
    q.write_bytes(p.read_bytes())
    _raises(q, "the extension says parquet but the file starts as npy")
    r = tmp_path / "a.xyz"
    r.write_bytes(p.read_bytes())
    logs.read_log(r)  # by content
    r.write_text("hello\n")
    _raises(r, "unknown log format '.xyz'", ".mf4", ".tdms", ".parquet")


def test_npy_columns_by_index_and_csv_headers_by_path(tmp_path, ref):
    cols, reference = ref
    order = ("t", "z", "y", "Uz", "Uy", "Fz", "Fy")
    p = tmp_path / "o.npy"
    np.save(p, np.column_stack([cols[c] for c in order]))
    with logs.open_log(p, columns={c: f"data:{order.index(c) + 1}" for c in COLS}) as r:
        r.read_all()
        assert not any("read by position" in w for w in r.warnings)
    _same(p, reference, columns={c: f"data:{order.index(c) + 1}" for c in COLS})
    # a CSV exported with ControlDesk paths (and other case) as its header
    named = {(c if c == "t" else f'"Model Root"/"Plant IO"/"{c.upper() if c in ("y", "z") else c}"'): cols[c]
             for c in COLS}
    _same(_csv(tmp_path / "cd.csv", named), reference)
    two = dict(named)
    two["Rig/Uy"] = cols["Uy"]
    _raises(_csv(tmp_path / "two.csv", two), "'Uy' (for Uy) matches 2 columns", "'Rig/Uy'")


def test_mat73_struct_of_vectors(tmp_path, ref):
    import h5py

    cols, reference = ref
    p = tmp_path / "s73.mat"
    with h5py.File(p, "w", userblock_size=512) as f:  # MATLAB's layout of a 1x1 struct `rec` of n x 1 columns
        g = f.create_group("rec")
        g.attrs["MATLAB_class"] = np.bytes_("struct")
        for c in COLS:
            g.create_dataset(c, data=cols[c][None, :]).attrs["MATLAB_class"] = np.bytes_("double")
    with open(p, "r+b") as f:
        f.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: test HDF5 schema 1.00 .".ljust(116))
    _same(p, reference, "mat-v7.3")


def test_tdms_time_channel_and_missing_library(tmp_path, monkeypatch, ref):
    import sys

    cols, reference = ref
    nptdms = _need("nptdms")
    p = tmp_path / "t.tdms"
    with nptdms.TdmsWriter(p) as w:  # no waveform properties: the time is a channel
        w.write_segment([nptdms.ChannelObject("Rig", "Time", cols["t"], properties={"unit_string": "s"})] +
                        [nptdms.ChannelObject("Rig", c, cols[c]) for c in COLS[1:]])
    _same(p, reference, "tdms")
    monkeypatch.setitem(sys.modules, "nptdms", None)
    _raises(p, "t.tdms", "needs npTDMS", "pip install 'piezo_uio[lab]'")


def test_mdf4_float32_and_integer_channels_through_asammdf(tmp_path, ref):
    cols, _ = ref
    c = dict(cols)
    c["Uy"] = cols["Uy"].astype(np.float32)  # not a plain float64: decoded by asammdf's get
    c["Uz"] = np.round(cols["Uz"] * 100).astype(np.int16)
    ch = logs.read_log(_mdf(tmp_path / "f32.mf4", c))
    assert ch.U[:, 0].tobytes() == c["Uy"].astype(np.float64).tobytes()
    assert ch.U[:, 1].tobytes() == c["Uz"].astype(np.float64).tobytes()
    assert ch.delta.tobytes() == np.c_[cols["y"], cols["z"]].tobytes()  # the float64 ones as they are
