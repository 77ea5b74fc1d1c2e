"""Benchmark (not a test): frames per second of the video renderer, against bare MuJoCo drawing.

Run: ``python -m medusa_sim.bench_video [--frames 60] [--size 1280x720]``. Renders the README
main job's run (dynamic ``cmfc_filters``, 1000 s) to an MP4 with every decoration and overlay, and
times, on the same scene and frame size, ``mujoco.Renderer`` drawing the bare scene with shadows
and reflections and without them (the part no implementation escapes). Prints frames per second
and the renderer's ratio to the bare draw without shadows; compare ratios, not seconds (these
machines are noisy). The README's video (900 frames) takes about frames / fps seconds.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from medusa_sim.output.video import render, scene_specs, video_data
from medusa_sim.sim.config import apply_overrides
from medusa_sim.sim.scenario import simulate
from medusa_sim.sim.scenarios import get
from medusa_sim.vehicle.scene import build_scene


def bare_fps(data, width: int, height: int, frames: int, shadows: bool) -> float:
    """Frames per second of ``mujoco.Renderer`` drawing the run's scene, nothing added."""
    model = build_scene(scene_specs(data)).model
    model.vis.global_.offwidth, model.vis.global_.offheight = width, height
    model.vis.quality.offsamples = 2
    mj = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, height, width)
    cam = mujoco.MjvCamera()
    cam.type, cam.elevation, cam.azimuth, cam.distance = mujoco.mjtCamera.mjCAMERA_FREE, -90.0, 90.0, 120.0
    idx = np.linspace(0, len(data.t_s) - 1, frames).astype(int)
    t0 = time.perf_counter()
    for k in idx:
        mj.qpos[:] = data.poses[k].ravel()
        mujoco.mj_forward(model, mj)
        renderer.update_scene(mj, camera=cam)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(shadows)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = int(shadows)
        renderer.render()
    renderer.close()
    return frames / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    """Command line (module docstring)."""
    p = argparse.ArgumentParser(prog="python -m medusa_sim.bench_video")
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--size", default="1280x720")
    args = p.parse_args(argv)
    width, height = (int(v) for v in args.size.split("x"))
    sc = apply_overrides(get("cmfc_filters"), current={"speed_mps": 0.05, "direction_deg": 45.0})
    data = video_data(simulate(sc, "dynamic"))
    with_shadows = bare_fps(data, width, height, args.frames, shadows=True)
    without = bare_fps(data, width, height, args.frames, shadows=False)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        render(data, Path(tmp) / "v.mp4", width=width, height=height, fps=15, video_s=args.frames / 15.0)
        ours = args.frames / (time.perf_counter() - t0)
    print(f"{width}x{height}, {args.frames} frames of the main job")
    print(f"  mujoco.Renderer, bare scene, shadows and reflections: {with_shadows:6.1f} frames/s")
    print(f"  mujoco.Renderer, bare scene, without them:            {without:6.1f} frames/s")
    print(f"  medusa-sim video (decorations, overlays, H.264):      {ours:6.1f} frames/s "
          f"({ours / without:.2f}x the bare draw; the README's 900 frames in {900 / ours:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
