"""The lab formats beyond test_lab_formats.py: ControlDesk and Simulink recordings saved as MATLAB v7.3
(HDF5 with object references, written here with h5py in MATLAB's layout), MDF3 written by asammdf, the
plausibility and order warnings against the model's own ranges, and bounded memory for a Parquet file of
one huge row group and for HDF5 / MDF chunks."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_uio import logs
from piezo_uio.logs.reader import LogReader
from test_lab_formats import COLS, _csv, _data, _need, _raises, _same  # noqa: F401  (helpers shared)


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
        big = arr.size > 100
        ds = parent.create_dataset(name, data=arr.T, chunks=True if big else None,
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
    """A long v7.3 recording is sliced block by block: each dataset is read in slices of the block size,
    never whole (h5py's reads counted)."""
    import h5py

    n = 50_000
    cols = _data(n, seed=2)
    p = _save73(tmp_path / "long.mat", {"rec": _controldesk73(cols)})
    sizes = []
    real = h5py.Dataset.__getitem__

    def counting(self, sel):
        out = real(self, sel)
        if getattr(out, "size", 1) > 64:
            sizes.append(out.size)
        return out

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(h5py.Dataset, "__getitem__", counting)
        with LogReader(p, chunk_size=4096, _block_bytes=4096) as r:  # blocks of 4096 samples
            got = sum(len(c) for c in r.iter_chunks())
    assert got == n
    assert sizes and max(sizes) <= 4096  # every read is one block of one signal, never a whole dataset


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
