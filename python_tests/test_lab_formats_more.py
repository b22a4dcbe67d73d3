"""The lab formats beyond test_lab_formats.py: ControlDesk and Simulink recordings saved as MATLAB v7.3
(HDF5 with object references, written here with h5py in MATLAB's layout), MDF3 written by asammdf, the
plausibility and order warnings against the model's own ranges, and bounded memory for a Parquet file of
one huge row group and for HDF5 / MDF chunks."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_uio import logs
from piezo_uio.logs.reader import LogReader
from test_lab_formats import COLS, N, _csv, _data, _need, _raises, _same  # (the helpers shared)


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    cols = _data()
    return cols, logs.read_log(_csv(tmp_path_factory.mktemp("ref") / "ref.csv", cols))


# ------------------------------------------------------------------------------------------ MATLAB v7.3
class _MatWriter:
    """MATLAB's v7.3 layout, written with h5py: dimensions reversed, ``MATLAB_class`` on every variable,
    char as uint16, a 1x1 struct a group of its fields, a struct array a group whose fields are datasets
    of object references into ``#refs#`` (one per element), empty arrays with ``MATLAB_empty``."""

    def __init__(self, f):
        import h5py

        self.h5py, self.f, self.count = h5py, f, 0
        self.refs = f.create_group("#refs#")

    def put(self, parent, name, value):
        h5py = self.h5py
        if isinstance(value, dict):
            g = parent.create_group(name)
            g.attrs["MATLAB_class"] = np.bytes_("struct")
            for k, v in value.items():
                self.put(g, k, v)
            return g
        if isinstance(value, list):  # a 1 x K struct array
            g = parent.create_group(name)
            g.attrs["MATLAB_class"] = np.bytes_("struct")
            for k in value[0]:
                refs = [self.ref(item[k]) for item in value]
                g.create_dataset(k, data=np.array(refs, dtype=h5py.ref_dtype).reshape(len(value), 1))
            return g
        if isinstance(value, str):
            if not value:
                ds = parent.create_dataset(name, data=np.zeros(2, dtype=np.uint64))
                ds.attrs["MATLAB_empty"] = np.uint8(1)
            else:
                ds = parent.create_dataset(name, data=np.array([ord(c) for c in value], np.uint16)[:, None])
                ds.attrs["MATLAB_int_decode"] = np.int32(2)
            ds.attrs["MATLAB_class"] = np.bytes_("char")
            return ds
        arr = np.atleast_2d(np.asarray(value, dtype=np.float64))  # MATLAB's shape
        big = arr.size > 100  # long arrays chunked and compressed, as MATLAB saves them
        ds = parent.create_dataset(name, data=arr.T, chunks=tuple(min(d, 4096) for d in arr.T.shape) if big else None,
                                   compression="gzip" if big else None)
        ds.attrs["MATLAB_class"] = np.bytes_("double")
        return ds

    def ref(self, value):
        self.count += 1
        return self.put(self.refs, f"r{self.count}", value).ref


def _save73(path, variables):
    import h5py

    with h5py.File(path, "w", userblock_size=512) as f:
        w = _MatWriter(f)
        for name, value in variables.items():
            w.put(f, name, value)
    with open(path, "r+b") as f:
        f.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: test HDF5 schema 1.00 .".ljust(116))
    return path


def _controldesk73(cols, units=None, xindex=None):
    units, xindex = units or {}, xindex or {}
    Y = [{"Name": f'"Model Root"/"Plant IO"/"{c}"', "Type": "Output", "Data": cols[c][None, :],
          "Unit": units.get(c, ""), "XIndex": float(xindex.get(c, 1))} for c in COLS[1:]]
    X = [{"Name": "", "Type": "Time", "Data": cols["t"][None, :], "Unit": "s"},
         {"Name": "", "Type": "Time", "Data": cols["t"][None, :] * 2, "Unit": "s"}]
    return {"X": X, "Y": Y, "Description": "a test", "Capture": {"Length": 1.0}}


def test_controldesk_mat73_reads_the_same_numbers_as_csv(tmp_path, ref):
    cols, reference = ref
    p = _save73(tmp_path / "rec.mat", {"rec_001": _controldesk73(cols)})
    r = _same(p, reference, "mat-v7.3")
    assert r.info.columns["Uy"] == '"Model Root"/"Plant IO"/"Uy"'
    _same(p, reference, columns={"Uy": "rec_001.Y(1)", "y": '"Model Root"/"Plant IO"/"y"'})
    c = dict(cols)
    c["y"] = cols["y"] * 1e-3
    p = _save73(tmp_path / "mm.mat", {"rec": _controldesk73(c, units={"y": "mm", "Uy": "V"})})
    with logs.open_log(p) as r:
        ch = r.read_all()
        assert r.info.units == {"t": "s", "y": "mm", "Uy": "V"}
    np.testing.assert_allclose(ch.delta[:, 0], reference.delta[:, 0], rtol=4e-16)  # two roundings: 2 ulp
    p = _save73(tmp_path / "two.mat", {"rec": _controldesk73(cols, xindex={"z": 2})})
    _raises(p, "2 time bases", "rec.X(1)", "rec.X(2): z")
    p = _save73(tmp_path / "bad.mat", {"rec": _controldesk73(cols, units={"y": "furlong"})})
    _raises(p, "bad.mat", "signal", "y", "unknown unit 'furlong'")


def test_simulink_structure_with_time_mat73(tmp_path, ref):
    cols, reference = ref
    sig = [{"values": np.c_[cols["Uy"], cols["Uz"]], "dimensions": 2.0, "label": "U", "blockName": "plant/U"},
           {"values": np.c_[cols["y"], cols["z"]], "dimensions": 2.0, "label": "", "blockName": "plant/Sensors/delta"},
           {"values": np.c_[cols["Fy"], cols["Fz"]], "dimensions": 2.0, "label": "F", "blockName": "plant/F"}]
    p = _save73(tmp_path / "sim.mat", {"simout": {"time": cols["t"][:, None], "signals": sig, "blockName": "plant"}})
    m = {"Uy": "U:1", "Uz": "U:2", "y": "plant/Sensors/delta:1", "z": "simout.signals(2).values:2",
         "Fy": "F:1", "Fz": "F:2"}
    _same(p, reference, "mat-v7.3", columns=m)
    sig = [{"values": cols[c][:, None], "dimensions": 1.0, "label": "", "blockName": f"plant/Scopes/{c}"}
           for c in COLS[1:]]
    p = _save73(tmp_path / "one.mat", {"simout": {"time": cols["t"][:, None], "signals": sig}})
    _same(p, reference, "mat-v7.3")
    sig[2]["values"] = cols["Uz"][:-1, None]
    p = _save73(tmp_path / "short.mat", {"simout": {"time": cols["t"][:, None], "signals": sig}})
    _raises(p, "simout.signals(3).values", "not (time samples 1000, columns)")


def test_mat73_recording_is_streamed(tmp_path):
    """A long v7.3 recording is read piece by piece: every sample once, in pieces of whole chunks (65536
    samples here), never a whole dataset (h5py's reads counted)."""
    import h5py

    n = 200_000
    cols = _data(n, seed=2)
    p = _save73(tmp_path / "long.mat", {"rec": _controldesk73(cols)})
    sizes = []
    real = h5py.Dataset.__getitem__

    def counting(self, sel):
        out = real(self, sel)
        if getattr(out, "size", 1) > 64:  # (not the names, units and XIndex)
            sizes.append(out.size)
        return out

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(h5py.Dataset, "__getitem__", counting)
        with LogReader(p, chunk_size=4096, _block_bytes=4096) as r:  # blocks of 4096 samples
            got = sum(len(c) for c in r.iter_chunks())
    assert got == n
    assert max(sizes) == 1 << 16 < n  # 16 chunks of 4096 samples at a time
    assert sum(sizes) == 7 * n  # t and the six signals, each sample read once


def cell_ref(f):
    """A reference to a cell that holds itself, made in the open h5py file ``f``."""
    import h5py

    cell = f["#refs#"].create_dataset("self", shape=(1, 1), dtype=h5py.ref_dtype)
    cell.attrs["MATLAB_class"] = np.bytes_("cell")
    cell[0, 0] = cell.ref
    return cell.ref


def test_mat73_recording_refusals(tmp_path, ref):
    import h5py

    cols, _ = ref
    rec = _controldesk73(cols)
    rec["Y"][2]["Data"] = "not numbers"
    _raises(_save73(tmp_path / "char.mat", {"rec": rec}), "char.mat", "rec.Y(3).Data", "not a real numeric array")
    p = _save73(tmp_path / "sizes.mat", {"rec": _controldesk73(cols)})
    with h5py.File(p, "r+") as f:  # one field of the struct array with a reference fewer
        names = f["rec/Y/Name"][()]
        del f["rec/Y/Name"]
        f["rec/Y"].create_dataset("Name", data=names[:-1])
    _raises(p, "sizes.mat", "rec.Y", "fields of a struct array have different sizes")
    p = _save73(tmp_path / "loop.mat", {"rec": _controldesk73(cols)})
    with h5py.File(p, "r+") as f:  # a cell that holds itself (nesting without end) as a signal's Unit
        units = f["rec/Y/Unit"][()]
        units[0, 0] = cell_ref(f)
        f["rec/Y/Unit"][...] = units
    _raises(p, "loop.mat", "rec.Y.Unit(1)", "nested more than 8 deep")
    # the fields the mapping does not read are not looked at (a hostile Description does not matter)
    p = _save73(tmp_path / "other.mat", {"rec": _controldesk73(cols)})
    with h5py.File(p, "r+") as f:
        del f["rec/Description"]
        f["rec"].create_dataset("Description", data=np.array([[cell_ref(f)]], dtype=h5py.ref_dtype))
        f["rec/Description"].attrs["MATLAB_class"] = np.bytes_("cell")
    logs.read_log(p)


# ------------------------------------------------------------------------------------------ MDF3
@pytest.mark.parametrize("ext", [".mdf", ".dat"])
def test_mdf3_reads_the_same_numbers_as_csv(tmp_path, ref, ext):
    asammdf = _need("asammdf")
    cols, reference = ref
    mdf = asammdf.MDF(version="3.30")
    mdf.append([asammdf.Signal(cols[c], cols["t"], name=f"Model Root/Plant IO/{c}", unit="um" if c in "yz" else "")
                for c in COLS[1:]], acq_name="raster")
    mdf.save(tmp_path / "a.mdf", overwrite=True)
    mdf.close()
    p = (tmp_path / "a.mdf").rename(tmp_path / f"a{ext}")  # (asammdf names its MDF3 files .mdf; INCA writes .dat)
    with open(p, "rb") as f:
        assert f.read(8) == b"MDF     " and b"3.30" in f.read(16)  # what asammdf wrote is MDF 3.30
    r = _same(p, reference, "mdf")
    assert r.info.units == {"t": "s", "y": "um", "z": "um"}  # (MDF3 keeps units in the conversion block)


@pytest.mark.parametrize("version,ext", [("4.10", "mf4"), ("3.30", "mdf")])
def test_mdf_fragments_smaller_than_a_data_block(tmp_path, ref, monkeypatch, version, ext):
    """One data block read in many fragments (asammdf refills the bytearray of a fragment when it reads
    the next: kept views of it would then show later samples), to the same numbers."""
    asammdf = _need("asammdf")
    from piezo_uio.logs import mdf as mdf_reader

    cols, reference = ref
    m = asammdf.MDF(version=version)
    m.append([asammdf.Signal(cols[c], cols["t"], name=f"Model Root/Plant IO/{c}") for c in COLS[1:]])
    m.save(tmp_path / f"a.{ext}", overwrite=True)
    m.close()
    monkeypatch.setattr(mdf_reader, "_FRAGMENT_BYTES", 64 * 100)  # 100 records of 64 bytes per fragment
    _same(tmp_path / f"a.{ext}", reference, "mdf")


# ------------------------------------------------------------------------------------------ the model's ranges
def _ranged_model(volts):
    from piezo_uio.model.model import Model
    from piezo_uio.model.paper import paper_model

    base = paper_model()
    return Model(base.sample_time, dict(base.dynamics), base.compliance, dict(base.hysteresis),
                 voltage_range={"Uy": (-volts, volts), "Uz": (-volts, volts)})


def _warnings(path, model=None, **kw):
    from piezo_uio.hysteresis.front_end import model_ranges

    with logs.open_log(path, ranges=model_ranges(model) if model is not None else None, **kw) as r:
        r.read_all()
        return r.warnings


def test_model_ranges_from_the_voltage_range_and_the_gains():
    from piezo_uio.hysteresis.front_end import model_ranges
    from piezo_uio.model.paper import paper_model

    r = model_ranges(paper_model())
    assert r["Uy"] == r["Uz"] == 10.0  # no calibrated range: the +-10 V drive range
    assert 40 < r["y"] < 80 and 40 < r["z"] < 80  # the paper's cantilever: tens of um at 10 V
    small = model_ranges(_ranged_model(2.0))
    assert small["Uy"] == 2.0 and small["y"] < r["y"] / 3  # a fifth of the drive: a fraction of the stroke
    with pytest.raises(TypeError, match="needs a Model"):
        model_ranges({"Uy": 1})
    with pytest.raises(ValueError, match=r"ranges\['y'\] must be a positive number"):
        logs.open_log("x.csv", ranges={"Uy": 1.0, "Uz": 1.0, "y": -1.0, "z": 1.0})
    with pytest.raises(ValueError, match=r"ranges: unknown column 'Fy'"):
        logs.open_log("x.csv", ranges={"Fy": 1.0})


@pytest.mark.parametrize("unit,factor,hint", [("m", 1e-6, "m or mm"), ("mm", 1e-3, "m or mm"), ("nm", 1e3, "nm")])
def test_displacement_in_another_unit_warns_against_the_model(tmp_path, ref, unit, factor, hint):
    from piezo_uio.model.paper import paper_model

    cols, _ = ref
    c = dict(cols)
    c["y"] = cols["y"] * factor  # written without a unit
    p = _csv(tmp_path / f"{unit}.csv", c)
    w = " ".join(_warnings(p, paper_model()))
    assert "column y: no unit given" in w and "implausible for the model (range 58.4 um)" in w, w
    assert f"is it in {hint}?" in w and "column z" not in w
    if unit == "mm":  # the fixed ranges (1 nm to 1 cm) let a log in mm through: only the model's range tells
        assert _warnings(p) == []
        with logs.open_log(p, ranges={"Uy": 10.0, "Uz": 10.0}) as r:  # no displacement range: the fixed ones
            assert r.warnings == []
    assert _warnings(_csv(tmp_path / "ok.csv", cols), paper_model()) == []
    c = {k: v for k, v in cols.items()}
    for k in ("y", "z", "Uy", "Uz"):
        c[k] = cols[k] * 1e-3  # a log at 1/1000 of the drive and of the stroke: small, not another unit
    assert _warnings(_csv(tmp_path / "rest.csv", c), paper_model()) == []


def test_voltage_in_mv_warns_against_the_models_calibrated_range(tmp_path, ref):
    cols, _ = ref
    c = dict(cols)
    for k in ("Uy", "Uz"):
        c[k] = cols[k] / 9 * 1e3  # +-1 V in mV, written without a unit
    for k in ("y", "z"):
        c[k] = cols[k] / 9
    p = _csv(tmp_path / "mv.csv", c)
    model = _ranged_model(1.0)
    w = " ".join(_warnings(p, model))
    assert "column Uy: no unit given" in w and "implausible for the model (range 1 V)" in w and "mV" in w, w
    assert not any("column Uy: no unit" in x for x in _warnings(p))  # up to 1 kV passes the fixed range


def test_npy_order_contradicted_by_the_models_ranges(tmp_path, ref):
    from piezo_uio.hysteresis.front_end import model_ranges

    cols, _ = ref
    model = _ranged_model(2.0)
    r = model_ranges(model)
    c = dict(cols)
    for k in ("Uy", "Uz"):
        c[k] = cols[k] / np.abs(cols[k]).max() * r["Uy"]  # the model's voltage range
    for k in ("y", "z"):
        c[k] = cols[k] / np.nanmax(np.abs(cols[k])) * r["y"]  # and its displacement range (~11 um)
    p = tmp_path / "s.npy"
    np.save(p, np.column_stack([c[k] for k in ("t", "y", "z", "Uy", "Uz")]))  # displacements first
    w = _warnings(p, model, expected_ts=None)
    assert any("read by position" in x and "model's displacement range" in x for x in w), w
    assert not any("read by position" in x for x in _warnings(p))  # under 20 V: the fixed rule cannot tell
    np.save(p, np.column_stack([c[k] for k in ("t", "Uy", "Uz", "y", "z")]))
    assert not any("read by position" in x for x in _warnings(p, model))
    # the paper model at half drive, swapped: 29 um in the "voltage" columns, 5 V in the displacements
    from piezo_uio.model.paper import paper_model

    half = {k: cols[k] / np.nanmax(np.abs(cols[k])) * (5.0 if k in ("Uy", "Uz") else 29.0)
            for k in ("Uy", "Uz", "y", "z")}
    half["t"] = cols["t"]
    np.save(p, np.column_stack([half[k] for k in ("t", "y", "z", "Uy", "Uz")]))
    for m in (paper_model(), None):  # the model's voltage range (+-10 V), as the fixed rule
        assert any("read by position" in x for x in _warnings(p, m)), m


@pytest.mark.parametrize("smooth", [False, True])
def test_estimate_warns_against_its_models_range(tmp_path, capsys, smooth):
    from piezo_uio.cli import main
    from piezo_uio.logs import LogChunk, write_log_csv
    from piezo_uio.model.loader import load_model
    from piezo_uio.runtime.plant import Plant

    model = load_model("paper")
    t = np.arange(2000) * model.sample_time
    U = np.c_[8 * np.sin(2 * np.pi * 20 * t), 3 * np.cos(2 * np.pi * 13 * t)]
    delta = Plant(model).simulate(U, np.zeros_like(U)) * 1e-3  # mm, the CSV says no unit
    p = tmp_path / "mm.csv"
    write_log_csv(p, LogChunk(t, U, delta, None, 0))
    args = ["estimate", "paper", str(p), "-o", str(tmp_path / "e.csv"), "-q"] + (["--smooth"] if smooth else [])
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "column y: no unit given" in err and "implausible for the model" in err and "m or mm" in err, err


# ------------------------------------------------------------------------------------------ bounded memory
_SIZES = (1_500_000, 4_000_000)  # samples: 60 and 160 MB of t, Uy, Uz, y, z as float64


def _big_cols(n):
    t = np.arange(n) * 5e-5
    return {"t": t, "Uy": 5 * np.sin(t), "Uz": 3 * np.cos(t), "y": 20 * np.sin(2 * t), "z": 20 * np.cos(3 * t)}


def _write_big(path, fmt, n):
    cols = _big_cols(n)
    if fmt == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.table(cols), path, row_group_size=n)  # one huge row group
        assert pq.ParquetFile(path).metadata.num_row_groups == 1
    elif fmt == "hdf5":
        import h5py

        with h5py.File(path, "w") as f:
            for c, v in cols.items():
                f.create_dataset(c, data=v, chunks=(1 << 16,))
    else:
        asammdf = _need("asammdf")
        mdf = asammdf.MDF(version="4.10")
        mdf.append([asammdf.Signal(cols[c], cols["t"], name=f"Model Root/Plant IO/{c}") for c in ("Uy", "Uz", "y", "z")])
        mdf.save(path, overwrite=True)
        mdf.close()


def _peak_growth_kb(path, lib):
    """(samples read, growth of the peak resident memory in kB) of a child process that reads ``path``,
    from before it is opened to its end."""
    import subprocess
    import sys

    code = (f"import {lib}\nfrom piezo_uio import logs\n"
            "def hwm():\n    return int([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1])\n"
            f"base = hwm()\nwith logs.open_log({str(path)!r}, chunk_size=65536) as r:\n"
            "    n = sum(len(c) for c in r.iter_chunks())\n"
            "print(n, hwm() - base)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    n, kb = (int(v) for v in res.stdout.split())
    return n, kb


@pytest.mark.slow  # ~40 s: six logs of millions of samples written and read in child processes
@pytest.mark.parametrize("fmt,ext,lib", [("parquet", "parquet", "pyarrow.parquet"), ("hdf5", "h5", "h5py"),
                                         ("mdf", "mf4", "asammdf")])
def test_long_logs_are_read_within_bounded_memory(tmp_path, fmt, ext, lib):
    """The peak memory of reading a log does not grow with its length: a child process reading a
    4 M-sample log (160 MB of samples) peaks within 32 MB of one reading a 1.5 M-sample log (blocks,
    Parquet pages of the one huge row group, HDF5 chunks, MDF fragments; reading whole columns would
    add 100 MB: 217 MB measured at 2 M / 8 M samples with the Parquet column chunks pre-buffered), and
    within 160 MB of where it started."""
    import os

    _need(lib)
    if not os.path.exists("/proc/self/status"):
        pytest.skip("needs /proc/self/status for the peak memory")
    grew = []
    for n in _SIZES:
        p = tmp_path / f"big{n}.{ext}"
        _write_big(p, fmt, n)
        got, kb = _peak_growth_kb(p, lib)
        assert got == n
        grew.append(kb)
        os.remove(p)
    # 32 MB: the libraries' buffers still filling (HDF5's ~47 MB reached at ~1.5 M samples, seen with plain
    # h5py slices; measured growths: Parquet 110 / 108 MB, HDF5 56 / 56 MB, MDF4 41 / 42 MB); whole columns:
    # 100 MB more
    assert grew[1] - grew[0] < 32_000, grew
    # 160 MB: the reader's modules, a few 65536-sample blocks (2.6 MB each) and the libraries' own
    # buffers (pyarrow ~100 MB for five column readers with their dictionary pages, measured)
    assert grew[1] < 160_000, grew


def test_hdf5_chunk_longer_than_a_block_is_decompressed_once(tmp_path, ref):
    """One compressed chunk per dataset holding the whole log: each chunk is read once (HDF5 would
    decompress a chunk that does not fit its cache once per block read from it), to the same numbers."""
    import h5py

    cols, reference = ref
    p = tmp_path / "one_chunk.h5"
    with h5py.File(p, "w") as f:
        for c in COLS:
            f.create_dataset(c, data=cols[c], chunks=(N,), compression="gzip")
    reads = []
    real = h5py.Dataset.__getitem__

    def counting(self, sel):
        reads.append(self.name)
        return real(self, sel)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(h5py.Dataset, "__getitem__", counting)
        with LogReader(p, chunk_size=100, _block_bytes=100) as r:  # 10 blocks of 100 samples
            assert sum(len(c) for c in r.iter_chunks()) == N
    assert sorted(reads) == sorted(f"/{c}" for c in COLS)  # one read per dataset, not one per block
    _same(p, reference, "hdf5")


def test_parquet_one_huge_row_group_is_read_page_by_page(tmp_path):
    """pyarrow's own allocations while a Parquet log of one 2 M-row group is read (sampled at every
    chunk) stay at pages and batches: under 40 MB, where holding the five column chunks takes 80 MB."""
    pa = _need("pyarrow")
    p = tmp_path / "one_group.parquet"
    _write_big(p, "parquet", 2_000_000)
    pool = pa.default_memory_pool()
    base, peak, n = pool.bytes_allocated(), 0, 0
    with logs.open_log(p, chunk_size=65536) as r:
        for c in r.iter_chunks():
            n += len(c)
            peak = max(peak, pool.bytes_allocated() - base)
    assert n == 2_000_000
    # 40 MB: per column a 1 MB read buffer, a decoded page, its dictionary page and a 65536-row batch
    # (~4 MB measured); the column chunks themselves are 16 MB each
    assert peak < 40_000_000, peak
