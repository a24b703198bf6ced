"""Versioned HDF5 grasp datasets (h5py), written append-only in SWMR mode.

Layout (format ``activegrasp.grasps`` version 4). Older versions are read in today's conventions:
version 3 has no arm columns (they read as "no arm": -1, NaN, ""); version 2 also has no ``fault`` columns (a grasp's reads "unstable" where ``unstable`` is set, else "");
version 1 also has Euler angles of the palm frame itself in ``config`` (recomputed from
``world_T_palm``) and no active-learning columns (they read as "no arm", -1 and NaN)::

    /            attrs: format, format_version, created_by, provenance (package version, git commit, dirty),
                 config (JSON of the collection request)
    /scenes/*    one row per scene: object, seed, poses, size vector, voxel grids, timings, and
                 grasp_start / grasp_count into /grasps
    /grasps/*    one row per grasp trial: 14-D object-frame configuration, world palm pose, all 16
                 joints, the outcome, the planner, timings, the active-learning fields and the robot's arm
    /commit      [n_scenes, n_grasps] committed so far

A scene is committed by appending its grasp rows, then its scene row, flushing, then advancing
``/commit`` and flushing again. Rows past ``/commit`` (from a process killed mid-scene) are ignored by
readers and dropped on resume. SWMR keeps the file readable after a kill at any moment; a file whose
writer died is recovered on the next open by copying its committed rows into a fresh file that then
replaces it (same data, nothing lost).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from activegrasp.errors import DatasetError

FORMAT_NAME = "activegrasp.grasps"
FORMAT_VERSION = 4
READABLE_VERSIONS = (1, 2, 3, 4)
GRID = (32, 32, 32)


@dataclass(frozen=True)
class Column:
    name: str
    dtype: str
    shape: tuple[int, ...] = ()
    compress: bool = False


SCENE_COLUMNS = (
    Column("scene_index", "i8"),
    Column("object", "S64"),
    Column("object_set", "S8"),
    Column("seed", "i8"),
    Column("placed_xy_yaw", "f8", (3,)),
    Column("world_T_object_true", "f8", (4, 4)),
    Column("world_T_object", "f8", (4, 4)),
    Column("world_T_camera", "f8", (4, 4)),
    Column("size", "f8", (3,)),
    Column("voxel_edge", "f8"),
    Column("voxel", "u1", GRID, compress=True),
    Column("full_voxel", "u1", GRID, compress=True),
    Column("n_object_points", "i8"),
    Column("settled", "u1"),
    Column("settle_time", "f8"),
    Column("perception_time", "f8"),
    Column("grasp_start", "i8"),
    Column("grasp_count", "i8"),
    Column("fault", "S16"),  # "worker_died": the scene's process died twice, the scene has no grasps
)
GRASP_COLUMNS = (
    Column("scene_row", "i8"),
    Column("scene_index", "i8"),
    Column("grasp_index", "i8"),
    Column("config", "f8", (14,)),
    Column("world_T_palm", "f8", (4, 4)),
    Column("palm_pos", "f8", (3,)),
    Column("palm_quat", "f8", (4,)),
    Column("joints", "f8", (16,)),
    Column("label", "i1"),
    Column("feasible", "u1"),
    Column("infeasible_reason", "S48"),
    Column("lift_height", "f8"),
    Column("n_contacts", "i4"),
    Column("contact_links", "i8"),
    Column("slip", "f8"),
    Column("max_penetration", "f8"),
    Column("sim_time", "f8"),
    Column("unstable", "u1"),
    Column("fault", "S16"),  # "", unstable, over_budget or worker_died (sim.trial.FAULTS): never a success
    Column("grasp_type", "S8"),
    Column("planner", "S16"),
    Column("face", "S8"),
    Column("plan_time", "f8"),
    Column("trial_time", "f8"),
    Column("physics_time", "f8"),
    # active learning (Algorithm 1); a heuristic grasp has arm "", round and query -1, NaN numbers
    Column("arm", "S16"),
    Column("round", "i8"),
    Column("query", "i8"),
    Column("reward", "f8"),
    Column("objective", "f8"),
    Column("log_p_success", "f8"),
    Column("log_prior", "f8"),
    Column("p_success", "f8"),
    Column("model_hash", "S16"),
    # the robot's arm (the robot world; the floating hand has none): whether the arm could execute the grasp (1, 0;
    # -1 no arm), its 7 joints at the preshape (NaN: no arm, or no way found), the arm links' contacts (comma-separated)
    Column("reachable", "i1"),
    Column("arm_joints", "f8", (7,)),
    Column("arm_contacts", "S96"),
)
ACTIVE_DEFAULTS = {"arm": "", "round": -1, "query": -1, "reward": float("nan"), "objective": float("nan"),
                   "log_p_success": float("nan"), "log_prior": float("nan"), "p_success": float("nan"), "model_hash": ""}
"""What the active-learning columns hold for a grasp that no active query made."""
ARM_DEFAULTS = {"reachable": -1, "arm_joints": np.full(7, np.nan), "arm_contacts": ""}
"""What the arm columns hold for a grasp of the floating hand (or one that never ran)."""
TIMING_COLUMNS = {"settle_time", "perception_time", "plan_time", "trial_time", "physics_time"}
"""Wall-clock columns: they differ between runs; everything else is reproducible from the seed."""


def _create(path: Path, config: dict) -> None:
    tmp = path.with_name(path.name + ".creating")
    with h5py.File(tmp, "w", libver="latest") as f:
        f.attrs["format"] = FORMAT_NAME
        f.attrs["format_version"] = FORMAT_VERSION
        from activegrasp import __version__
        from activegrasp.provenance import provenance

        f.attrs["created_by"] = f"activegrasp {__version__}"
        f.attrs["provenance"] = json.dumps(provenance(), sort_keys=True)  # the code that made the data (not compared on resume)
        f.attrs["config"] = json.dumps(config, sort_keys=True)
        for group, cols in (("scenes", SCENE_COLUMNS), ("grasps", GRASP_COLUMNS)):
            g = f.create_group(group)
            for c in cols:
                kw = {"compression": "gzip", "compression_opts": 4} if c.compress else {}
                chunk_rows = 1 if c.compress else 256
                g.create_dataset(c.name, shape=(0, *c.shape), maxshape=(None, *c.shape), dtype=c.dtype,
                                 chunks=(chunk_rows, *c.shape), **kw)
        f.create_dataset("commit", data=np.zeros(2, dtype="i8"))
    os.replace(tmp, path)


DAMAGE = (OSError, RuntimeError, KeyError, ValueError, TypeError, IndexError, AttributeError)
"""What h5py and numpy raise on a truncated, damaged or hand-edited file."""


def check_format(f: h5py.File, path: Path, versions: tuple[int, ...] = READABLE_VERSIONS) -> int:
    """The file's format version, if it is one of ``versions``; else a :class:`DatasetError`."""
    try:
        return _check_format(f, path, versions)
    except DatasetError:
        raise
    except DAMAGE as exc:
        raise DatasetError(f"{path} is damaged: its attributes cannot be read ({type(exc).__name__}: "
                           f"{str(exc).splitlines()[0] if str(exc) else ''})") from None


def _check_format(f: h5py.File, path: Path, versions: tuple[int, ...]) -> int:
    fmt = f.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode(errors="replace")
    if fmt != FORMAT_NAME:
        raise DatasetError(f"{path} is not an activegrasp grasp dataset (format {fmt!r}, expected {FORMAT_NAME!r})")
    raw = f.attrs.get("format_version", None)
    ver = int(raw) if isinstance(raw, (int, np.integer)) and not isinstance(raw, bool) else None
    if ver not in versions:
        shown = ver if ver is not None else repr(raw.tolist() if isinstance(raw, np.ndarray) else raw)
        raise DatasetError(f"{path} has format version {shown}; this activegrasp reads version "
                           f"{' and '.join(map(str, versions))} (an integer)")
    return ver


def check_structure(f: h5py.File, path: Path) -> None:
    """The groups, columns and commit counters a reader relies on, checked once at open: a damaged
    or hand-edited file is refused here, in one line naming it, before any row is read."""
    try:
        commit = np.asarray(f["commit"][:])
        if commit.shape != (2,) or commit.dtype.kind not in "iu":
            raise DatasetError(f"{path} is damaged: its commit counters are {commit.tolist()!r}, not two integers")
        for group, i in (("scenes", 0), ("grasps", 1)):
            g = f[group]
            lengths = {}
            for name, ds in g.items():
                if not isinstance(ds, h5py.Dataset) or not ds.shape:
                    raise DatasetError(f"{path} is damaged: {group}/{name} is not a column")
                lengths[name] = ds.shape[0]
            n = int(commit[i])
            if n < 0 or (lengths and n > min(lengths.values())):
                raise DatasetError(f"{path} is damaged: it says {n} {group} are committed but holds "
                                   f"{min(lengths.values()) if lengths else 0}")
    except DatasetError:
        raise
    except DAMAGE as exc:
        raise DatasetError(f"{path} is damaged or truncated ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None


def _config_attr(f: h5py.File, path: Path) -> dict:
    """The collection request stored in the root attribute ``config`` (a JSON object)."""
    try:
        config = json.loads(f.attrs.get("config", "{}"))
    except DAMAGE:
        raise DatasetError(f"{path} is damaged: its config attribute is not JSON; nothing was changed") from None
    if not isinstance(config, dict):
        raise DatasetError(f"{path} is damaged: its config attribute is not a JSON object; nothing was changed")
    return config


def _is_hdf5(path: Path) -> bool:
    try:
        return h5py.is_hdf5(str(path))
    except OSError:
        return False


HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def hdf5_end_address(path: Path) -> int | None:
    """The end-of-file address the HDF5 superblock records (None when it cannot be read). A file
    shorter than that was truncated: HDF5 itself would retry its reads for minutes (SWMR)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(96)
    except OSError:
        return None
    if not head.startswith(HDF5_SIGNATURE) or len(head) < 12:
        return None
    version = head[8]
    if version in (2, 3):
        size_o = head[9]
        at = 12 + 2 * size_o  # signature, version, sizes, flags; base and extension addresses
    elif version in (0, 1):
        size_o = head[13]
        at = 24 + (4 if version == 1 else 0) + 2 * size_o  # ... flags, [indexed K]; base, free-space addresses
    else:
        return None
    if size_o not in (2, 4, 8) or len(head) < at + size_o:
        return None
    return int.from_bytes(head[at:at + size_o], "little")


def _check_not_truncated(path: Path) -> None:
    end = hdf5_end_address(path)
    size = path.stat().st_size
    if end is not None and size < end:
        raise DatasetError(f"{path} is truncated: {size:,} bytes of the {end:,} its header records; nothing was read")


def open_for_reading(path: str | os.PathLike) -> h5py.File:
    """Open a dataset read-only (also while another process is writing it)."""
    p = Path(path)
    if not p.exists():
        raise DatasetError(f"{p} does not exist")
    if not _is_hdf5(p):
        raise DatasetError(f"{p} is not an HDF5 file, so not an activegrasp dataset")
    _check_not_truncated(p)
    # a plain read first: on damaged metadata SWMR mode retries its reads for minutes, a plain read
    # fails at once; SWMR only for a file a writer holds (live, or one whose writer died)
    try:
        f = h5py.File(p, "r")
    except OSError as exc:
        msg = str(exc)
        if not any(k in msg for k in ("already open for write", "lock", "consistency flags")):
            raise DatasetError(f"{p} is damaged or truncated and cannot be opened ({msg.splitlines()[0] if msg else 'OSError'})") from None
        try:
            f = h5py.File(p, "r", libver="latest", swmr=True)
        except OSError as exc2:
            raise DatasetError(f"{p} is damaged or truncated and cannot be opened ({str(exc2).splitlines()[0]})") from None
    try:
        check_format(f, p)
        check_structure(f, p)
    except BaseException:
        f.close()
        raise
    return f


def _recover(path: Path) -> None:
    """Rewrite a file whose writer died: committed rows copied to a fresh file that replaces it."""
    with h5py.File(path, "r", libver="latest", swmr=True) as src:
        check_format(src, path)
        n_s, n_g = (int(x) for x in src["commit"][:])
        tmp = path.with_name(path.name + ".recovering")
        with h5py.File(tmp, "w", libver="latest") as dst:
            for k, v in src.attrs.items():
                dst.attrs[k] = v
            for group, cols, n in (("scenes", SCENE_COLUMNS, n_s), ("grasps", GRASP_COLUMNS, n_g)):
                g = dst.create_group(group)
                for c in cols:
                    kw = {"compression": "gzip", "compression_opts": 4} if c.compress else {}
                    g.create_dataset(c.name, data=src[group][c.name][:n], maxshape=(None, *c.shape),
                                     chunks=(1 if c.compress else 256, *c.shape), **kw)
            dst.create_dataset("commit", data=np.array([n_s, n_g], dtype="i8"))
    os.replace(tmp, path)


class GraspStore:
    """Append-only writer. ``GraspStore.open(path, config)`` creates the file or reopens it for
    resuming when its stored configuration equals ``config``."""

    def __init__(self, f: h5py.File, path: Path) -> None:
        self._f = f
        self.path = path
        # the column datasets, looked up once (two h5py lookups per column and scene were a third of
        # the driver's time per scene in a parallel collection)
        self._cols = {g: {c.name: f[g][c.name] for c in cols} for g, cols in (("grasps", GRASP_COLUMNS), ("scenes", SCENE_COLUMNS))}

    @classmethod
    def open(cls, path: str | os.PathLike, config: dict) -> GraspStore:
        p = Path(path)
        config = json.loads(json.dumps(config, sort_keys=True))  # tuples -> lists, as stored
        if p.exists():
            if p.is_dir():
                raise DatasetError(f"--out {p} is a folder; give a file name ending in .h5")
            if not _is_hdf5(p):
                raise DatasetError(f"{p} exists and is not an HDF5 file; refusing to overwrite it")
            with open_for_reading(p) as f:
                version = check_format(f, p)
                stored = _config_attr(f, p)
            if version != FORMAT_VERSION:
                raise DatasetError(f"{p} has format version {version}: it can be read but not extended (this "
                                   f"activegrasp writes version {FORMAT_VERSION}); use another --out")
            if stored != config:
                diff = sorted(k for k in set(stored) | set(config) if stored.get(k) != config.get(k))
                raise DatasetError(
                    f"{p} was collected with a different request (differs in: {', '.join(diff)}); "
                    "use another --out to start a new dataset"
                )
        else:
            if not p.parent.exists():
                p.parent.mkdir(parents=True, exist_ok=True)
            _create(p, config)
        try:
            f = h5py.File(p, "a", libver="latest")
        except OSError as exc:
            msg = str(exc)
            if "already open for write" in msg or "consistency flags" in msg:
                _recover(p)
                f = h5py.File(p, "a", libver="latest")
            elif "lock" in msg:
                raise DatasetError(f"{p} is being written by another process") from None
            else:
                raise DatasetError(f"cannot open {p} for writing: {exc}") from None
        try:
            check_format(f, p, versions=(FORMAT_VERSION,))
        except DatasetError:
            f.close()
            raise
        store = cls(f, p)
        store._truncate_to_commit()
        f.swmr_mode = True
        return store

    @property
    def n_scenes(self) -> int:
        return int(self._f["commit"][0])

    @property
    def n_grasps(self) -> int:
        return int(self._f["commit"][1])

    def _truncate_to_commit(self) -> None:
        n_s, n_g = self.n_scenes, self.n_grasps
        for group, n in (("scenes", n_s), ("grasps", n_g)):
            for ds in self._f[group].values():
                if ds.shape[0] != n:
                    ds.resize(n, axis=0)

    def append_scene(self, scene: dict, grasps: list[dict]) -> None:
        """Commit one scene row and its grasp rows (dicts keyed by column name)."""
        self.append_scenes([scene], [grasps])

    def append_scenes(self, scenes: list[dict], grasps: list[list[dict]]) -> None:
        """Commit scene rows and each one's grasp rows in one commit (all of them or, killed, none): one
        resize and write per column, where a commit per scene costs two flushes (0.1-0.3 s)."""
        f = self._f
        n_s, n_g = self.n_scenes, self.n_grasps
        flat = [g for gs in grasps for g in gs]
        k = len(flat)
        if k:
            cols = self._cols["grasps"]
            for c in GRASP_COLUMNS:
                ds = cols[c.name]
                ds.resize(n_g + k, axis=0)
                ds[n_g:] = np.asarray([_enc(g[c.name], c) for g in flat], dtype=c.dtype).reshape(k, *c.shape)
        starts = n_g + np.cumsum([0] + [len(gs) for gs in grasps])[: len(grasps)]
        rows = [{**sc, "grasp_start": int(st), "grasp_count": len(gs)} for sc, st, gs in zip(scenes, starts, grasps, strict=True)]
        m = len(rows)
        cols = self._cols["scenes"]
        for c in SCENE_COLUMNS:
            ds = cols[c.name]
            ds.resize(n_s + m, axis=0)
            ds[n_s:] = np.asarray([_enc(r[c.name], c) for r in rows], dtype=c.dtype).reshape(m, *c.shape)
        f.flush()
        f["commit"][:] = (n_s + m, n_g + k)
        f.flush()

    def close(self) -> None:
        if self._f.id.valid:
            self._f.close()

    def __enter__(self) -> GraspStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _enc(value, col: Column):
    if col.dtype.startswith("S"):
        return str(value).encode()[: int(col.dtype[1:])]
    return value


def read_table(f: h5py.File, group: str, skip: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """All committed rows of ``scenes`` or ``grasps`` as arrays (strings decoded), in the current
    format's conventions whatever the file's version, but for the columns named in ``skip``; a damaged
    file is a :class:`DatasetError`."""
    try:
        return _read_table(f, group, skip)
    except DAMAGE as exc:
        raise DatasetError(f"{f.filename} is damaged: reading its {group} failed ({type(exc).__name__}: "
                           f"{str(exc).splitlines()[0] if str(exc) else ''})") from None


def _read_table(f: h5py.File, group: str, skip: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    n = int(f["commit"][0 if group == "scenes" else 1])
    out = {}
    for name, ds in f[group].items():
        if name in skip:
            continue
        a = ds[:n]
        if a.dtype.kind == "S":
            a = a.astype(str)
        out[name] = a
    version = int(f.attrs["format_version"])
    if version < 4 and group == "grasps":
        for k, v in ARM_DEFAULTS.items():
            out[k] = np.full((n, *np.shape(v)), v)
    if version < 3:
        out["fault"] = np.where(out["unstable"].astype(bool), "unstable", "") if group == "grasps" else np.full(n, "")
    if group == "grasps" and version == 1:
        if n:
            out["config"] = _configs_from_poses(f, out)
        for k, v in ACTIVE_DEFAULTS.items():
            out[k] = np.full(n, v)
    return out


def _configs_from_poses(f: h5py.File, grasps: dict[str, np.ndarray]) -> np.ndarray:
    """(N, 14) configurations of version-1 grasp rows, recomputed in today's angle convention from
    the stored palm pose, the perceived object frame of their scene and the joints."""
    from activegrasp.geometry.grasp import config_from_pose
    from activegrasp.geometry.transforms import invert_transform

    world_T_object = f["scenes"]["world_T_object"][: int(f["commit"][0])]
    return np.stack([config_from_pose(invert_transform(world_T_object[s]) @ T, j)
                     for s, T, j in zip(grasps["scene_row"], grasps["world_T_palm"], grasps["joints"], strict=True)])


def dataset_info(path: str | os.PathLike) -> dict:
    """Summary of a dataset: counts overall and per object."""
    with open_for_reading(path) as f:
        scenes = read_table(f, "scenes")
        grasps = read_table(f, "grasps")
        config = _config_attr(f, Path(path))
        version = check_format(f, Path(path))
    obj_of_grasp = scenes["object"][grasps["scene_row"]] if len(grasps["scene_row"]) else np.array([], dtype=str)
    objects = {}
    for name in dict.fromkeys(scenes["object"].tolist()):
        sel = obj_of_grasp == name
        objects[name] = {
            "n_scenes": int((scenes["object"] == name).sum()),
            "n_grasps": int(sel.sum()),
            "n_success": int(grasps["label"][sel].sum()),
            "n_infeasible": int((grasps["feasible"][sel] == 0).sum()),
        }
    n = len(grasps["label"])
    feas = grasps["feasible"].astype(bool)
    expected = None
    if config.get("objects_resolved") and config.get("scenes_per_object"):
        expected = len(config["objects_resolved"]) * int(config["scenes_per_object"])
    return {
        "path": str(path),
        "format": FORMAT_NAME,
        "format_version": version,
        "n_scenes": int(len(scenes["object"])),
        "n_scenes_planned": expected,
        "complete": expected is not None and len(scenes["object"]) >= expected,
        "n_grasps": int(n),
        "n_success": int(grasps["label"].sum()),
        "n_infeasible": int((~feas).sum()),
        "success_rate": float(grasps["label"].mean()) if n else 0.0,
        "success_rate_feasible": float(grasps["label"][feas].mean()) if feas.any() else 0.0,
        "n_side": int((grasps["grasp_type"] == "side").sum()),
        "n_overhead": int((grasps["grasp_type"] == "overhead").sum()),
        "planners": sorted(set(grasps["planner"].tolist())),
        "faults": {k: int((grasps["fault"] == k).sum()) for k in sorted(set(grasps["fault"].tolist()) - {""})},
        "n_scene_faults": int((scenes["fault"] != "").sum()),
        "seed": config.get("seed"),
        "objects": objects,
    }
