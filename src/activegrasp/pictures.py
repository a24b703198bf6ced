"""Pictures of a scene and of grasp trials (``activegrasp render``).

MuJoCo renders need a headless GL backend (EGL or OSMesa, chosen by :mod:`activegrasp._gl`); without one those are
skipped and said so, while the point-cloud and voxel figures (matplotlib) are still written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from activegrasp.collect import CollectConfig, CollectWorker
from activegrasp.outputs import atomic_path, check_output_dir, is_png
from activegrasp.pipeline.scene import SceneJob
from activegrasp.sim.trial import HAND_LINKS


def _save_png(path: Path, image: np.ndarray) -> None:
    from PIL import Image

    with atomic_path(path) as tmp:
        Image.fromarray(image).save(tmp, format="PNG")


def _label(image: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    im = Image.fromarray(image)
    ImageDraw.Draw(im).text((8, 8), text, fill=(255, 255, 255))
    return np.asarray(im)


def _grid_axes(ax) -> None:
    """Equal 0..32 axes for a voxel-grid plot."""
    ax.set_xlim(0, 32)
    ax.set_ylim(0, 32)
    ax.set_zlim(0, 32)
    ax.set_box_aspect((1, 1, 1))


def cloud_figure(path: Path, cloud_world: np.ndarray, obs, title: str) -> None:
    """3-D scatter of the perceived object points with the object frame and its bounding box."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = obs.points_world
    fig = plt.figure(figsize=(10, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    c = obs.world_T_object[:3, 3]
    near = np.linalg.norm(cloud_world[:, :2] - c[:2], axis=1) < 0.3
    sub = cloud_world[near][:: max(1, near.sum() // 6000)]
    ax.scatter(*sub.T, s=0.3, c="0.6")
    ax.scatter(*pts.T, s=0.8, c=pts[:, 2], cmap="viridis")
    R = obs.world_T_object[:3, :3]
    L = 0.6 * float(np.max(obs.size))
    for i, col in enumerate("rgb"):
        ax.plot(*np.stack([c, c + L * R[:, i]]).T, color=col, lw=2)
    h = obs.size / 2
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    cw = corners @ R.T + c
    for a in range(8):
        for b in range(a + 1, 8):
            if np.sum(np.abs(np.sign(corners[a]) - np.sign(corners[b])) > 0) == 1:
                ax.plot(*np.stack([cw[a], cw[b]]).T, color="k", lw=0.6)
    ax.set_title(f"{title}\nobject frame (x red, y green, z blue), size {np.round(obs.size * 100, 1)} cm", fontsize=8)
    ax.set_box_aspect((1, 1, 1))
    lim = 0.18
    ax.set_xlim(c[0] - lim, c[0] + lim)
    ax.set_ylim(c[1] - lim, c[1] + lim)
    ax.set_zlim(c[2] - lim / 2, c[2] + 1.5 * lim)
    ax2 = fig.add_subplot(1, 2, 2, projection="3d")
    ax2.voxels(obs.voxel, facecolors="tab:orange", edgecolor="none", alpha=0.9)
    _grid_axes(ax2)
    ax2.set_title(f"partial-view voxel grid 32^3 ({int(obs.voxel.sum())} occupied)", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def voxel_figure(path: Path, partial: np.ndarray, full: np.ndarray) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(9, 4.5))
    for i, (g, name) in enumerate(((partial, "partial view"), (full, "full object (true geometry)"))):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        ax.voxels(g, facecolors="tab:blue" if i else "tab:orange", edgecolor="none")
        _grid_axes(ax)
        ax.set_title(f"{name}: {int(g.sum())} voxels", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def render_scene(object_name: str, scene_seed: int, out_dir: str | Path, n_grasps: int = 2,
                 objects_dir: str | None = None, cache_dir: str | None = None, robot: str | None = None,
                 robots_dir: str | None = None) -> dict:
    """Write pictures of one scene (camera view, depth, cloud + frame, voxels) and of ``n_grasps``
    heuristic grasp trials (preshape, closed, lifted). Returns what was written and what was skipped."""
    from activegrasp.sim.render import SceneRenderer, gl_available

    config = CollectConfig(objects=(object_name,), scenes_per_object=1, grasps_per_scene=n_grasps,
                           seed=scene_seed, objects_dir=objects_dir, robot=robot, robots_dir=robots_dir)
    runner = CollectWorker(config, cache_dir)
    runner.scenes.registry.get(object_name)
    # before anything is written: a folder (not a file) whose pictures of these names are pictures
    names = ["scene_cloud.png", "scene_voxels.png", "scene_camera.png", *(f"grasp_{k}.png" for k in range(n_grasps))]
    out = check_output_dir(out_dir, "--out", names, is_png)
    out.mkdir(parents=True, exist_ok=True)
    gl_problem = gl_available()
    written: list[str] = []
    frames: dict[int, list[np.ndarray]] = {}
    cams: dict = {}  # grasp -> its camera
    state: dict = {}

    def on_observed(observed, full):
        world, scene, img, obs = observed.world, observed.settled, observed.image, observed.obs
        state["obs"] = obs
        cloud_figure(out / "scene_cloud.png", img.points, obs, f"{object_name}, scene seed {scene_seed}")
        voxel_figure(out / "scene_voxels.png", obs.voxel, full)
        written.extend(["scene_cloud.png", "scene_voxels.png"])
        depth = img.depth
        finite = np.isfinite(depth)
        lo, hi = np.nanpercentile(depth, 1), np.nanpercentile(depth, 99)
        dimg = np.zeros((*depth.shape, 3), dtype=np.uint8)
        dimg[finite] = (255 * (1 - np.clip((depth[finite] - lo) / (hi - lo + 1e-9), 0, 1)))[:, None].astype(np.uint8)
        if not gl_problem:
            state["renderer"] = SceneRenderer(world, 512, 424)
            rgb = state["renderer"].render_from(img.world_T_camera, runner.config.camera.fov_y_deg)
            _save_png(out / "scene_camera.png", np.concatenate([_label(rgb, "camera view"), _label(dimg, "depth")], axis=1))
        else:
            _save_png(out / "scene_camera.png", _label(dimg, "depth"))
        written.append("scene_camera.png")
        state["look"] = scene.world_T_object[:3, 3] + [0, 0, 0.08]

    def on_moment(k, moment, world):
        if gl_problem:
            return
        r = state["renderer"]
        if k not in cams:  # a grasp's view, chosen at its first moment (the preshape) and kept
            cams[k] = r.free_camera(state["look"], 0.6, r.clear_azimuths(state["look"], 0.6, -20.0, (150.0,))[0], -20.0)
        img = r.render(cams[k])
        frames.setdefault(k, []).append(_label(img, moment))

    try:
        row, grasps = runner.run(SceneJob(0, object_name, 0, scene_seed), on_moment=on_moment, on_observed=on_observed)
    finally:
        if "renderer" in state:
            state["renderer"].close()
    results = []
    for k, g in enumerate(grasps):
        res = {"grasp": k, "face": g["face"], "grasp_type": g["grasp_type"], "feasible": bool(g["feasible"]),
               "infeasible_reason": g["infeasible_reason"], "success": bool(g["label"]),
               "lift_height_m": round(float(g["lift_height"]), 4),
               "links_touching": [n for i, n in enumerate(HAND_LINKS) if g["contact_links"] >> i & 1]}
        if k in frames:
            name = f"grasp_{k}.png"
            strip = np.concatenate(frames[k], axis=1)
            verdict = "SUCCESS" if g["label"] else ("infeasible: " + g["infeasible_reason"] if not g["feasible"] else "failure")
            _save_png(out / name, _label(strip, f"\n\ngrasp {k} ({g['grasp_type']}, face {g['face']}): {verdict}, lift {g['lift_height']:.3f} m"))
            written.append(name)
            res["picture"] = name
        results.append(res)
    return {
        "object": object_name,
        "scene_seed": scene_seed,
        "out_dir": str(out),
        "written": written,
        "mujoco_pictures": "skipped: " + gl_problem if gl_problem else "written",
        "size_m": [round(float(x), 4) for x in row["size"]],
        "grasps": results,
    }


def preshape_picture(world, trial, settled, preshape, path: Path, look_at: np.ndarray, title: str) -> str:
    """Two views of the hand at ``preshape`` in the settled scene, written as a PNG at ``path``;
    returns the path, or ``"skipped: <reason>"`` when no GL backend works here."""
    import mujoco

    from activegrasp.geometry.transforms import invert_transform
    from activegrasp.sim.render import SceneRenderer, gl_available

    problem = gl_available()
    if problem:
        return "skipped: " + problem
    world.restore(settled)
    trial._set_hand(preshape.world_T_palm @ invert_transform(world.body_T_site), preshape.joints)
    mujoco.mj_forward(world.model, world.data)
    with SceneRenderer(world, 640, 480) as r:
        look = np.asarray(look_at) + [0, 0, 0.05]
        imgs = [r.render(r.free_camera(look, 0.6, az, -25)) for az in r.clear_azimuths(look, 0.6, -25, (150.0, 240.0))]
    world.restore(settled)
    path.parent.mkdir(parents=True, exist_ok=True)
    _save_png(path, _label(np.concatenate(imgs, axis=1), title))
    return str(path)
