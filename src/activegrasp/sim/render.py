"""Headless pictures with MuJoCo's renderer (the backend :mod:`activegrasp._gl` chose).

Pictures are optional: :func:`gl_available` says whether a GL backend works here, and callers skip
pictures (with a message) when it does not.
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np

from activegrasp.sim.hand import HAND_GEOM_GROUP
from activegrasp.sim.scene import OBJECT_SEEN_GROUP, TABLE_GROUP, SimWorld


@functools.cache
def gl_available() -> str:
    """'' when an offscreen GL context can be made, else the reason it cannot."""
    import os

    from activegrasp._gl import NOTE

    if NOTE:
        return NOTE[0]
    if os.environ.get("MUJOCO_GL", "").lower() in ("disable", "disabled", "off", "false", "0"):
        return "no GL backend loads here (MUJOCO_GL=disable)"
    try:
        ctx = mujoco.GLContext(64, 64)
        ctx.make_current()
        ctx.free()
    except Exception as exc:  # any backend failure means: no pictures
        return f"{type(exc).__name__}: {exc}".splitlines()[0]
    return ""


class SceneRenderer:
    """Renders a :class:`SimWorld` from a free camera or the depth camera's pose."""

    def __init__(self, world: SimWorld, width: int = 640, height: int = 480) -> None:
        self.world = world
        self._r = mujoco.Renderer(world.model, height, width)
        self.opt = mujoco.MjvOption()
        self.opt.geomgroup[:] = 0
        for g in (TABLE_GROUP, OBJECT_SEEN_GROUP, *getattr(world, "picture_groups", (HAND_GEOM_GROUP,))):
            self.opt.geomgroup[g] = 1
        self.opt.sitegroup[:] = 0

    def close(self) -> None:
        self._r.close()

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def free_camera(self, lookat: np.ndarray, distance: float = 0.6, azimuth: float = 200.0, elevation: float = -25.0) -> mujoco.MjvCamera:
        cam = mujoco.MjvCamera()
        scale = getattr(self.world, "picture_scale", 1.0)  # a robot world steps back to show the arm too
        cam.lookat[:] = np.asarray(lookat, dtype=float) + [0.0, 0.0, 0.15 * (scale - 1.0)]
        cam.distance = distance * scale
        cam.azimuth = azimuth
        cam.elevation = elevation
        return cam

    def clear_azimuths(self, lookat: np.ndarray, distance: float, elevation: float, azimuths: tuple[float, ...],
                       n_candidates: int = 12, apart: float = 60.0) -> list[float]:
        """The azimuths [deg] to picture ``lookat`` from: ``azimuths`` where nothing can stand in the way (the
        floating hand); in a world with an arm (``picture_target_geoms``), as many of ``n_candidates`` around the
        object, ``apart`` degrees apart at least, as show the most pixels of the hand and the object (a 160 x 120
        segmentation each), so that the arm never hides the grasp from a fixed camera."""
        target = getattr(self.world, "picture_target_geoms", None)
        if target is None:
            return list(azimuths)
        small = mujoco.Renderer(self.world.model, 120, 160)
        small.enable_segmentation_rendering()
        try:
            shown = {}
            for az in np.arange(n_candidates) * 360.0 / n_candidates:
                small.update_scene(self.world.data, self.free_camera(lookat, distance, float(az), elevation),
                                   scene_option=self.opt)
                seg = small.render()
                geom = seg[..., 0][seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)]
                shown[float(az)] = int(target[geom].sum())
        finally:
            small.close()
        chosen: list[float] = []
        for az in sorted(shown, key=lambda a: -shown[a]):  # the most shown first, the ties by azimuth
            if all(abs((az - c + 180.0) % 360.0 - 180.0) >= apart for c in chosen):
                chosen.append(az)
            if len(chosen) == len(azimuths):
                break
        return sorted(chosen)

    def render(self, camera: mujoco.MjvCamera) -> np.ndarray:
        """(H, W, 3) uint8 image of the current state."""
        self._r.update_scene(self.world.data, camera, scene_option=self.opt)
        return self._r.render().copy()

    def render_from(self, world_T_cam: np.ndarray, fovy_deg: float) -> np.ndarray:
        """Render from a pose whose +z looks forward and +y points down (OpenCV camera frame)."""
        m = self.world.model
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        fwd = world_T_cam[:3, 2]
        pos = world_T_cam[:3, 3]
        cam.lookat[:] = pos + fwd * 0.8
        cam.distance = 0.8
        cam.azimuth = float(np.degrees(np.arctan2(fwd[1], fwd[0])))
        cam.elevation = float(np.degrees(np.arcsin(np.clip(fwd[2], -1, 1))))
        old = m.vis.global_.fovy
        m.vis.global_.fovy = fovy_deg
        try:
            return self.render(cam)
        finally:
            m.vis.global_.fovy = old
