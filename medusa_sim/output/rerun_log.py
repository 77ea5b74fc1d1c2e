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

from medusa_sim.output.metrics import sideslip
from medusa_sim.sim.runner import RunResult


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
    r, s = res.run, res.run.setup
    rid = f"{s.name}-{res.mode}-seed{s.seed}"
    rec = rr.RecordingStream("medusa-sim", recording_id=rid)
    rec.save(str(path))
    t = rr.TimeColumn("sim_time", duration=r.t)
    auv, asv = s.vehicle_names()
    for name, p in zip(auv, s.auv_paths, strict=True):
        pts = p.sample(400)
        rec.log(f"world/paths/{name}", rr.LineStrips2D([_display(pts[:, 0], pts[:, 1])]), static=True)
    pose, gamma, err = r.all_vehicles("pose"), r.all_vehicles("gamma"), r.all_vehicles("pf_error")
    u_cmd, w_cmd = r.all_vehicles("speed"), r.all_vehicles("omega")
    speed = res.dynamic.nu_r[..., 0] if res.dynamic is not None else u_cmd
    slip = sideslip(res)
    for j, name in enumerate(res.names):
        colour = [255, 170, 30] if j >= len(auv) else [40, 140, 255]
        rec.send_columns(f"world/vehicles/{name}", indexes=[t],
                         columns=rr.Points2D.columns(positions=_display(pose[:, j, 0], pose[:, j, 1])))
        rec.log(f"world/vehicles/{name}", rr.Points2D.from_fields(colors=[colour], radii=[1.0]), static=True)
        scalars = {"x_m": pose[:, j, 0], "y_m": pose[:, j, 1], "psi_rad": pose[:, j, 2], "gamma": gamma[:, j],
                   "pf_error_m": err[:, j], "surge_cmd_mps": u_cmd[:, j], "yaw_rate_cmd_radps": w_cmd[:, j],
                   "speed_mps": speed[:, j]}
        if res.dynamic is not None:
            d = res.dynamic
            scalars.update({"thrust_port_n": d.thrust[:, j, 0], "thrust_stbd_n": d.thrust[:, j, 1],
                            "sideslip_rad": slip[:, j], "surge_error_mps": u_cmd[:, j] - d.nu_r[:, j, 0],
                            "yaw_rate_error_radps": d.r_ref[:, j] - d.nu_r[:, j, 2]})
        for key, values in scalars.items():
            rec.send_columns(f"vehicles/{name}/{key}", indexes=[t], columns=rr.Scalars.columns(scalars=values))
    for net, fired, members in (("auv", r.broadcasts_auv, auv), ("asv", r.broadcasts_asv, asv),
                                ("cmfc", r.broadcasts_cmfc, ["circle", auv[s.frame_auv]])):
        for j, name in enumerate(members):
            k = np.flatnonzero(fired[:, j])
            if k.size:
                rec.send_columns(f"etc/{net}/{name}", indexes=[rr.TimeColumn("sim_time", duration=r.t[k])],
                                 columns=rr.Scalars.columns(scalars=np.full(k.size, 1.0 + 0.1 * j)))
    if s.cmfc is not None:
        rec.send_columns("formation/circle", indexes=[t], columns=rr.Scalars.columns(scalars=r.circle_gamma))
        rec.send_columns("formation/elected", indexes=[t],
                         columns=rr.Scalars.columns(scalars=r.auv_gamma[:, s.frame_auv]))
    if len(asv):
        rec.send_columns("world/circle", indexes=[t],
                         columns=rr.Points2D.columns(positions=_display(r.frame_xy[:, 0], r.frame_xy[:, 1])))
        rec.log("world/circle", rr.Points2D.from_fields(radii=[s.asv_radius], colors=[[255, 255, 255, 40]]),
                static=True)
    rec.send_blueprint(blueprint(res.dynamic is not None))
    rec.flush()
    del rec
    return path
