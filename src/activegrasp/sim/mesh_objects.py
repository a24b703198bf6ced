"""Objects from a folder of meshes (``--objects-dir DIR``), e.g. the YCB google_16k layout.

Each sub-folder holding a mesh (``.obj``/``.stl``/``.ply``) is one object named after the folder, and
each mesh file directly in DIR is one object named after the file. Per object:

* **surface**: the manifest's ``mesh``, else ``nontextured.obj`` when there are several meshes, else the
  only mesh (files named like collision or V-HACD pieces are not surfaces);
* **collision**: convex pieces from the manifest's ``collision_dir``, else ``collision_parts/*.obj``,
  else a CoACD convex decomposition of the (simplified) surface, cached on disk;
* **mass**: the manifest's ``mass_kg``, else the first URDF ``<mass value=...>`` beside it, else
  ``density`` times the volume;
* **pose**: the mesh's own orientation when it rests stably on its lowest face (YCB scans are z-up),
  else its most probable stable pose. Meshes are in metres.

The manifest is ``DIR/objects.json``: ``{"objects": {name: {"mesh", "mass_kg", "collision_dir",
"collision_parts", "friction"}}}``; every key is optional.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, Delaunay

from activegrasp.errors import MeshError
from activegrasp.sim.objects import ObjectSpec, Part

MESH_EXTS = (".obj", ".stl", ".ply")
_NOT_SURFACE = re.compile(r"(vhacd|collision|convex_\d+|_col_\d+)", re.IGNORECASE)
COACD_PARAMS = {"threshold": 0.08, "max_convex_hull": 16, "preprocess_resolution": 30, "resolution": 1000, "seed": 0}
SIMPLIFY_FACES = 2000
DEFAULT_DENSITY = 400.0  # [kg/m^3] a typical household object, packaging included


def default_cache_dir() -> Path:
    return Path(os.environ.get("ACTIVEGRASP_CACHE", Path.home() / ".cache" / "activegrasp"))


def _load_mesh(path: Path, min_extent: float = 0.005) -> trimesh.Trimesh:
    try:
        m = trimesh.load(str(path), force="mesh", process=True)
    except Exception as exc:
        raise MeshError(f"cannot read mesh {path}: {type(exc).__name__}: {exc}".splitlines()[0]) from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0 or len(m.vertices) < 4:
        raise MeshError(f"mesh {path} has no triangles")
    if not np.all(np.isfinite(m.vertices)):
        raise MeshError(f"mesh {path} has non-finite vertices")
    ext = float(np.max(m.extents))
    if ext > 2.0:
        raise MeshError(f"mesh {path} is {ext:.1f} units across; meshes must be in metres (is it in millimetres?)")
    if ext < min_extent:
        raise MeshError(f"mesh {path} is only {ext * 1000:.1f} mm across; meshes must be in metres")
    return m


def _manifest(root: Path) -> dict:
    f = root / "objects.json"
    if not f.exists():
        return {}
    try:
        data = json.loads(f.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MeshError(f"cannot read manifest {f}: {str(exc).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise MeshError(f"manifest {f} must be a JSON object with an \"objects\" mapping, got {type(data).__name__}")
    if "objects" not in data:
        if any(isinstance(v, dict) for v in data.values()):
            raise MeshError(f"manifest {f} maps names at its top level; put them under \"objects\": {{name: {{...}}}}")
        return {}
    objs = data["objects"]
    if not isinstance(objs, dict):
        raise MeshError(f"manifest {f}: \"objects\" must map names to entries, got {type(objs).__name__}")
    for name, entry in objs.items():
        _check_entry(f, name, entry)
    return objs


def _check_entry(f: Path, name: str, entry) -> None:
    """One manifest entry: a mapping whose known keys have their types (unknown keys are notes)."""
    if not isinstance(entry, dict):
        raise MeshError(f"manifest {f}: the entry of {name!r} must be a mapping, got {type(entry).__name__}")
    for key, lo, hi in (("mass_kg", 1e-4, 1000.0), ("friction", 1e-3, 5.0)):
        if key in entry:
            v = entry[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
                raise MeshError(f"manifest {f}: {name}.{key} is {v!r}; expected a number from {lo:g} to {hi:g}")
    for key in ("mesh", "collision_dir"):
        if key in entry and not isinstance(entry[key], str):
            raise MeshError(f"manifest {f}: {name}.{key} must be a file name (a string), got {entry[key]!r}")
    if "collision_parts" in entry and not (isinstance(entry["collision_parts"], list)
                                           and all(isinstance(x, str) for x in entry["collision_parts"])):
        raise MeshError(f"manifest {f}: {name}.collision_parts must be a list of file names")


def _urdf_mass(folder: Path) -> float | None:
    for urdf in sorted(folder.glob("*.urdf")):
        m = re.search(r"<mass\s+value\s*=\s*\"([^\"]*)\"", urdf.read_text(errors="ignore"))
        if m:
            try:
                mass = float(m.group(1))
            except ValueError:
                mass = float("nan")
            if not 1e-4 <= mass <= 1000.0:  # the range of the manifest's mass_kg
                raise MeshError(f"{urdf}: <mass value={m.group(1)!r}> is not a mass from 0.0001 to 1000 kg")
            return mass
    return None


def _surface_file(folder: Path, entry: dict) -> Path | None:
    if entry.get("mesh"):
        p = folder / entry["mesh"]
        if not p.exists():
            raise MeshError(f"manifest names mesh {p}, which does not exist")
        return p
    meshes = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in MESH_EXTS)
    if not meshes:
        return None
    if len(meshes) > 1:
        for p in meshes:
            if p.name == "nontextured.obj":
                return p
        surfaces = [p for p in meshes if not _NOT_SURFACE.search(p.stem)]
        meshes = surfaces or meshes
        order = {".obj": 0, ".ply": 1, ".stl": 2}
        meshes.sort(key=lambda p: (order[p.suffix.lower()], p.name))
    return meshes[0]


def _coacd_parts(mesh: trimesh.Trimesh, cache_dir: Path) -> list[trimesh.Trimesh]:
    """Convex decomposition with CoACD of the mesh simplified to ~2000 faces, cached by content."""
    key = hashlib.sha256()
    key.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    key.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    key.update(json.dumps(COACD_PARAMS, sort_keys=True).encode())
    key.update(str(SIMPLIFY_FACES).encode())
    cache = cache_dir / "coacd" / f"{key.hexdigest()[:32]}.npz"
    if cache.exists():
        with np.load(cache) as z:
            n = int(z["n"])
            return [trimesh.Trimesh(z[f"v{i}"], z[f"f{i}"], process=False) for i in range(n)]
    import coacd

    coacd.set_log_level("error")
    work = mesh
    if len(mesh.faces) > SIMPLIFY_FACES:
        import fast_simplification

        v, f = fast_simplification.simplify(
            np.asarray(mesh.vertices, dtype=np.float32), np.asarray(mesh.faces, dtype=np.int32),
            target_reduction=1.0 - SIMPLIFY_FACES / len(mesh.faces),
        )
        work = trimesh.Trimesh(v, f, process=True)
    result = coacd.run_coacd(coacd.Mesh(np.asarray(work.vertices), np.asarray(work.faces)), **COACD_PARAMS)
    parts = [trimesh.Trimesh(np.asarray(v), np.asarray(f), process=False) for v, f in result]
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp = cache.with_suffix(".tmp.npz")
    arrays = {"n": np.array(len(parts))}
    for i, p in enumerate(parts):
        arrays[f"v{i}"], arrays[f"f{i}"] = np.asarray(p.vertices), np.asarray(p.faces)
    np.savez(tmp, **arrays)
    os.replace(tmp, cache)
    return parts


def _upright_transform(surface: trimesh.Trimesh) -> np.ndarray:
    """(4, 4) transform that puts the mesh in a stable resting pose (its own when it is stable)."""
    com = surface.center_mass if surface.is_watertight and surface.volume > 0 else surface.centroid
    v = np.asarray(surface.vertices)
    zmin = v[:, 2].min()
    base = v[v[:, 2] < zmin + 0.002][:, :2]
    stable = False
    if len(base) >= 3:
        try:
            hull = ConvexHull(base)
            stable = bool(Delaunay(base[hull.vertices]).find_simplex(com[:2]) >= 0)
        except Exception:  # degenerate support (a point or a line): not stable
            stable = False
    if stable:
        return np.eye(4)
    transforms, probs = trimesh.poses.compute_stable_poses(surface, n_samples=1)
    return transforms[int(np.argmax(probs))] if len(transforms) else np.eye(4)


def load_mesh_object(folder: Path, name: str, surface_file: Path, entry: dict, cache_dir: Path,
                     density: float = DEFAULT_DENSITY) -> ObjectSpec:
    surface = _load_mesh(surface_file)
    if entry.get("collision_dir") or entry.get("collision_parts"):
        cdir = folder / entry.get("collision_dir", "collision_parts")
        files = [cdir / f for f in entry.get("collision_parts", [])] or sorted(cdir.glob("*.obj"))
        if not files:
            raise MeshError(f"manifest names collision pieces in {cdir}, but there are none")
        pieces = [_load_mesh(f, min_extent=0.0) for f in files]
    elif (folder / "collision_parts").is_dir() and any((folder / "collision_parts").glob("*.obj")):
        pieces = [_load_mesh(f, min_extent=0.0) for f in sorted((folder / "collision_parts").glob("*.obj"))]
    else:
        pieces = _coacd_parts(surface, cache_dir)
    T = _upright_transform(surface)
    surface.apply_transform(T)
    lo, hi = surface.bounds
    shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    surface.apply_translation(shift)
    parts = []
    for p in pieces:
        p = p.copy()
        p.apply_transform(T)
        p.apply_translation(shift)
        hull = p.convex_hull
        parts.append(Part("mesh", vertices=np.asarray(hull.vertices), faces=np.asarray(hull.faces)))
    if "mass_kg" in entry:
        mass = float(entry["mass_kg"])
    else:
        mass = _urdf_mass(folder) or 0.0
        if mass <= 0:
            vol = surface.volume if surface.is_watertight else surface.convex_hull.volume
            mass = float(density * abs(vol))
    if not mass > 0:
        raise MeshError(f"object {name!r} has no usable mass (manifest, URDF or volume)")
    return ObjectSpec(name=name, set="dir", category="mesh", parts=tuple(parts), mass=mass,
                      friction=float(entry.get("friction", 0.7)), surface=surface, source=str(surface_file))


def load_objects_dir(path: str | os.PathLike, cache_dir: str | os.PathLike | None = None,
                     density: float = DEFAULT_DENSITY) -> list[ObjectSpec]:
    """Every object in the folder ``path`` (see the module docstring)."""
    root = Path(path)
    if not root.is_dir():
        raise MeshError(f"--objects-dir {root} is not a folder")
    cache = Path(cache_dir) if cache_dir else default_cache_dir()
    if cache.exists() and not cache.is_dir():
        raise MeshError(f"--cache-dir {cache} is a file, not a folder")
    manifest = _manifest(root)
    found: list[ObjectSpec] = []
    for entry_path in sorted(root.iterdir()):
        if entry_path.is_dir():
            entry = manifest.get(entry_path.name, {})
            surf = _surface_file(entry_path, entry)
            if surf is not None:
                found.append(load_mesh_object(entry_path, entry_path.name, surf, entry, cache, density))
        elif entry_path.suffix.lower() in MESH_EXTS:
            entry = manifest.get(entry_path.stem, {})
            found.append(load_mesh_object(root, entry_path.stem, entry_path, entry, cache, density))
    if not found:
        raise MeshError(f"no meshes ({', '.join(MESH_EXTS)}) in {root} or its sub-folders")
    return found
