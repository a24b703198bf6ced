"""A simulated Kinect2-like depth camera by ray casting (``mujoco.mj_multiRay``: no GL needed).

The camera frame is OpenCV's: +z forward (optical axis), +x right, +y down. Depth noise is Gaussian
along the ray with standard deviation ``noise_std + noise_quadratic * depth**2`` [m] (zero disables it).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from activegrasp.errors import InputError
from activegrasp.geometry.transforms import make_transform
from activegrasp.rng import Seed, make_rng
from activegrasp.sim.scene import OBJECT_SEEN_GROUP, TABLE_GROUP, SimWorld


@dataclass(frozen=True)
class CameraConfig:
    """Resolution [px], field of view [deg], pose (position and look-at point relative to the table
    centre on the table top, [m]), range [m] and depth noise [m]."""

    width: int = 512
    height: int = 424
    fov_x_deg: float = 70.6
    fov_y_deg: float = 60.0
    position: tuple[float, float, float] = (-0.70, 0.0, 0.55)
    look_at: tuple[float, float, float] = (0.0, 0.0, 0.0)
    min_range: float = 0.5
    max_range: float = 4.5
    noise_std: float = 0.0008
    noise_quadratic: float = 0.0012

    def __post_init__(self) -> None:
        if self.width < 8 or self.height < 8:
            raise InputError(f"camera resolution must be at least 8x8, got {self.width}x{self.height}")
        if not (1.0 < self.fov_x_deg < 170.0 and 1.0 < self.fov_y_deg < 170.0):
            raise InputError("camera field of view must be in (1, 170) degrees")
        if self.noise_std < 0 or self.noise_quadratic < 0:
            raise InputError("camera noise must be >= 0")
        if np.allclose(self.position, self.look_at):
            raise InputError("camera position and look-at point coincide")

    def world_T_camera(self, table_height: float) -> np.ndarray:
        """(4, 4) camera pose in the world (OpenCV axes)."""
        off = np.array([0.0, 0.0, table_height])
        pos = np.asarray(self.position) + off
        fwd = np.asarray(self.look_at) + off - pos
        fwd /= np.linalg.norm(fwd)
        right = np.cross(fwd, [0.0, 0.0, 1.0])
        if np.linalg.norm(right) < 1e-6:
            right = np.array([0.0, -1.0, 0.0])
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        return make_transform(np.column_stack([right, down, fwd]), pos)

    def ray_directions(self) -> np.ndarray:
        """(H*W, 3) unit ray directions in the camera frame, row-major over pixels."""
        fx = (self.width / 2) / np.tan(np.deg2rad(self.fov_x_deg) / 2)
        fy = (self.height / 2) / np.tan(np.deg2rad(self.fov_y_deg) / 2)
        u = (np.arange(self.width) + 0.5 - self.width / 2) / fx
        v = (np.arange(self.height) + 0.5 - self.height / 2) / fy
        uu, vv = np.meshgrid(u, v)
        d = np.stack([uu, vv, np.ones_like(uu)], axis=-1).reshape(-1, 3)
        return d / np.linalg.norm(d, axis=1, keepdims=True)


@dataclass
class DepthImage:
    depth: np.ndarray  # (H, W) z-depth [m], NaN where nothing was hit
    points: np.ndarray  # (N, 3) world-frame points of valid pixels [m]
    world_T_camera: np.ndarray  # (4, 4)
    geom_ids: np.ndarray  # (N,) geom hit by each point (for tests and ground truth only)


class DepthCamera:
    """Casts one ray per pixel against the table and the object's true surface."""

    def __init__(self, config: CameraConfig | None = None) -> None:
        self.config = config or CameraConfig()
        self._dirs_cam = self.config.ray_directions()

    def capture(self, world: SimWorld, seed: Seed = None) -> DepthImage:
        cfg = self.config
        m, d = world.model, world.data
        mujoco.mj_kinematics(m, d)
        world_T_cam = cfg.world_T_camera(world.config.table_height)
        dirs = self._dirs_cam @ world_T_cam[:3, :3].T
        n = len(dirs)
        geomid = np.empty(n, dtype=np.int32)
        dist = np.empty(n, dtype=np.float64)
        groups = np.zeros(6, dtype=np.uint8)
        groups[TABLE_GROUP] = 1
        groups[OBJECT_SEEN_GROUP] = 1
        origin = world_T_cam[:3, 3].copy()
        mujoco.mj_multiRay(m, d, origin, np.ascontiguousarray(dirs).reshape(-1), groups, 1, -1, geomid, dist, None, n, cfg.max_range)
        zdepth = dist * self._dirs_cam[:, 2]
        valid = (geomid >= 0) & (dist > 0) & (zdepth >= cfg.min_range) & (zdepth <= cfg.max_range)
        rng = make_rng(seed)
        noise = rng.standard_normal(n) * (cfg.noise_std + cfg.noise_quadratic * zdepth**2)
        dist_noisy = dist + noise / np.maximum(self._dirs_cam[:, 2], 1e-6)
        points = origin + dirs[valid] * dist_noisy[valid, None]
        depth = np.full(n, np.nan)
        depth[valid] = (dist_noisy * self._dirs_cam[:, 2])[valid]
        return DepthImage(depth.reshape(cfg.height, cfg.width), points, world_T_cam, geomid[valid])
