"""Benchmark (not a test): frames per second of the video renderer, against bare MuJoCo drawing.

Run: ``python -m medusa_sim.benchmarks video [--frames 900] [--size 1280x720]``. Renders the README
main job's run (dynamic ``cmfc_filters``, 1000 s) to an MP4 with every decoration and overlay,
drawn in one process and in the default number of worker processes, and times, on the same
scene and frame size, ``mujoco.Renderer`` drawing the bare scene as ``scene.xml`` has it (a
perspective camera, the translucent surface over the checkered seabed, the sky, 4x MSAA) with
shadows and reflections and without them (on at most 120 frames: a steady rate). Prints frames
per second and the video's ratio to the bare draw without shadows; compare ratios, not seconds
(these machines are noisy). An earlier renderer drew 0.52x that bare draw (8.5 against 16.2
frames/s on two cores, 10.5 frames/s for the main job's video). The video's rate includes
starting its workers (about a second).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from medusa_sim.benchmarks import run_benchmark
from medusa_sim.output.video import default_workers, render, scene_specs, video_data
from medusa_sim.sim.run_settings import CurrentSetup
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


def main(argv: list[str] | None = None) -> dict:
    """Print the table (module docstring); return its figures."""
    p = argparse.ArgumentParser(prog="python -m medusa_sim.benchmarks video", description=__doc__)
    p.add_argument("--frames", type=int, default=900, help="video frames (the README's video: 900) [900]")
    p.add_argument("--size", default="1280x720")
    args = p.parse_args(argv)
    width, height = (int(v) for v in args.size.split("x"))
    sc = get("cmfc_filters").with_overrides(current=CurrentSetup(speed_mps=0.05, direction_deg=45.0))
    data = video_data(simulate(sc, "dynamic"))
    with_shadows = bare_fps(data, width, height, min(args.frames, 120), shadows=True)
    without = bare_fps(data, width, height, min(args.frames, 120), shadows=False)
    fps = {}
    workers = default_workers()
    for label, n in (("one process", 1), ("worker processes", workers)):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            render(data, Path(tmp) / "v.mp4", width=width, height=height, fps=15, video_s=args.frames / 15.0,
                   workers=n)
            fps[label] = args.frames / (time.perf_counter() - t0)
    print(f"{width}x{height}, {args.frames} frames of the main job (the README's video: 900), {os.cpu_count()} cores")
    print(f"  mujoco.Renderer, bare scene, shadows and reflections: {with_shadows:6.1f} frames/s")
    print(f"  mujoco.Renderer, bare scene, without them:            {without:6.1f} frames/s")
    for label, value in fps.items():
        n = 1 if label == "one process" else workers
        print(f"  medusa-sim video, {n} drawing process(es), H.264:    {value:6.1f} frames/s "
              f"({value / without:.2f}x the bare draw; an earlier renderer: 0.52x)")
    best = max(fps.values())
    print(f"  the main job's 900 frames in about {900 / best:.0f} s; {best / 10.5:.1f}x the earlier 10.5 frames/s "
          "(target 3x)")
    return {"size": args.size, "frames": args.frames, "bare_fps_shadows": with_shadows, "bare_fps": without,
            "video_fps": {("1" if label == "one process" else str(workers)): v for label, v in fps.items()}}


if __name__ == "__main__":  # the guard the spawned drawing processes need
    raise SystemExit(run_benchmark("video", sys.argv[1:]))
