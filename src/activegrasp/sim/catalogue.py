"""The object catalogue: the built-in sets (:mod:`activegrasp.sim.objects`) and, optionally, a folder of
meshes (:mod:`activegrasp.sim.mesh_objects`), by name. One floor above both, so that neither imports the other
back: mesh objects are made of the built-in module's ``ObjectSpec`` and ``Part``."""

from __future__ import annotations

from pathlib import Path

from activegrasp.errors import InputError, UnknownObjectError
from activegrasp.sim.mesh_objects import load_objects_dir
from activegrasp.sim.objects import OBJECT_SETS, ObjectSpec, _builtin_objects


class ObjectRegistry:
    """Name -> :class:`ObjectSpec` for the built-in sets and, optionally, a folder of meshes."""

    def __init__(self, objects: list[ObjectSpec]) -> None:
        self._objects: dict[str, ObjectSpec] = {}
        for o in objects:
            if o.name in self._objects:
                raise InputError(f"two objects are named {o.name!r}")
            self._objects[o.name] = o

    @classmethod
    def default(cls, objects_dir: str | None = None, cache_dir: str | None = None) -> ObjectRegistry:
        objs = list(_builtin_objects())
        if cache_dir is not None and Path(cache_dir).exists() and not Path(cache_dir).is_dir():
            raise InputError(f"--cache-dir {cache_dir} is a file, not a folder")
        if objects_dir is not None:
            objs += load_objects_dir(objects_dir, cache_dir=cache_dir)
        return cls(objs)

    def names(self, set_name: str | None = None) -> list[str]:
        return [n for n, o in self._objects.items() if set_name is None or o.set == set_name]

    def get(self, name: str) -> ObjectSpec:
        try:
            return self._objects[name]
        except KeyError:
            known = ", ".join(sorted(self._objects)[:12])
            raise UnknownObjectError(
                f"unknown object {name!r}; known: {known}, ... (`activegrasp objects` lists all {len(self._objects)})"
            ) from None

    def select(self, selection: str) -> list[ObjectSpec]:
        """``train``, ``test``, ``novel``, ``dir``, ``all`` or a comma-separated list of names."""
        sel = selection.strip()
        if sel in OBJECT_SETS:
            found = [o for o in self._objects.values() if o.set == sel]
            if not found:
                raise InputError(f"object set {sel!r} is empty" + (" (give --objects-dir DIR)" if sel == "dir" else ""))
            return found
        if sel == "all":
            return list(self._objects.values())
        names = [s.strip() for s in sel.split(",")]
        if not any(names):
            raise InputError("no objects selected; give train, test, novel, dir, all or a comma-separated list of names")
        if not all(names):
            raise InputError(f"--objects {selection!r} has an empty name; give names separated by single commas")
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InputError(f"--objects names {', '.join(dup)} more than once; give each object once")
        return [self.get(n) for n in names]

    def __len__(self) -> int:
        return len(self._objects)

    def __iter__(self):
        return iter(self._objects.values())
