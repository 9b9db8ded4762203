"""Where a sweep's results go: a directory of Parquet parts, one per committed chunk.

Layout of a store ``PATH/``::

    sweep.json                 the sweep's definition (space, task, options, layout, fingerprint)
    static.npz                 data over the task's data dims (the preload task's grasps)
    parts/<chunk key>.parquet  one file per committed chunk: one row per cell

A chunk is committed by writing ``parts/.tmp-<random>.parquet``, flushing it to disk and renaming
it to its final name (``os.replace``, atomic on POSIX): a reader, or a resumed run, sees a whole
part or none, never half of one. A killed driver leaves at most a ``.tmp-`` file, which is
ignored (and removed when the sweep is resumed). Only the driver writes (workers return their
arrays), so a store needs no locking and no file system shared with the workers; run one driver
per store at a time.

Why Parquet rather than Zarr: measured on this machine (benchmarks/bench_sweep.py), writing the
synthesis variables of one chunk cost ~1 ms as one Parquet file and ~20 ms as region writes into
a Zarr group (one small file per variable and chunk, plus zarr's per-call overhead), and reading
a sweep back was likewise an order of magnitude faster; a Parquet part is also one file, so one
rename commits it. The labelled form is built on load: :func:`load` returns an xarray Dataset
(dims = the swept axes), from which ``ds.to_zarr`` / ``ds.to_netcdf`` / ``ds.to_dataframe``
give any other form.
"""

from __future__ import annotations

import json
import os
import uuid

import numpy as np

from ._space import FORMAT, Space, canonical, digest
from ._tasks import Var

__all__ = ["ParquetStore", "MemoryStore", "open_store", "load", "assemble"]

DEFINITION = "sweep.json"
PARTS = "parts"
STATIC = "static.npz"


def _atomic_write_bytes(path, data: bytes):
    tmp = os.path.join(os.path.dirname(path), f".tmp-{uuid.uuid4().hex}")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def definition(space: Space, task, layout, variables: dict) -> dict:
    """The JSON description of a sweep; its ``fingerprint`` identifies it for resuming."""
    d = {
        "format": FORMAT,
        "task": task.kind,
        "options": canonical(task.options()),
        "defaults": canonical(task.defaults),
        "data": task.data_digest(),
        "data_dims": task.data_dims(),
        "space": space.to_dict(),
        "dims": list(layout.dims),
        "shape": list(layout.shape),
        "extents": list(layout.extents),
        "variables": {n: {"extra": [list(e) for e in v.extra], "kind": v.kind, "units": v.units,
                          "doc": v.doc} for n, v in variables.items()},
    }
    d["fingerprint"] = digest({k: d[k] for k in d})
    return d


def _vars(defn) -> dict:
    return {n: Var(tuple((e[0], int(e[1])) for e in v["extra"]), v["kind"], v["units"], v["doc"])
            for n, v in defn["variables"].items()}


# ----------------------------------------------------------------------------- assembling
def assemble(defn: dict, fill_blocks, static: dict | None = None, widths=None):
    """The xarray Dataset of a sweep: ``fill_blocks(arrays, done)`` writes every committed
    result into the full-grid numpy arrays (pre-filled with each variable's fill value);
    ``widths`` gives the longest string of each string variable."""
    import xarray as xr

    dims, shape = tuple(defn["dims"]), tuple(defn["shape"])
    space = Space.from_dict(defn["space"])
    variables = _vars(defn)
    arrays = {}
    for name, v in variables.items():
        extra = tuple(s for _, s in v.extra)
        dt = {"f8": np.float64, "i8": np.int64, "bool": bool,
              "str": f"<U{max(1, (widths or {}).get(name, 1))}"}[v.kind]
        arrays[name] = np.full(shape + extra, v.fill, dtype=dt)
    done = np.zeros(shape, bool)
    fill_blocks(arrays, done)
    coords = {d: np.arange(n) for d, n in defn["data_dims"].items()}
    coords.update(space.coords())
    data = {}
    for name, v in variables.items():
        a = arrays[name]
        attrs = {k: x for k, x in (("units", v.units), ("description", v.doc)) if x}
        data[name] = (dims + tuple(e for e, _ in v.extra), a, attrs)
    data["done"] = (dims, done, {"description": "the cell's chunk is committed"})
    for name, (vdims, a) in (static or {}).items():
        data[name] = (tuple(vdims), np.asarray(a))
    ds = xr.Dataset({n: xr.Variable(*t) for n, t in data.items()}, coords=coords)
    # the problem, as data: W's vertices (padded with NaN over a wrenches axis), shapes as JSON
    W = space.axes.get("wrenches") or ([space.fixed["wrenches"]] if "wrenches" in space.fixed
                                       else [])
    if W and all("vertices" in w for w in W):
        m = max(len(w["vertices"]) for w in W)
        r = len(W[0]["vertices"][0])
        V = np.full((len(W), m, r), np.nan)
        for i, w in enumerate(W):
            V[i, :len(w["vertices"])] = w["vertices"]
        vd = ("wrench_vertex", "wrench_coord")
        ds["wrench_vertices"] = (("wrenches",) + vd, V) if "wrenches" in space.axes else (vd, V[0])
        ds["wrench_vertices"].attrs.update(
            units="N, N m", description="vertices of W before load_scale: planar (f_x, f_y, "
            "tau), spatial (f, tau); torques about the object origin")
    for name in space.axes:
        if space.indexed(name) and name != "wrenches":  # shapes, vector fields: JSON values
            ds.coords[f"{name}_value"] = (name, [json.dumps(x) for x in space.axes[name]])
    for name, label in space.labels.items():
        if label.startswith("shape."):
            ds[name].attrs.update(units="m" if name not in ("exponent",) else "",
                                  description=f"shape field {label[6:]}")
    if "mu" in ds.coords:
        ds["mu"].attrs["description"] = "friction coefficient of every contact"
    if "load_scale" in ds.coords:
        ds["load_scale"].attrs["description"] = "W multiplied by this"
    fixed = {k: v for k, v in space.fixed.items() if k != "wrenches"}
    ds.attrs.update(
        task=defn["task"], options=json.dumps(defn["options"]),
        fixed=json.dumps({**{k: v for k, v in defn["defaults"].items() if k not in space.axes},
                          **fixed}),
        fingerprint=defn["fingerprint"], format=defn["format"],
        units="lengths m, forces N, torques N m (about the object origin)",
        cells=int(np.prod(shape, dtype=np.int64)), cells_done=int(done.sum()),
    )
    return ds


# ----------------------------------------------------------------------------- stores
class MemoryStore:
    """No files: the results of this run only (``store=None``)."""

    path = None

    def __init__(self, defn, static=None):
        self.defn, self.static = defn, static or {}
        self.blocks = []

    def done(self) -> set:
        return set()

    def commit(self, key, block, arrays, cell_keys=None):
        self.blocks.append((block, arrays))

    def dataset(self):
        def fill(arrays, done):
            for block, res in self.blocks:
                sl = tuple(slice(a, b) for a, b in block)
                for name, a in res.items():
                    arrays[name][sl] = a
                done[sl] = True

        widths = {}
        for _, res in self.blocks:
            for name, a in res.items():
                if np.asarray(a).dtype.kind == "U":
                    widths[name] = max(widths.get(name, 1), np.asarray(a).dtype.itemsize // 4)
        return assemble(self.defn, fill, self.static, widths)


class ParquetStore:
    """A directory of Parquet parts (see the module docstring)."""

    def __init__(self, path, defn, static=None):
        self.path = os.fspath(path)
        self.defn = defn
        self.static = static or {}

    @classmethod
    def create(cls, path, defn, static=None):
        path = os.fspath(path)
        os.makedirs(os.path.join(path, PARTS), exist_ok=True)
        if static:
            import io

            buf = io.BytesIO()
            np.savez(buf, **{f"{n}|{','.join(d)}": np.asarray(a) for n, (d, a) in
                             static.items()})
            _atomic_write_bytes(os.path.join(path, STATIC), buf.getvalue())
        # the definition last: a directory with it is a complete, resumable store
        _atomic_write_bytes(os.path.join(path, DEFINITION),
                            json.dumps(defn, indent=1, allow_nan=True).encode())
        return cls(path, defn, static)

    @classmethod
    def open(cls, path):
        path = os.fspath(path)
        f = os.path.join(path, DEFINITION)
        if not os.path.exists(f):
            raise ValueError(f"store: {path!r} is not a robustgrasp sweep store (no {DEFINITION})")
        with open(f) as fh:
            defn = json.load(fh)
        static = {}
        sf = os.path.join(path, STATIC)
        if os.path.exists(sf):
            with np.load(sf) as z:
                for k in z.files:
                    n, d = k.split("|")
                    static[n] = (tuple(d.split(",")), z[k])
        return cls(path, defn, static)

    def _parts(self):
        d = os.path.join(self.path, PARTS)
        return sorted(f for f in os.listdir(d) if f.endswith(".parquet") and
                      not f.startswith((".", "_")))

    def done(self) -> set:
        return {f[:-len(".parquet")] for f in self._parts()}

    def commit(self, key, block, arrays, cell_keys=None):
        import pyarrow as pa
        import pyarrow.parquet as pq

        dims = self.defn["dims"]
        ext = [b - a for a, b in block]
        n = int(np.prod(ext))
        idx = np.indices(ext).reshape(len(dims), -1) + np.array([a for a, _ in block])[:, None]
        cols = {f"_i_{d}": pa.array(idx[j].astype(np.int32)) for j, d in enumerate(dims)}
        if cell_keys is not None:
            cols["_key"] = pa.array(np.broadcast_to(np.asarray(cell_keys, dtype=object),
                                                    (n // len(cell_keys), len(cell_keys)))
                                    .ravel().tolist())
        for name, a in arrays.items():
            a = np.asarray(a)
            flat = a.reshape((n, -1))
            if flat.shape[1] == 1 and a.ndim == len(dims):
                cols[name] = pa.array(flat[:, 0].tolist() if a.dtype.kind in "US" else flat[:, 0])
            else:
                cols[name] = pa.FixedSizeListArray.from_arrays(pa.array(flat.ravel()),
                                                               flat.shape[1])
        table = pa.table(cols)
        final = os.path.join(self.path, PARTS, f"{key}.parquet")
        tmp = os.path.join(self.path, PARTS, f".tmp-{uuid.uuid4().hex}.parquet")
        with open(tmp, "wb") as fh:
            pq.write_table(table, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, final)

    def table(self):
        """Every committed row as one pyarrow Table (index columns ``_i_<dim>``)."""
        import pyarrow.dataset as pads

        files = [os.path.join(self.path, PARTS, f) for f in self._parts()]
        if not files:
            return None
        return pads.dataset(files, format="parquet").to_table()

    def dataset(self):
        dims = self.defn["dims"]
        variables = _vars(self.defn)

        import pyarrow.compute as pc

        t = self.table()
        widths = {} if t is None else {
            n: int(pc.max(pc.utf8_length(t.column(n))).as_py() or 1)
            for n, v in variables.items() if v.kind == "str" and len(t)}

        def fill(arrays, done):
            if t is None:
                return
            idx = tuple(t.column(f"_i_{d}").to_numpy() for d in dims)
            done[idx] = True
            for name, v in variables.items():
                col = t.column(name).combine_chunks()
                if v.extra:
                    vals = col.flatten().to_numpy(zero_copy_only=False).reshape(
                        (len(t),) + tuple(s for _, s in v.extra))
                else:
                    vals = col.to_numpy(zero_copy_only=False)
                arrays[name][idx] = vals

        return assemble(self.defn, fill, self.static, widths)


def open_store(path, defn, static, resume: bool):
    """The store at ``path`` for this sweep: created, or (``resume=True``) reopened after
    checking that it holds the same sweep."""
    path = os.fspath(path)
    exists = os.path.exists(os.path.join(path, DEFINITION))
    if exists and not resume:
        raise ValueError(f"store: {path!r} already holds a sweep; resume it (resume=True, "
                         "robustgrasp sweep --resume: done chunks are skipped) or choose "
                         "another path")
    if not exists:
        if os.path.isdir(path) and os.listdir(path):
            raise ValueError(f"store: {path!r} is a non-empty directory that is not a sweep store")
        return ParquetStore.create(path, defn, static)
    st = ParquetStore.open(path)
    if st.defn.get("fingerprint") != defn["fingerprint"]:
        diff = [k for k in defn if k != "fingerprint" and st.defn.get(k) != defn[k]]
        raise ValueError(f"store: {path!r} holds a different sweep (it differs in "
                         f"{', '.join(diff) or 'its format'}); resume it with the same space, "
                         f"task and chunk, or choose another path")
    parts = os.path.join(path, PARTS)
    for f in os.listdir(parts):  # half-written parts of a killed run (one driver per store)
        if f.startswith(".tmp-"):
            os.unlink(os.path.join(parts, f))
    return st


def load(path):
    """The xarray Dataset of the sweep stored at ``path`` (committed cells; ``done`` marks
    them). It can be read while the sweep runs.

    Examples:
        A sweep streamed into a store on disk and read back (also possible while it runs):

        >>> import tempfile, os
        >>> ell = shapes.Ellipse(0.05, 0.025)
        >>> batch = jax.vmap(ell.contacts)(jax.random.uniform(jax.random.PRNGKey(0), (4, 3)))
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.01], [1.0, 1.0, 0.01])
        >>> space = rg.sweep.Space(wrenches=W, mu=[0.5, 1.0, 2.0], load_scale=[1.0, 2.0])
        >>> path = os.path.join(tempfile.mkdtemp(), "sweep")
        >>> ds = rg.sweep.run(space, rg.sweep.Preload(batch), store=path)
        >>> again = rg.sweep.load(path)
        >>> bool(again.done.all()), bool((again.required_preload == ds.required_preload).all())
        (True, True)
    """
    return ParquetStore.open(path).dataset()
