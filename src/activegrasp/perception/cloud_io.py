"""Point clouds from files: ``.npy`` (N, 3), ``.ply`` and ``.pcd`` (ASCII or binary), in metres.

The PCD reader is a few lines of our own (fields x, y, z of type F, ASCII or uncompressed binary data)
rather than a dependency on Open3D or PCL for one file format.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from activegrasp.errors import PerceptionError
from activegrasp.geometry.transforms import pose_to_transform, transform_points

CLOUD_EXTS = (".npy", ".ply", ".pcd")


def _read_pcd(path: Path) -> np.ndarray:
    raw = path.read_bytes()
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        end = raw.find(b"\n", pos)
        if end < 0:
            raise PerceptionError(f"{path}: PCD header has no DATA line")
        line = raw[pos:end].decode("ascii", errors="replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key.upper()] = vals
        if key.upper() == "DATA":
            break
    fields = header.get("FIELDS", [])
    if not {"x", "y", "z"} <= set(fields):
        raise PerceptionError(f"{path}: PCD needs fields x y z, has {fields}")
    sizes = [int(s) for s in header.get("SIZE", [])]
    types = header.get("TYPE", [])
    counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
    n = int(header.get("POINTS", header.get("WIDTH", ["0"]))[0])
    mode = header["DATA"][0].lower()
    if mode == "ascii":
        arr = np.loadtxt(raw[pos:].decode("ascii").splitlines(), ndmin=2)
        cols = np.cumsum([0, *counts])
        return np.column_stack([arr[:, cols[fields.index(a)]] for a in "xyz"])
    if mode == "binary":
        kinds = {"F": "f", "I": "i", "U": "u"}
        dtype = np.dtype([(f, f"<{kinds[t]}{s}", (c,)) if c > 1 else (f, f"<{kinds[t]}{s}") for f, s, t, c in zip(fields, sizes, types, counts, strict=False)])
        data = np.frombuffer(raw[pos : pos + n * dtype.itemsize], dtype=dtype, count=n)
        return np.column_stack([data[a].astype(np.float64) for a in "xyz"])
    raise PerceptionError(f"{path}: PCD data '{mode}' is not supported (use ascii or binary)")


def load_cloud(path: str | Path) -> np.ndarray:
    """(N, 3) float64 points [m] from a file."""
    p = Path(path)
    if not p.is_file():
        raise PerceptionError(f"cloud file {p} does not exist")
    ext = p.suffix.lower()
    try:
        if ext == ".npy":
            pts = np.load(p, allow_pickle=False)
        elif ext == ".ply":
            import trimesh

            obj = trimesh.load(str(p), process=False)
            pts = np.asarray(obj.vertices)
        elif ext == ".pcd":
            pts = _read_pcd(p)
        else:
            raise PerceptionError(f"cloud file {p}: unknown type {ext!r}; accepted: {', '.join(CLOUD_EXTS)}")
    except PerceptionError:
        raise
    except Exception as exc:
        raise PerceptionError(f"cannot read cloud {p}: {type(exc).__name__}: {exc}".splitlines()[0]) from None
    pts = np.asarray(pts)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.dtype.kind not in "iuf":
        raise PerceptionError(f"a point cloud is an (N, 3) array of real numbers, got shape {pts.shape} of "
                              f"{pts.dtype} in {p}")
    pts = pts.astype(np.float64)
    finite = np.isfinite(pts).all(axis=1)
    if not finite.any():
        raise PerceptionError(f"cloud {p} holds no finite point")
    return pts[finite]  # sensors mark missing returns with NaN: dropped


def parse_camera_pose(text: str) -> np.ndarray:
    """``"x,y,z,qw,qx,qy,qz"`` (world_T_camera, quaternion w first) or a file with a 4x4 matrix -> (4, 4)."""
    p = Path(text)
    if p.suffix in (".npy", ".txt") and p.is_file():
        try:
            T = np.load(p, allow_pickle=False) if p.suffix == ".npy" else np.loadtxt(p, ndmin=2)
        except (ValueError, OSError, EOFError) as exc:  # words, a pickle, a damaged file
            raise PerceptionError(f"--camera-pose file {p} is not a 4x4 matrix of numbers "
                                  f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
        if np.shape(T) != (4, 4) or np.asarray(T).dtype.kind not in "iuf":
            raise PerceptionError(f"--camera-pose file {p} must hold a 4x4 matrix of real numbers, has shape {np.shape(T)}")
        T = np.asarray(T, dtype=float)
        R = T[:3, :3]
        if not np.isfinite(T).all() or not np.allclose(R @ R.T, np.eye(3), atol=1e-3) or not np.allclose(T[3], [0, 0, 0, 1]):
            raise PerceptionError(f"--camera-pose file {p} is not a rigid transform (rotation block orthonormal, last row 0 0 0 1)")
        return T
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != 7 or not np.all(np.isfinite(vals)) or np.linalg.norm(vals[3:]) < 1e-9:
        raise PerceptionError("--camera-pose must be x,y,z,qw,qx,qy,qz (metres, unit quaternion) or a .npy/.txt 4x4 file")
    q = np.asarray(vals[3:]) / np.linalg.norm(vals[3:])
    return pose_to_transform(np.asarray(vals[:3]), q)


def cloud_to_world(points: np.ndarray, world_T_camera: np.ndarray | None) -> np.ndarray:
    return points if world_T_camera is None else transform_points(world_T_camera, points)
