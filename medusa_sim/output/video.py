"""Offscreen MP4 of a run: a top-down view that follows the formation.

The recorded poses are replayed in the MuJoCo scene of the run's vehicles (so kinematic runs get
the same picture), the AUV paths and the moving circle are drawn as scene decorations, each
hull is drawn as a scaled-up MEDUSA silhouette along its heading, role-coloured (AUVs blue, seen
through the water, ASVs orange), and the time
is written on every frame. By default the video lasts about a minute whatever the run's length
(a 1000 s run at 15 frames/s is sampled every 1.1 s). Frames are encoded to H.264 by the ffmpeg
binary that imageio-ffmpeg ships; ``MUJOCO_GL=egl`` is chosen when unset (medusa_sim/__init__).
"""

from __future__ import annotations

import csv
import json
import math
import os
from itertools import pairwise
from pathlib import Path

import mujoco
import numpy as np
from PIL import Image, ImageDraw

from medusa_sim.errors import ConfigError
from medusa_sim.output.outputs import write_atomically
from medusa_sim.sim.dynamic import AUV_DEPTH_M
from medusa_sim.sim.loop import RunResult
from medusa_sim.vehicle import frames
from medusa_sim.vehicle.scene import VehicleSpec, build_scene

AUV_RGBA = np.array([0.15, 0.55, 1.0, 0.9], dtype=np.float32)
ASV_RGBA = np.array([1.0, 0.6, 0.1, 0.9], dtype=np.float32)
PATH_RGBA = np.array([0.9, 0.9, 0.9, 0.8], dtype=np.float32)
CIRCLE_RGBA = np.array([1.0, 1.0, 0.3, 0.8], dtype=np.float32)


def _add_connector(scn: mujoco.MjvScene, kind: mujoco.mjtGeom, a: np.ndarray, b: np.ndarray, width: float,
                   rgba: np.ndarray) -> None:
    """One decoration geom (a line or a capsule) from a to b, if the scene has room."""
    if scn.ngeom >= scn.maxgeom:
        return
    g = scn.geoms[scn.ngeom]
    mujoco.mjv_initGeom(g, kind, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
    mujoco.mjv_connector(g, kind, width, a, b)
    scn.ngeom += 1


def _add_hull_marker(scn: mujoco.MjvScene, centre: np.ndarray, psi: float, size: float,
                     rgba: np.ndarray) -> None:
    """A scaled-up MEDUSA silhouette: a tube along the heading (1 : 7, as the 0.15 m x 1.035 m
    tubes) with the two stern thrusters, so the hull and its heading read at any zoom."""
    fwd = frames.ned_to_world(np.array([math.cos(psi), math.sin(psi), 0.0]))
    side = frames.ned_to_world(np.array([-math.sin(psi), math.cos(psi), 0.0]))
    half = 0.5 * size
    for a, b, w in ((centre - half * fwd, centre + half * fwd, size / 7.0),
                    (centre - 0.55 * half * fwd + 0.2 * size * side, centre - 0.35 * half * fwd + 0.2 * size * side,
                     size / 12.0),
                    (centre - 0.55 * half * fwd - 0.2 * size * side, centre - 0.35 * half * fwd - 0.2 * size * side,
                     size / 12.0)):
        _add_connector(scn, mujoco.mjtGeom.mjGEOM_CAPSULE, a, b, w, rgba)


def _world_polyline(pts_ned: np.ndarray, z_up: float) -> np.ndarray:
    """(K, 3) MuJoCo world points of a planar NED polyline at height z_up."""
    return frames.ned_to_world(np.c_[pts_ned, np.full(len(pts_ned), -z_up)])


def _polyline(scn, world: np.ndarray, width: float, rgba: np.ndarray) -> None:
    for a, b in pairwise(world):
        _add_connector(scn, mujoco.mjtGeom.mjGEOM_LINE, a, b, width, rgba)


def render(t: np.ndarray, poses: np.ndarray, names: list[str], roles: list[str], path_pts: list[np.ndarray],
           circle_xy: np.ndarray | None, circle_radius: float, out_path: Path, width: int = 1280,
           height: int = 720, fps: int = 15, video_s: float = 60.0) -> int:
    """Render poses (K, N, 3) sampled at t to an MP4.

    Returns:
        The number of frames written.
    """
    import imageio_ffmpeg

    if len(t) < 2:
        raise ConfigError("video: the run has fewer than two samples")
    specs = [VehicleSpec(n, r, AUV_DEPTH_M if r == "auv" else 0.0) for n, r in zip(names, roles, strict=True)]
    scene = build_scene(specs)
    model = scene.model
    model.vis.global_.offwidth, model.vis.global_.offheight = max(width, 64), max(height, 64)
    model.vis.quality.offsamples = 2  # light multisampling: software GL renders every sample
    data = mujoco.MjData(model)
    n_frames = max(2, int(round(video_s * fps)))
    frame_t = np.linspace(t[0], t[-1], n_frames)
    idx = np.clip(np.searchsorted(t, frame_t), 0, len(t) - 1)
    renderer = mujoco.Renderer(model, height, width, max_geom=2000)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.elevation, cam.azimuth = -90.0, 90.0
    pos_all = poses[:, :, :2].reshape(-1, 2)
    spread = float(np.ptp(pos_all, axis=0).max()) if len(pos_all) else 10.0
    writer = imageio_ffmpeg.write_frames(str(out_path), (width, height), fps=fps, codec="libx264",
                                         pix_fmt_out="yuv420p", macro_block_size=8, quality=6,
                                         ffmpeg_log_level="error")
    path_world = [_world_polyline(pts, 0.02) for pts in path_pts]  # fixed: converted once
    ang = np.linspace(0, 2 * math.pi, 65)
    ring = circle_radius * np.c_[np.cos(ang), np.sin(ang)]
    from medusa_sim.sim.progress import Progress

    writer.send(None)
    bar = Progress(n_frames, "rendering", "frames")
    try:
        for k in idx:
            bar.step()
            data.qpos[:] = poses[k].ravel()
            mujoco.mj_forward(model, data)
            pts = poses[k, :, :2]
            if circle_xy is not None and np.isfinite(circle_xy[k]).all():
                pts = np.vstack([pts, circle_xy[k] + circle_radius * np.array([[1, 1], [-1, -1]])])
            centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            extent = max(float(np.ptp(pts, axis=0).max()) + 20.0, 0.25 * spread, 30.0)
            cam.lookat[:] = frames.ned_to_world(np.array([centre[0], centre[1], 0.0]))
            cam.distance = 1.2 * extent
            renderer.update_scene(data, camera=cam)
            scn = renderer.scene
            scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            marker = 0.02 * extent
            for world in path_world:
                _polyline(scn, world, 2.0, PATH_RGBA)
            if circle_xy is not None and np.isfinite(circle_xy[k]).all():
                _polyline(scn, _world_polyline(circle_xy[k] + ring, 0.05), 2.0, CIRCLE_RGBA)
            for j, role in enumerate(roles):
                z = -AUV_DEPTH_M if role == "auv" else 0.3
                c = frames.ned_to_world(np.array([poses[k, j, 0], poses[k, j, 1], -z]))
                _add_hull_marker(scn, c, float(poses[k, j, 2]), 5.0 * marker, AUV_RGBA if role == "auv" else ASV_RGBA)
            img = Image.fromarray(renderer.render())
            ImageDraw.Draw(img).text((12, 10), f"t = {t[k]:7.1f} s", fill=(255, 255, 255))
            writer.send(np.ascontiguousarray(np.asarray(img)))
    finally:
        bar.close()
        writer.close()
        renderer.close()
    return n_frames


def render_run(res: RunResult, out_dir: str | os.PathLike, **kw) -> Path:
    """out_dir/video.mp4 of a finished run (written atomically)."""
    roles = [v.role.value for v in res.vehicles]
    paths = [p.sample(120) for p in res.paths if p is not None]
    circle = res.control.get("frame_xy") if "asv" in roles else None
    radius = res.scenario.formation.asv_radius
    write_atomically(out_dir, {"video.mp4": lambda p: render(res.t_s, res.pose_ned, res.names, roles, paths,
                                                             circle, radius, p, **kw)})
    return Path(out_dir) / "video.mp4"


def render_dir(run_dir: str | os.PathLike, **kw) -> Path:
    """Render the video of a run folder from its trajectory.csv and metrics.json.

    Raises:
        ConfigError: the folder lacks a run's files.
    """
    from medusa_sim.sim import scenarios as registry

    d = Path(run_dir)
    try:
        meta = json.loads((d / "metrics.json").read_text())
        with (d / "trajectory.csv").open() as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{d}: not a run folder (needs metrics.json and trajectory.csv): {exc}") from exc
    names = list(meta["vehicles"])
    n = len(names)
    t = np.array([float(r["t_s"]) for r in rows[::n]])
    poses = np.array([[float(r["x_m"]), float(r["y_m"]), float(r["psi_rad"])] for r in rows]).reshape(-1, n, 3)
    roles = ["auv" if name.startswith("auv") else "asv" for name in names]
    try:
        setup = registry.get(meta["scenario"]).formation
        paths = [p.sample(200) for p in setup.auv_paths]
        radius = setup.asv_radius
    except ConfigError:  # a renamed user scenario: no path drawing
        paths, radius = [], 0.0
    out = d / "video.mp4"
    write_atomically(d, {"video.mp4": lambda p: render(t, poses, names, roles, paths, None, radius, p, **kw)})
    return out
