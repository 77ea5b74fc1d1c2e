"""Offscreen MP4 of a run: a top-down view that follows the formation.

The recorded poses are drawn in MuJoCo (so kinematic runs get the same picture), seen by an
orthographic camera straight down over flat water with a metric grid; each vehicle is a
scaled-up MEDUSA silhouette along its heading in its vehicle's colour (the dashboard's and the
validate plots'; the hulls themselves, a metre long, would be a few pixels under it, and are not
drawn), and every frame explains itself: the paths and
the moving circle, the time (4.5 % of the frame's height), a scale bar in metres that follows the
zoom (the grid's spacing), a north arrow, the current as an arrow with its speed, a legend and a
label per vehicle, 60 s trails, and the EKF (o) and CKF (x) estimates beside the AUVs. By default
the video lasts about a minute whatever the run's length (a 1000 s run at 15 frames/s is sampled
every 1.1 s). Frames are drawn here or in worker processes (the command line uses one per core:
:func:`default_workers`) and encoded to H.264 by the ffmpeg binary that imageio-ffmpeg ships as
they come; ``MUJOCO_GL=egl`` is chosen when unset (medusa_sim/__init__). A script that calls
:func:`render` with ``workers > 1`` needs the usual ``if __name__ == "__main__":`` guard: the
workers are spawned processes, which import the script again.
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv
from PIL import Image, ImageDraw, ImageFilter, ImageFont

from medusa_sim.errors import ConfigError, RenderError
from medusa_sim.output.colours import vehicle_colour
from medusa_sim.output.outputs import staged_folder
from medusa_sim.sim.dynamic_setup import AUV_DEPTH_M
from medusa_sim.sim.loop import RunResult
from medusa_sim.vehicle import frames
from medusa_sim.vehicle.scene import VehicleSpec, build_scene

PATH_RGB = (230, 230, 230)
CURRENT_RGB = (255, 255, 255)
CIRCLE_RGB = (255, 255, 77)

#: The video's water: one opaque, flat surface under every hull marker. From straight above, the
#: scene's translucent surface over its checkered seabed showed as one blue with a faint checker,
#: at the price of two full-frame passes of software GL (and a third for the sky behind them); a
#: metric grid on the water now gives the motion and the scale the checker gave.
WATER_RGBA = np.array([0.09, 0.32, 0.45, 1.0], dtype=np.float32)
GRID_RGBA = np.array([0.22, 0.58, 0.80, 1.0], dtype=np.float32)
#: World heights of what the video draws over the water (z = 0) [m]: the grid, then the AUVs'
#: hull markers, then the ASVs' (above the AUVs where they cross); the orthographic camera draws
#: every height at the same pixel.
GRID_Z_M, AUV_MARKER_Z_M, ASV_MARKER_Z_M = 0.05, 0.2, 0.3
#: The view's height per metre of formation extent: the framing of the earlier perspective camera
#: (45 degrees of vertical field of view, 2 tan(22.5 deg) of height per unit of distance).
ORTHO_HEIGHT_PER_EXTENT = 2.0 * math.tan(math.radians(22.5))
#: Height of the orthographic camera above the water [m] (above everything drawn; it sets no scale).
CAMERA_HEIGHT_M = 100.0
#: MSAA samples of the video's offscreen buffer. Software GL shades every sample: 4x (what
#: llvmpipe gives for any request above 1) took 4x the time of none at 1280 x 720.
VIDEO_SAMPLES = 0
#: A grey-level step above which a pixel is on a marker's edge (:func:`_smooth_edges`).
EDGE_LEVEL = 24
#: A hull marker's length per metre of the formation's extent (the view's framing, :meth:`_FrameDrawer._view`).
MARKER_PER_EXTENT = 0.1
#: The H.264 encoder's preset: "veryfast" encodes the main job's frames 5x faster than libx264's
#: default "medium", and its files were no larger (flat water, thin lines).
X264_PRESET = "veryfast"
#: The encoder's threads, fixed: libx264 picks 1.5 x the process's CPUs by default, and its
#: bitstream depends on the thread count, so the same run's video differed between a machine,
#: a CPU set (taskset, a container's cpuset) and another (measured: 1 thread 59 890 bytes, 3
#: threads 60 868 bytes). Fixed, it is the same file everywhere.
X264_THREADS = 2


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


@dataclass(frozen=True)
class VideoData:
    """What a video draws, from a finished run or from its folder (:func:`video_data`).

    Attributes:
        t_s: (K,) times [s].
        poses: (K, N, 3) NED poses.
        names: the vehicles, in column order; roles: "auv" or "asv" each.
        paths: vehicle name -> (M, 2) NED polyline of its reference path.
        circle_xy: (K, 2) the moving circle's centre (None without trackers); circle_radius_m.
        current_ned: (K, 2) the current [m/s].
        estimates: "ekf" / "ckf" -> (K, Na, 2) the AUVs' estimated positions (absent without).
    """

    t_s: np.ndarray
    poses: np.ndarray
    names: list[str]
    roles: list[str]
    paths: dict[str, np.ndarray]
    circle_xy: np.ndarray | None
    circle_radius_m: float
    current_ned: np.ndarray
    estimates: dict[str, np.ndarray]

    @property
    def nbytes(self) -> int:
        """Bytes of its arrays (what each drawing process copies)."""
        arrays = [self.t_s, self.poses, self.current_ned, *self.paths.values(), *self.estimates.values()]
        if self.circle_xy is not None:
            arrays.append(self.circle_xy)
        return sum(np.asarray(a).nbytes for a in arrays)


def video_data(res: RunResult) -> VideoData:
    """The video's data of a finished run."""
    roles = [v.role.value for v in res.vehicles]
    paths = {name: p.sample(200) for name, p in zip(res.names, res.paths, strict=True) if p is not None}
    circle = res.control.frame_xy if "asv" in roles else None
    estimates = {k: getattr(res.control, k)[:, :, :2] for k in ("ekf", "ckf") if getattr(res.control, k) is not None}
    return VideoData(res.t_s, res.pose_ned, list(res.names), roles, paths, circle,
                     res.scenario.formation.trackers.radius_m, res.current_ned, estimates)


#: Rows of an array written to scenario.json at a time (bounds the text held in memory).
JSON_CHUNK_ROWS = 8_192


def _json_array(fh, a: np.ndarray | None) -> None:
    """Write an array as a JSON nested list at mm (mm/s) precision, JSON_CHUNK_ROWS rows at a time."""
    if a is None:
        fh.write("null")
        return
    a = np.asarray(a, dtype=float)
    fh.write("[")
    for k0 in range(0, len(a), JSON_CHUNK_ROWS):
        fh.write(("," if k0 else "") + json.dumps(np.round(a[k0:k0 + JSON_CHUNK_ROWS], 3).tolist())[1:-1])
    fh.write("]")


def write_scenario_json(data: VideoData, path: Path) -> None:
    """scenario.json: the resolved geometry a video of the run folder draws (paths, the moving
    circle, the current, the filters' estimates; mm and mm/s precision), its per-step arrays
    written in chunks so that the memory it takes stays bounded whatever the duration."""
    def arrays(fh, named: dict[str, np.ndarray]) -> None:
        fh.write("{")
        for i, (key, value) in enumerate(named.items()):
            fh.write(("," if i else "") + json.dumps(key) + ":")
            _json_array(fh, value)
        fh.write("}")

    with path.open("w") as fh:
        fh.write(f'{{"names":{json.dumps(data.names)},"roles":{json.dumps(data.roles)},"paths":')
        arrays(fh, data.paths)
        fh.write(',"circle":')
        if data.circle_xy is None:
            fh.write("null")
        else:
            fh.write(f'{{"radius_m":{json.dumps(data.circle_radius_m)},"centre_ned":')
            _json_array(fh, data.circle_xy)
            fh.write("}")
        fh.write(',"current_ned":')
        _json_array(fh, data.current_ned)
        fh.write(',"estimates":')
        arrays(fh, data.estimates)
        fh.write("}\n")


@functools.lru_cache(maxsize=8)
def _font(px: int):
    """Pillow's bundled font at px pixels (loaded once per size)."""
    return ImageFont.load_default(size=max(px, 8))


@functools.lru_cache(maxsize=256)
def _text_sprite(text: str, px: int, rgb: tuple[int, int, int]) -> tuple[Image.Image, int, int]:
    """``text`` in Pillow's font at px pixels, outlined in black (2 px), as an RGBA sprite and the
    offset of its top-left from the text's anchor: drawn once per text, pasted on every frame."""
    font = _font(px)
    left, top, right, bottom = font.getbbox(text, stroke_width=2)
    sprite = Image.new("RGBA", (max(right - left, 1), max(bottom - top, 1)), (0, 0, 0, 0))
    ImageDraw.Draw(sprite).text((-left, -top), text, fill=(*rgb, 255), font=font, stroke_width=2,
                                stroke_fill=(0, 0, 0, 255))
    return sprite, left, top


def _text(img: Image.Image, xy: tuple[float, float], text: str, px: int, rgb: tuple[int, int, int]) -> None:
    """Outlined text at xy (its anchor, as ``ImageDraw.text``'s), from the sprite cache."""
    sprite, left, top = _text_sprite(text, px, tuple(rgb))
    img.paste(sprite, (int(round(xy[0])) + left, int(round(xy[1])) + top), sprite)


def _nice_length(span_m: float) -> float:
    """A round length near a fifth of span_m: 1, 2 or 5 times a power of ten [m]."""
    raw = max(span_m / 5.0, 1e-3)
    base = 10.0 ** math.floor(math.log10(raw))
    return max(m * base for m in (1.0, 2.0, 5.0) if m * base <= raw)


class _Camera:
    """The orthographic top-down camera of a frame and its NED-to-pixel map (exact at any depth):
    image right is East, image up is North, ``px_per_m`` pixels per metre."""

    def __init__(self, centre_ne: np.ndarray, extent_m: float, width: int, height: int):
        """The view of a formation ``extent_m`` across, centred on ``centre_ne``: 1.2 times the
        extent across the frame's height at the earlier perspective camera's framing."""
        self.centre, self.width, self.height, self.extent_m = centre_ne, width, height, extent_m
        self.view_height_m = 1.2 * extent_m * ORTHO_HEIGHT_PER_EXTENT
        self.px_per_m = height / self.view_height_m
        #: the scale bar's length and the grid's spacing [m]
        self.scale_m = _nice_length(width / self.px_per_m)

    def pixel(self, ne: np.ndarray) -> np.ndarray:
        """(..., 2) NED (North, East) -> (..., 2) pixel (x right, y down)."""
        d = np.asarray(ne, dtype=float) - self.centre
        return np.stack([0.5 * self.width + d[..., 1] * self.px_per_m,
                         0.5 * self.height - d[..., 0] * self.px_per_m], axis=-1)


def _smooth_edges(img: Image.Image, centres_px: np.ndarray, half_px: int) -> None:
    """Anti-alias the hull markers' edges in place: about each marker, the pixels on an edge take
    the 3 x 3 smoothed image's value. (The frame is drawn without multisampling, which software GL
    pays for on every pixel; the markers are the only geometry with edges on the flat water.)"""
    for x, y in np.round(centres_px).astype(int).tolist():
        box = (max(x - half_px, 0), max(y - half_px, 0), min(x + half_px, img.width), min(y + half_px, img.height))
        if box[0] >= box[2] or box[1] >= box[3]:
            continue  # off the frame
        crop = img.crop(box)
        edges = crop.convert("L").filter(ImageFilter.FIND_EDGES).point(lambda v: 255 if v > EDGE_LEVEL else 0)
        img.paste(crop.filter(ImageFilter.SMOOTH_MORE), box, edges)


def _overlay(img: Image.Image, cam: _Camera, data: VideoData, k: int, k_trail: int) -> None:
    """What the picture needs to explain itself: trails, estimates, labels, time, scale bar,
    north arrow, current, legend."""
    draw = ImageDraw.Draw(img)
    h, w = img.height, img.width
    big_px, small_px = int(0.045 * h), int(0.024 * h)
    line = max(1, h // 360)
    for path in data.paths.values():  # drawn here, not as MuJoCo geoms: crisp, and cheaper to draw
        draw.line([tuple(p) for p in cam.pixel(path)], fill=PATH_RGB, width=max(2, h // 300))
    if data.circle_xy is not None and np.isfinite(data.circle_xy[k]).all():
        ang = np.linspace(0.0, 2 * math.pi, 73)
        ring = data.circle_xy[k] + data.circle_radius_m * np.c_[np.cos(ang), np.sin(ang)]
        draw.line([tuple(p) for p in cam.pixel(ring)], fill=CIRCLE_RGB, width=line)
    for j, name in enumerate(data.names):
        colour = vehicle_colour(j)
        stride = max(1, (k - k_trail) // 120)  # a trail of at most ~120 points
        trail = cam.pixel(data.poses[k_trail:k + 1:stride, j, :2])
        if len(trail) > 1:
            draw.line([tuple(p) for p in trail], fill=colour, width=max(1, h // 360))
        x, y = cam.pixel(data.poses[k, j, :2])
        _text(img, (x + 0.012 * h, y - 0.03 * h), name, small_px, colour)
    auv_cols = [j for j, r in enumerate(data.roles) if r == "auv"]
    for kind, est in data.estimates.items():
        r = 0.006 * h if kind == "ekf" else 0.004 * h
        for i, j in enumerate(auv_cols):
            x, y = cam.pixel(est[k, i])
            colour = vehicle_colour(j)
            if kind == "ekf":
                draw.ellipse((x - r, y - r, x + r, y + r), outline=colour, width=max(1, h // 360))
            else:
                draw.line((x - r, y - r, x + r, y + r), fill=colour, width=max(1, h // 360))
                draw.line((x - r, y + r, x + r, y - r), fill=colour, width=max(1, h // 360))
    draw.text((0.015 * w, 0.015 * h), f"t = {data.t_s[k]:7.1f} s", fill=(255, 255, 255), font=_font(big_px),
              stroke_width=2, stroke_fill=(0, 0, 0))  # new on every frame: drawn, not cached
    length = cam.scale_m  # the scale bar, bottom left
    x0, y0 = 0.03 * w, 0.94 * h
    x1 = x0 + length * cam.px_per_m
    draw.line((x0, y0, x1, y0), fill=(255, 255, 255), width=max(2, h // 240))
    for x in (x0, x1):
        draw.line((x, y0 - 0.012 * h, x, y0 + 0.012 * h), fill=(255, 255, 255), width=max(2, h // 240))
    _text(img, (x0, y0 - 0.05 * h), f"{length:g} m", small_px, (255, 255, 255))
    nx, ny, nl = 0.95 * w, 0.12 * h, 0.06 * h  # the north arrow, top right
    draw.line((nx, ny + nl, nx, ny), fill=(255, 255, 255), width=max(2, h // 240))
    draw.polygon([(nx, ny - 0.01 * h), (nx - 0.012 * h, ny + 0.015 * h), (nx + 0.012 * h, ny + 0.015 * h)],
                 fill=(255, 255, 255))
    _text(img, (nx - 0.012 * h, ny - 0.06 * h), "N", small_px, (255, 255, 255))
    vc = data.current_ned[k]  # the current, bottom right: 0.1 m/s draws 6 % of h, capped at 10 %
    speed = float(np.hypot(*vc))
    cx, cy = 0.9 * w, 0.86 * h
    if speed > 1e-6:
        length = min(speed / 0.1 * 0.06 * h, 0.10 * h)
        ux, uy = vc[1] / speed, -vc[0] / speed  # East right, North up
        tip = (cx + length * ux, cy + length * uy)
        head = 0.018 * h
        draw.line((cx, cy, *tip), fill=CURRENT_RGB, width=max(2, h // 240))
        draw.polygon([tip, (tip[0] - head * (ux - 0.5 * uy), tip[1] - head * (uy + 0.5 * ux)),
                      (tip[0] - head * (ux + 0.5 * uy), tip[1] - head * (uy - 0.5 * ux))], fill=CURRENT_RGB)
    _text(img, (cx - 0.08 * w, cy + 0.05 * h), f"current {speed:.2f} m/s", small_px, CURRENT_RGB)
    ly = 0.075 * h  # the legend, under the time
    for j, name in enumerate(data.names):
        colour = vehicle_colour(j)
        draw.rectangle((0.015 * w, ly + 0.006 * h, 0.015 * w + 0.02 * h, ly + 0.026 * h), fill=colour)
        _text(img, (0.015 * w + 0.03 * h, ly), f"{name} ({data.roles[j].upper()})", small_px, (255, 255, 255))
        ly += 0.035 * h
    keys = [k for k in ("ekf", "ckf") if k in data.estimates]
    if keys:
        text = "   ".join({"ekf": "o EKF", "ckf": "x CKF"}[k] for k in keys)
        _text(img, (0.015 * w, ly), text, small_px, (255, 255, 255))


def scene_specs(data: VideoData) -> list[VehicleSpec]:
    """The MJCF specs of the video's hulls: AUVs at AUV_DEPTH_M, ASVs at the surface (their poses
    are set per frame)."""
    return [VehicleSpec(n, r, AUV_DEPTH_M if r == "auv" else 0.0) for n, r in zip(data.names, data.roles, strict=True)]


class _FrameDrawer:
    """The renderer of a run's frames: the MuJoCo scene of its vehicles seen by an orthographic
    camera straight down that follows the formation, on flat water with a metric grid, the hulls
    and the overlay."""

    def __init__(self, data: VideoData, width: int, height: int, trail_s: float) -> None:
        self.data, self.width, self.height = data, width, height
        self.model = build_scene(scene_specs(data)).model
        self.model.vis.global_.offwidth, self.model.vis.global_.offheight = max(width, 64), max(height, 64)
        self.model.vis.quality.offsamples = VIDEO_SAMPLES
        water = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "water_surface")
        mat = self.model.geom_matid[water]  # flat, opaque, matte
        self.model.mat_rgba[mat] = WATER_RGBA
        self.model.mat_specular[mat] = self.model.mat_shininess[mat] = self.model.mat_reflectance[mat] = 0.0
        self.option = mujoco.MjvOption()
        seabed = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "seabed")
        self.option.geomgroup[self.model.geom_group[seabed]] = 0  # hidden under opaque water
        for group in {int(g) for g, body in zip(self.model.geom_group, self.model.geom_bodyid, strict=True) if body}:
            self.option.geomgroup[group] = 0  # the vehicles' own geoms: under their markers (or the water)
        self.model.geom_size[water, :2] = 0.0  # drawn without edges: the view may leave the 500 m square
        self.mj = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.mj)  # the water's pose, once: the vehicles' geoms are hidden
        self.renderer = mujoco.Renderer(self.model, height, width, max_geom=2000)
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.cam.elevation, self.cam.azimuth = -90.0, 90.0
        self.cam.orthographic = 1
        pos_all = data.poses[:, :, :2].reshape(-1, 2)
        self.spread = float(np.ptp(pos_all, axis=0).max()) if len(pos_all) else 10.0
        self.trail_steps = int(round(trail_s / (data.t_s[1] - data.t_s[0])))
        self.colours = [np.array([*(np.array(vehicle_colour(j)) / 255.0), 0.95], dtype=np.float32)
                        for j in range(len(data.names))]

    def _view(self, k: int) -> _Camera:
        """The frame's view: centred on the formation (and the moving circle), 1.2 times its
        extent plus 20 m across the height, at least 30 m and a quarter of the run's spread."""
        data, pts = self.data, self.data.poses[k, :, :2]
        if data.circle_xy is not None and np.isfinite(data.circle_xy[k]).all():
            pts = np.vstack([pts, data.circle_xy[k] + data.circle_radius_m * np.array([[1, 1], [-1, -1]])])
        centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        extent = max(float(np.ptp(pts, axis=0).max()) + 20.0, 0.25 * self.spread, 30.0)
        return _Camera(centre, extent, self.width, self.height)

    def _add_grid(self, scn: mujoco.MjvScene, view: _Camera) -> None:
        """Grid lines every scale-bar length, fixed to the ground, under the hulls."""
        spacing = view.scale_m
        half_n, half_e = 0.5 * view.height / view.px_per_m, 0.5 * view.width / view.px_per_m
        north, east = view.centre
        n_lines = np.arange(math.floor((north - half_n) / spacing), math.ceil((north + half_n) / spacing) + 1)
        e_lines = np.arange(math.floor((east - half_e) / spacing), math.ceil((east + half_e) / spacing) + 1)
        for n in n_lines * spacing:
            a, b = (frames.ned_to_world(np.array([n, e, -GRID_Z_M])) for e in (east - half_e, east + half_e))
            _add_connector(scn, mujoco.mjtGeom.mjGEOM_LINE, a, b, 1.0, GRID_RGBA)
        for e in e_lines * spacing:
            a, b = (frames.ned_to_world(np.array([n, e, -GRID_Z_M])) for n in (north - half_n, north + half_n))
            _add_connector(scn, mujoco.mjtGeom.mjGEOM_LINE, a, b, 1.0, GRID_RGBA)

    def frame(self, k: int) -> np.ndarray:
        """(H, W, 3) uint8 frame of step k."""
        data, poses, cam = self.data, self.data.poses, self.cam
        view = self._view(k)
        cam.lookat[:] = frames.ned_to_world(np.array([view.centre[0], view.centre[1], 0.0]))
        cam.distance = CAMERA_HEIGHT_M
        self.model.vis.global_.fovy = view.view_height_m  # an orthographic camera's height [m]
        self.renderer.update_scene(self.mj, camera=cam, scene_option=self.option)
        scn = self.renderer.scene
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                     mujoco.mjtRndFlag.mjRND_SKYBOX, mujoco.mjtRndFlag.mjRND_FOG, mujoco.mjtRndFlag.mjRND_HAZE):
            scn.flags[flag] = 0  # none shows from straight above over opaque water
        marker_m = MARKER_PER_EXTENT * view.extent_m
        for j, role in enumerate(data.roles):
            z = AUV_MARKER_Z_M if role == "auv" else ASV_MARKER_Z_M
            c = frames.ned_to_world(np.array([poses[k, j, 0], poses[k, j, 1], -z]))
            _add_hull_marker(scn, c, float(poses[k, j, 2]), marker_m, self.colours[j])
        self._add_grid(scn, view)  # after the markers: a full scene drops grid lines, not hulls
        img = Image.fromarray(self.renderer.render())
        # a box of 0.6 marker lengths about each centre holds the marker (0.5 of it) and its thrusters
        _smooth_edges(img, view.pixel(poses[k, :, :2]), int(0.6 * marker_m * view.px_per_m) + 4)
        self.last_view = view
        _overlay(img, view, data, k, max(0, k - self.trail_steps))
        return np.ascontiguousarray(np.asarray(img))

    def close(self) -> None:
        """Free the renderer."""
        self.renderer.close()


#: The most processes that draw a video's frames (beside the encoder's): two cores drew the main
#: job's 900 frames 1.5x as fast with two as with one (``python -m medusa_sim.benchmarks video``).
MAX_VIDEO_WORKERS = 4
#: The longest video, the highest frame rate and the largest frame a command may ask for (an
#: hour at 60 frames/s in 8K is already 216 000 frames: bounds that stop a typo, not a use).
MAX_VIDEO_S, MAX_FPS, MAX_SIZE_PX = 3600.0, 120, (7680, 4320)
#: Frames in flight per worker (drawn and waiting for the encoder): bounds the memory to a few
#: frames (2.7 MB each at 1280 x 720) whatever the encoder's pace.
FRAMES_AHEAD_PER_WORKER = 3
#: The most memory the workers' copies of a run's video data may take together [bytes]: each
#: worker holds one (a 100 000 s run at 10 Hz with filters holds about 0.25 GB), so long runs get
#: fewer workers.
MAX_WORKER_COPIES_BYTES = 2**30

_worker_drawer: _FrameDrawer | None = None


def default_workers() -> int:
    """One drawing process per core this process may use, at most MAX_VIDEO_WORKERS."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, MAX_VIDEO_WORKERS))


def _start_worker(data: VideoData, width: int, height: int, trail_s: float, parent_pid: int) -> None:
    """A drawing process's own renderer (its own GL context), on one rasterizer thread: the
    processes are the parallelism (llvmpipe's threads drew one frame no faster on two cores).
    It dies with the process that started it (:func:`medusa_sim.vehicle.workers.die_with_parent`)."""
    from medusa_sim.vehicle.workers import die_with_parent

    global _worker_drawer
    die_with_parent(parent_pid)
    os.environ.setdefault("LP_NUM_THREADS", "1")
    _worker_drawer = _FrameDrawer(data, width, height, trail_s)


def _draw(k: int) -> bytes:
    """Step k's frame, drawn in a worker, as the encoder's rgb24 bytes."""
    return _worker_drawer.frame(k).tobytes()


def _frames(data: VideoData, idx: list[int], width: int, height: int, trail_s: float, workers: int):
    """The frames of steps ``idx``, in order: drawn here with one worker, else by ``workers``
    processes (spawned: a GL context does not survive a fork) with at most
    FRAMES_AHEAD_PER_WORKER frames each in flight.

    Raises:
        RenderError: a worker died (its own error is in its log lines above).
    """
    if workers <= 1:
        drawer = _FrameDrawer(data, width, height, trail_s)
        try:
            for k in idx:
                yield drawer.frame(k).tobytes()
        finally:
            drawer.close()
        return
    import multiprocessing
    from collections import deque
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    with ProcessPoolExecutor(workers, multiprocessing.get_context("spawn"), initializer=_start_worker,
                             initargs=(data, width, height, trail_s, os.getpid())) as pool:
        pending, ahead = deque(), FRAMES_AHEAD_PER_WORKER * workers
        try:
            for k in idx:
                pending.append(pool.submit(_draw, k))
                if len(pending) >= ahead:
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        except BrokenProcessPool as exc:
            raise RenderError(
                f"video: a drawing process died ({exc}); its own error is printed above. A script that "
                "renders with workers > 1 needs `if __name__ == '__main__':` around its top level "
                "(the workers are spawned and import it again); workers=1 draws in this process") from None
        finally:
            for f in pending:
                f.cancel()


def render(data: VideoData, out_path: Path, width: int = 1280, height: int = 720, fps: int = 15,
           video_s: float = 60.0, trail_s: float = 60.0, workers: int = 1) -> int:
    """Render a run to an MP4, the frames encoded by ffmpeg (its own process) as they come.

    Args:
        data: what the video draws (:func:`video_data`, or a run folder's via :func:`render_dir`).
        out_path: the MP4 to write.
        width: frame width [px].
        height: frame height [px].
        fps: frames per second of the video.
        video_s: its length [s] (the run is time-lapsed to it).
        trail_s: the trails' length [s of the run].
        workers: processes that draw the frames (1: this one; :func:`default_workers` is what
            the command line uses); fewer when their copies of ``data`` would exceed
            MAX_WORKER_COPIES_BYTES.

    Returns:
        The number of frames written.

    Raises:
        ConfigError: a run of fewer than two samples, or workers < 1.
        RenderError: a drawing process died.
    """
    import imageio_ffmpeg

    from medusa_sim.sim.progress import Progress

    t = data.t_s
    if len(t) < 2:
        raise ConfigError("video: the run has fewer than two samples")
    if workers < 1:
        raise ConfigError(f"video: workers = {workers}, at least 1")
    n_frames = max(2, int(round(video_s * fps)))
    idx = np.clip(np.searchsorted(t, np.linspace(t[0], t[-1], n_frames)), 0, len(t) - 1).tolist()
    workers = min(workers, n_frames, max(1, MAX_WORKER_COPIES_BYTES // max(data.nbytes, 1)))
    writer = imageio_ffmpeg.write_frames(str(out_path), (width, height), fps=fps, codec="libx264",
                                         pix_fmt_out="yuv420p", macro_block_size=8, quality=6,
                                         ffmpeg_log_level="error",
                                         output_params=["-preset", X264_PRESET, "-threads", str(X264_THREADS)])
    writer.send(None)
    bar = Progress(n_frames, "rendering", "frames")
    try:
        with contextlib.closing(_frames(data, idx, width, height, trail_s, workers)) as frames_drawn:
            for frame in frames_drawn:
                writer.send(frame)
                bar.step()
    finally:
        bar.close()
        writer.close()
    return n_frames


def render_dir(run_dir: str | os.PathLike, **kw) -> Path:
    """Render the video of a run folder from its trajectory.csv and scenario.json (the run's
    own geometry: paths, moving circle, current, estimates), whatever the scenario's source.

    Raises:
        ConfigError: the folder lacks a run's files or they are malformed.
    """
    from medusa_sim.output.folders import exclusive

    d = Path(run_dir)
    with exclusive(d):  # one writer of the run folder at a time
        data = _read_run_folder(d)
        with staged_folder(d, replace_all=False) as stage:  # the run folder keeps its files
            render(data, stage / "video.mp4", **kw)
    return d / "video.mp4"


def _read_run_folder(d: Path) -> VideoData:
    """What the video of a run folder draws (:func:`render_dir`)."""
    try:
        geo = json.loads((d / "scenario.json").read_text())
        names, roles = list(geo["names"]), list(geo["roles"])
        n = len(names)
        columns = ["t_s", "x_m", "y_m", "psi_rad"]  # read as columns only: memory stays with the arrays
        table = pa_csv.read_csv(d / "trajectory.csv", convert_options=pa_csv.ConvertOptions(include_columns=columns))
        t = table.column("t_s").to_numpy()[::n]
        poses = np.stack([table.column(c).to_numpy() for c in columns[1:]], axis=1).reshape(-1, n, 3)
        circle = geo["circle"]
        data = VideoData(t, poses, names, roles, {k: np.array(v) for k, v in geo["paths"].items()},
                         None if circle is None else np.array(circle["centre_ned"]),
                         0.0 if circle is None else float(circle["radius_m"]), np.array(geo["current_ned"]),
                         {k: np.array(v) for k, v in geo["estimates"].items()})
    except (OSError, ValueError, KeyError, TypeError, pa.ArrowException) as exc:
        raise ConfigError(f"{d}: not a run folder (needs scenario.json and trajectory.csv from `run`): {exc}") from exc
    return data
