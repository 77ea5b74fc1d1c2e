"""Headless Rerun logging of a finished run, in batched columns on the ``sim_time`` timeline.

Open the file with ``rerun DIR/run.rrd`` (the viewer of the rerun-sdk package). The default
blueprint is the thesis dashboard (Fig. 2.4): positions with the paths and the moving circle,
yaw-rate commands, velocities, ETC broadcasts, path progression gamma and formation
coordination; in dynamic mode also thrusts, sideslip and inner-loop tracking errors.

Entities (NED quantities in SI units):
- ``world/paths/NAME`` (static line strips) and ``world/vehicles/NAME`` (points); 2D views are
  drawn East to the right and North up, so a point is logged at (East, -North) (Rerun's 2D y
  axis points down);
- ``world/circle``: the moving circle's centre;
- ``vehicles/NAME/{x_m, y_m, psi_rad, gamma, pf_error_m, surge_cmd_mps, yaw_rate_cmd_radps,
  speed_mps}`` scalars; dynamic: ``thrust_port_n``, ``thrust_stbd_n``, ``sideslip_rad``,
  ``surge_error_mps``, ``yaw_rate_error_radps``;
- ``etc/NETWORK/NAME``: 1 at each broadcast; ``formation/{circle, elected}``: the gammas of CMFC.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from controllers.interface import Role
from medusa_sim.output.metrics import sideslip
from medusa_sim.sim.loop import Mode, RunResult


def _display(north: np.ndarray, east: np.ndarray) -> np.ndarray:
    return np.stack([east, -north], axis=-1)


def blueprint(dynamic: bool) -> rrb.Blueprint:
    """The default layout."""
    plots = [
        rrb.TimeSeriesView(origin="/", contents="/vehicles/*/yaw_rate_cmd_radps", name="Yaw-rate commands"),
        rrb.TimeSeriesView(origin="/", contents="/vehicles/*/speed_mps", name="Velocities"),
        rrb.TimeSeriesView(origin="/etc", name="ETC broadcasts"),
        rrb.TimeSeriesView(origin="/", contents="/vehicles/*/gamma", name="Path progression (gamma)"),
        rrb.TimeSeriesView(origin="/formation", name="Formation coordination"),
        rrb.TimeSeriesView(origin="/", contents="/vehicles/*/pf_error_m", name="PF error"),
    ]
    if dynamic:
        plots += [
            rrb.TimeSeriesView(origin="/", contents=["/vehicles/*/thrust_port_n", "/vehicles/*/thrust_stbd_n"],
                               name="Thrusts"),
            rrb.TimeSeriesView(origin="/", contents="/vehicles/*/sideslip_rad", name="Sideslip"),
            rrb.TimeSeriesView(origin="/", contents=["/vehicles/*/surge_error_mps",
                                                     "/vehicles/*/yaw_rate_error_radps"],
                               name="Inner-loop tracking errors"),
        ]
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Spatial2DView(origin="/world", name="Vehicle positions (N up, E right)"),
                       rrb.Grid(*plots), column_shares=[2, 3]),
        collapse_panels=True)


def write_rrd(res: RunResult, path: str | os.PathLike) -> Path:
    """Log a run to an .rrd file (no viewer is spawned).

    Args:
        res: the run.
        path: output file.

    Returns:
        The path written.
    """
    path = Path(path)
    s = res.scenario.formation
    dynamic = res.mode is Mode.DYNAMIC
    rid = f"{res.scenario.name}-{res.mode.value}-seed{s.seed}"
    rec = rr.RecordingStream("medusa-sim", recording_id=rid)
    rec.save(str(path))
    t = rr.TimeColumn("sim_time", duration=res.t_s)
    n = len(res.vehicles)
    for name, p in zip(res.names, res.paths, strict=True):
        if p is not None:
            pts = p.sample(400)
            rec.log(f"world/paths/{name}", rr.LineStrips2D([_display(pts[:, 0], pts[:, 1])]), static=True)
    pose = res.pose_ned
    gamma = res.control.get("gamma", np.full((len(res.t_s), n), np.nan))
    err = res.control.get("pf_error_m", np.full((len(res.t_s), n), np.nan))
    u_cmd, w_cmd = res.surge_cmd_mps, res.yaw_rate_cmd_radps
    speed = res.nu_r_body[..., 0]
    slip = sideslip(res)
    for j, name in enumerate(res.names):
        colour = [255, 170, 30] if res.vehicles[j].role is Role.ASV else [40, 140, 255]
        rec.send_columns(f"world/vehicles/{name}", indexes=[t],
                         columns=rr.Points2D.columns(positions=_display(pose[:, j, 0], pose[:, j, 1])))
        rec.log(f"world/vehicles/{name}", rr.Points2D.from_fields(colors=[colour], radii=[1.0]), static=True)
        scalars = {"x_m": pose[:, j, 0], "y_m": pose[:, j, 1], "psi_rad": pose[:, j, 2], "gamma": gamma[:, j],
                   "pf_error_m": err[:, j], "surge_cmd_mps": u_cmd[:, j], "yaw_rate_cmd_radps": w_cmd[:, j],
                   "speed_mps": speed[:, j]}
        if dynamic:
            scalars.update({"thrust_port_n": res.thrust_n[:, j, 0], "thrust_stbd_n": res.thrust_n[:, j, 1],
                            "sideslip_rad": slip[:, j], "surge_error_mps": u_cmd[:, j] - res.nu_r_body[:, j, 0],
                            "yaw_rate_error_radps": res.yaw_rate_ref_radps[:, j] - res.nu_r_body[:, j, 2]})
        for key, values in scalars.items():
            rec.send_columns(f"vehicles/{name}/{key}", indexes=[t], columns=rr.Scalars.columns(scalars=values))
    if "broadcasts_auv" in res.control:  # the formation controller's telemetry
        auv, asv = s.vehicle_names()
        c = res.control
        for net, fired, members in (("auv", c["broadcasts_auv"], auv), ("asv", c.get("broadcasts_asv"), asv),
                                    ("cmfc", c["broadcasts_cmfc"], ["circle", auv[s.frame_auv]])):
            if fired is None:
                continue
            for j, name in enumerate(members):
                k = np.flatnonzero(fired[:, j])
                if k.size:
                    rec.send_columns(f"etc/{net}/{name}", indexes=[rr.TimeColumn("sim_time", duration=res.t_s[k])],
                                     columns=rr.Scalars.columns(scalars=np.full(k.size, 1.0 + 0.1 * j)))
        if s.cmfc is not None:
            rec.send_columns("formation/circle", indexes=[t], columns=rr.Scalars.columns(scalars=c["circle_gamma"]))
            rec.send_columns("formation/elected", indexes=[t],
                             columns=rr.Scalars.columns(scalars=c["gamma"][:, s.frame_auv]))
        if len(asv):
            fxy = c["frame_xy"]
            rec.send_columns("world/circle", indexes=[t],
                             columns=rr.Points2D.columns(positions=_display(fxy[:, 0], fxy[:, 1])))
            rec.log("world/circle", rr.Points2D.from_fields(radii=[s.asv_radius], colors=[[255, 255, 255, 40]]),
                    static=True)
    rec.send_blueprint(blueprint(dynamic))
    rec.flush()
    del rec
    return path
