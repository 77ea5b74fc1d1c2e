"""Headless Rerun logging of a finished run, in batched columns on the ``sim_time`` timeline.

Open the file with ``rerun DIR/run.rrd`` (the viewer of the rerun-sdk package). The default
blueprint is the thesis dashboard (Fig. 2.4) and more: the 2D picture beside a grid of plots, each
plot a view whose origin is one quantity's subtree (``/plots/QUANTITY``, contents ``$origin/**``,
the only wildcard Rerun's queries support), so every view holds what was logged for every
vehicle. Time-series views show the whole run.

Entities (NED quantities in SI units; 2D views are drawn East to the right and North up, so a
point is logged at (East, -North), Rerun's 2D y axis pointing down). Each vehicle has one colour
(:func:`medusa_sim.output.colours.vehicle_colour`, the plots' and the video's too):

- ``world/paths/NAME``: reference paths (static line strips);
- ``world/vehicles/NAME``: positions (labelled points), ``world/headings/NAME``: an arrow along
  the heading, ``world/trails/NAME``: the last ``TRAIL_S`` of the path (once a second);
- ``world/circle``: the trackers' moving circle (a line strip, once a second);
- ``world/current``: the current as an arrow at the scene's corner, labelled with its speed;
- ``world/ekf/NAME``, ``world/ckf/NAME``: the filters' estimates (points);
  ``world/ekf_ellipse/NAME``, ``world/ckf_ellipse/NAME``: their 2-sigma position ellipses (once
  a second); ``world/ranges/ASV``: at each range instant, lines from the ranging ASV to each
  AUV's EKF estimate (cleared 0.5 s later);
- ``plots/cross_track/NAME``, ``plots/pf_error/NAME``, ``plots/yaw_rate/NAME/{actual, command}``,
  ``plots/surge/NAME/{actual, command}``, ``plots/gamma/NAME``, ``plots/coordination/NETWORK``,
  ``plots/broadcasts/NETWORK/NAME`` (1 at each broadcast), ``plots/filter_error/{ekf, ckf}/NAME``;
  dynamic: ``plots/thrust/NAME/{port, stbd}``, ``plots/sideslip/NAME``,
  ``plots/inner_loop_error/NAME/{surge, yaw_rate}``;
- ``plots/telemetry/CHANNEL/NAME``: the telemetry channels the controller or a plug-in law
  declared (:mod:`controllers.interface`), one line per channel and vehicle in one "Telemetry"
  view, each named with its unit;
- ``vehicles/NAME/{x_m, y_m, psi_rad}``: the raw pose (in no view).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from medusa_sim.output.colours import NETWORK_COLOURS, vehicle_colour
from medusa_sim.output.metrics import cross_track_series, filter_errors, network_coordination, pf_errors, sideslip
from medusa_sim.sim.loop import Mode, RunResult
from medusa_sim.sim.sensors import range_every_steps

#: How much recent path a trail shows [s], and how often trails, the circle and ellipses are
#: logged [s].
TRAIL_S = 60.0
SLOW_PERIOD_S = 1.0
#: Heading arrows: at least this long [m], and this fraction of the 2D view's span (so that
#: they read on a 200 m scene as on a 20 m one).
HEADING_ARROW_M = 3.0
HEADING_ARROW_SHARE = 0.03
#: Columns of the plots' grid.
GRID_COLUMNS = 3
#: Points of a drawn circle or ellipse.
CIRCLE_POINTS = 48

#: Broadcast events' heights per network in their plot, and the networks' colours.
NET_LEVEL = {"auv": 1.0, "asv": 2.0, "cmfc": 3.0}
#: The moving circle's colour (mid-grey: seen on the viewer's light and dark themes alike).
CIRCLE_COLOUR = [120, 120, 120, 200]

#: The plots of every run: (origin under /plots, title).
PLOTS = (("cross_track", "Cross-track error [m]"), ("pf_error", "Virtual-target (PF) error [m]"),
         ("yaw_rate", "Yaw rate and its command [rad/s]"), ("surge", "Surge and its command [m/s]"),
         ("gamma", "Path progression gamma"), ("coordination", "Coordination error [gamma units]"),
         ("broadcasts", "Broadcasts (events)"), ("filter_error", "Filter position error [m]"))
#: The plots of dynamic runs only.
DYNAMIC_PLOTS = (("thrust", "Thrusts [N]"), ("sideslip", "Sideslip [rad]"),
                 ("inner_loop_error", "Inner-loop tracking errors"))
#: The plot of the channels a controller or law declares (last in the grid, after the run's).
TELEMETRY_PLOTS = (("telemetry", "Telemetry (the controller's channels)"),)


def _display(north: np.ndarray, east: np.ndarray) -> np.ndarray:
    return np.stack([east, -north], axis=-1)


def scene_bounds(res: RunResult, pad: float = 0.12) -> tuple[list[float], list[float]]:
    """The 2D view's (x, y) ranges in display coordinates: the reference paths, the moving
    circle's last position and the vehicles' last positions, padded (the approach from far
    starts stays off-screen; zoom out to see it)."""
    pts = [p.sample(200) for p in res.paths if p is not None] + [res.pose_ned[-1, :, :2]]
    c, setup = res.control, res.scenario.formation
    if len(setup.asv) and c.frame_xy is not None:
        pts.append(c.frame_xy[-1] + setup.trackers.radius_m * np.array([[1, 1], [-1, -1]]))
    xy = _display(*np.concatenate(pts).T)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    margin = pad * float(np.max(hi - lo)) + 5.0
    return [float(lo[0] - margin), float(hi[0] + margin)], [float(lo[1] - margin), float(hi[1] + margin)]


def blueprint(dynamic: bool, plots: list[tuple[str, str]] | None = None,
              bounds: tuple[list[float], list[float]] | None = None) -> rrb.Blueprint:
    """The default layout: the 2D picture (within ``bounds``, display x and y ranges) beside a
    grid of time series, one per quantity."""
    plots = list(PLOTS + (DYNAMIC_PLOTS if dynamic else ())) if plots is None else plots
    whole_run = rrb.VisibleTimeRange("sim_time", start=rrb.TimeRangeBoundary.infinite(),
                                     end=rrb.TimeRangeBoundary.infinite())
    whole_axis = rrb.TimeAxis(view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                                       end=rrb.TimeRangeBoundary.infinite()))
    views = [rrb.TimeSeriesView(origin=f"/plots/{key}", name=title, time_ranges=whole_run, axis_x=whole_axis,
                                plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.RightTop))
             for key, title in plots]
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Spatial2DView(origin="/world", name="Vehicles (N up, E right)",
                                         visual_bounds=None if bounds is None else rrb.VisualBounds2D(
                                             x_range=bounds[0], y_range=bounds[1])),
                       rrb.Grid(*views, grid_columns=GRID_COLUMNS), column_shares=[2, 3]),
        collapse_panels=True)


#: Control steps sent to Rerun at a time: its memory grows with what one call hands it, so a
#: series goes in chunks (measured: 34 series of 100 000 steps took 136 MB in single calls, 25 MB
#: in chunks of 10 000 with a flush after each series).
RRD_CHUNK_STEPS = 10_000


#: Line strips (trails, circles, ellipses: tens of points each) sent at a time.
RRD_CHUNK_STRIPS = 200


def _send(rec: rr.RecordingStream, path: str, t_s: np.ndarray, columns, chunk: int = RRD_CHUNK_STEPS) -> None:
    """Send a time series in chunks, then flush.

    Args:
        rec: the recording.
        path: the entity.
        t_s: (K,) its times [s].
        columns: a function of a slice of the K steps giving that chunk's component columns.
        chunk: instants per call.
    """
    for k0 in range(0, len(t_s), chunk):
        window = slice(k0, k0 + chunk)
        rec.send_columns(path, indexes=[rr.TimeColumn("sim_time", duration=t_s[window])], columns=columns(window))
    rec.flush()


def _strips(strips: list[np.ndarray]):
    """Line-strip columns of one strip per instant."""
    return rr.LineStrips2D.columns(strips=strips).partition([1] * len(strips))


def _scalars(rec: rr.RecordingStream, t_s: np.ndarray, path: str, values: np.ndarray,
             colour: list[int] | None = None, width: float = 1.5) -> None:
    """A scalar series, drawn as a line of the given colour (Rerun's own palette without one)."""
    values = np.asarray(values, dtype=float)
    _send(rec, path, t_s, lambda w: rr.Scalars.columns(scalars=values[w]))
    if colour is not None:
        rec.log(path, rr.SeriesLines(colors=[colour], widths=[width]), static=True)


def _ellipse(centre_ne: np.ndarray, cov_ne: np.ndarray, k_sigma: float = 2.0) -> np.ndarray:
    """Display points of the k-sigma ellipse of a 2x2 NED position covariance."""
    w, v = np.linalg.eigh(0.5 * (cov_ne + cov_ne.T))
    a = np.linspace(0.0, 2 * math.pi, CIRCLE_POINTS)
    unit = np.stack([np.cos(a), np.sin(a)], axis=1) * (k_sigma * np.sqrt(np.maximum(w, 0.0)))
    pts = centre_ne + unit @ v.T
    return _display(pts[:, 0], pts[:, 1])


def _log_world(rec: rr.RecordingStream, res: RunResult, t: np.ndarray, slow: np.ndarray) -> None:
    """The 2D picture: paths, vehicles with headings and trails, circle, current."""
    pose = res.pose_ned
    trail_steps = max(1, int(round(TRAIL_S / res.dt_s))) if len(res.t_s) > 1 else 1
    (x_lo, x_hi), (y_lo, y_hi) = scene_bounds(res)
    arrow_m = max(HEADING_ARROW_M, HEADING_ARROW_SHARE * max(x_hi - x_lo, y_hi - y_lo))
    stride = max(1, int(round(SLOW_PERIOD_S / res.dt_s))) if len(res.t_s) > 1 else 1
    for j, (name, p) in enumerate(zip(res.names, res.paths, strict=True)):
        colour = list(vehicle_colour(j))
        if p is not None:
            pts = p.sample(400)
            rec.log(f"world/paths/{name}", rr.LineStrips2D([_display(pts[:, 0], pts[:, 1])],
                                                           colors=[[*colour, 110]], radii=[0.15]), static=True)
        xy = _display(pose[:, j, 0], pose[:, j, 1])
        _send(rec, f"world/vehicles/{name}", t, lambda w, xy=xy: rr.Points2D.columns(positions=xy[w]))
        rec.log(f"world/vehicles/{name}", rr.Points2D.from_fields(colors=[colour], radii=[rr.Radius.ui_points(6.0)],
                                                                  labels=[name], show_labels=[True]), static=True)
        psi = pose[:, j, 2]
        arrows = arrow_m * np.stack([np.sin(psi), -np.cos(psi)], axis=1)
        _send(rec, f"world/headings/{name}", t,
              lambda w, xy=xy, arrows=arrows: rr.Arrows2D.columns(origins=xy[w], vectors=arrows[w]))
        rec.log(f"world/headings/{name}", rr.Arrows2D.from_fields(colors=[colour], radii=[0.25]), static=True)
        trails = [xy[max(0, k - trail_steps):k + 1:stride] for k in slow]
        _send(rec, f"world/trails/{name}", t[slow], lambda w, trails=trails: _strips(trails[w]), RRD_CHUNK_STRIPS)
        rec.log(f"world/trails/{name}", rr.LineStrips2D.from_fields(colors=[[*colour, 160]], radii=[0.12]),
                static=True)
    c, setup = res.control, res.scenario.formation
    if len(setup.asv) and c.frame_xy is not None:
        a = np.linspace(0.0, 2 * math.pi, CIRCLE_POINTS)
        ring = setup.trackers.radius_m * np.stack([np.cos(a), np.sin(a)], axis=1)
        strips = [_display(*(c.frame_xy[k] + ring).T) for k in slow]
        _send(rec, "world/circle", t[slow], lambda w: _strips(strips[w]), RRD_CHUNK_STRIPS)
        rec.log("world/circle", rr.LineStrips2D.from_fields(colors=[CIRCLE_COLOUR], radii=[0.15],
                                                            labels=["moving circle"]), static=True)
    current = res.current_ned[slow]
    (x_lo, x_hi), (y_lo, y_hi) = scene_bounds(res)
    corner = np.array([x_lo + 0.08 * (x_hi - x_lo), y_lo + 0.12 * (y_hi - y_lo)])  # top left, inside
    speed = np.hypot(current[:, 0], current[:, 1])
    scale = 10.0 / max(float(np.max(speed)), 0.05)  # the largest current draws 10 m long
    origins = np.repeat(corner[None, :], len(slow), axis=0)
    vectors = scale * _display(current[:, 0], current[:, 1])
    labels = [f"current {v:.2f} m/s" for v in speed]
    _send(rec, "world/current", t[slow],
          lambda w: rr.Arrows2D.columns(origins=origins[w], vectors=vectors[w], labels=labels[w]))
    rec.log("world/current", rr.Arrows2D.from_fields(colors=[[120, 200, 255]], radii=[0.3], show_labels=[True]),
            static=True)


def _log_filters(rec: rr.RecordingStream, res: RunResult, t: np.ndarray, slow: np.ndarray) -> None:
    """Estimates, 2-sigma ellipses, errors and ranges of the EKFs and CKFs."""
    auv_names = res.scenario.formation.vehicle_names()[0]
    for kind in ("ekf", "ckf"):
        rows = getattr(res.control, kind)
        if rows is None:
            continue
        err = filter_errors(res, kind)
        x = rows[:, :, :4]
        cov = rows[:, :, 4:].reshape(len(res.t_s), -1, 4, 4)[:, :, :2, :2]
        for i, name in enumerate(auv_names):
            colour = list(vehicle_colour(i))
            estimate = _display(x[:, i, 0], x[:, i, 1])
            _send(rec, f"world/{kind}/{name}", t, lambda w, e=estimate: rr.Points2D.columns(positions=e[w]))
            shade = [int(0.5 * c + (0 if kind == "ekf" else 127)) for c in colour]  # darker EKF, lighter CKF
            rec.log(f"world/{kind}/{name}", rr.Points2D.from_fields(
                colors=[shade], radii=[rr.Radius.ui_points(4.0 if kind == "ekf" else 3.0)]), static=True)
            ellipses = [_ellipse(x[k, i, :2], cov[k, i]) for k in slow]
            _send(rec, f"world/{kind}_ellipse/{name}", t[slow], lambda w, e=ellipses: _strips(e[w]), RRD_CHUNK_STRIPS)
            rec.log(f"world/{kind}_ellipse/{name}",
                    rr.LineStrips2D.from_fields(colors=[[*colour, 140]], radii=[0.08]), static=True)
            _scalars(rec, t, f"plots/filter_error/{kind}/{name}", err[:, i], colour, 1.5 if kind == "ekf" else 0.8)
    ekf = res.control.ekf
    sensors = res.scenario.sensors
    if ekf is None or not sensors.ranges:
        return
    every = range_every_steps(sensors, res.dt_s)
    instants = np.arange(every, len(res.t_s), every)
    asv_rows = [j for j, v in enumerate(res.vehicles) if v.role.value == "asv"]
    for a in sensors.ranging_asvs:
        row = asv_rows[a]
        name = res.names[row]
        for k in instants:
            tracker = _display(*res.pose_ned[k, row, :2])
            targets = _display(ekf[k, :, 0], ekf[k, :, 1])
            rec.set_time("sim_time", duration=float(res.t_s[k]))
            rec.log(f"world/ranges/{name}", rr.LineStrips2D([[tracker, p] for p in targets],
                                                            colors=[[255, 255, 0, 120]], radii=[0.06]))
            rec.set_time("sim_time", duration=float(res.t_s[k]) + 0.5)
            rec.log(f"world/ranges/{name}", rr.Clear(recursive=False))


def _log_plots(rec: rr.RecordingStream, res: RunResult, t: np.ndarray) -> None:
    """Every per-vehicle time series, the coordination errors and the broadcasts."""
    n = len(res.vehicles)
    cross = cross_track_series(res)
    gamma = res.control.gamma if res.control.gamma is not None else np.full((len(res.t_s), n), np.nan)
    err = pf_errors(res)
    dynamic = res.mode is Mode.DYNAMIC
    slip = sideslip(res)
    for j, name in enumerate(res.names):
        for key, values in (("x_m", res.pose_ned[:, j, 0]), ("y_m", res.pose_ned[:, j, 1]),
                            ("psi_rad", res.pose_ned[:, j, 2])):
            _scalars(rec, t, f"vehicles/{name}/{key}", values)
        series = {"cross_track": cross[:, j], "pf_error": err[:, j], "gamma": gamma[:, j],
                  "yaw_rate/actual": res.nu_body[:, j, 2], "yaw_rate/command": res.yaw_rate_cmd_radps[:, j],
                  "surge/actual": res.nu_r_body[:, j, 0], "surge/command": res.surge_cmd_mps[:, j]}
        if dynamic:
            series |= {"thrust/port": res.thrust_n[:, j, 0], "thrust/stbd": res.thrust_n[:, j, 1],
                       "sideslip": slip[:, j],
                       "inner_loop_error/surge": res.surge_cmd_mps[:, j] - res.nu_r_body[:, j, 0],
                       "inner_loop_error/yaw_rate": res.yaw_rate_ref_radps[:, j] - res.nu_r_body[:, j, 2]}
        colour = list(vehicle_colour(j))
        for key, values in series.items():
            quantity, _, part = key.partition("/")
            path = f"plots/{quantity}/{name}" + (f"/{part}" if part else "")
            if np.isfinite(values).any():  # a command or second thruster: thinner
                _scalars(rec, t, path, values, colour, 0.8 if part in ("command", "stbd", "yaw_rate") else 1.5)
    c, s = res.control, res.scenario.formation
    if c.broadcasts_auv is None:
        return
    auv, asv = s.vehicle_names()
    nets = {"auv": (c.broadcasts_auv, auv), "asv": (c.broadcasts_asv, asv)}
    if s.cmfc is not None:
        nets["cmfc"] = (c.broadcasts_cmfc, ["circle", auv[s.trackers.frame_auv]])
    for net, (fired, members) in nets.items():
        if fired is None:
            continue
        for j, name in enumerate(members):
            k = np.flatnonzero(fired[:, j])
            if k.size:  # events: markers at a height per sender
                path = f"plots/broadcasts/{net}/{name}"
                level = np.full(k.size, NET_LEVEL[net] + 0.1 * j)
                _send(rec, path, res.t_s[k], lambda w, level=level: rr.Scalars.columns(scalars=level[w]))
                rec.log(path, rr.SeriesPoints(markers=["circle"], marker_sizes=[2.5],
                                              colors=[list(vehicle_colour(res.names.index(name))) if name in res.names
                                                      else CIRCLE_COLOUR[:3]]), static=True)
    for net, values in network_coordination(res).items():
        _scalars(rec, t, f"plots/coordination/{net}", values, list(NETWORK_COLOURS[net]))


#: Line styles of a vehicle's second, third, ... channel in the telemetry view (the first is solid
#: and widest): a vehicle keeps its colour, its channels differ in width.
CHANNEL_WIDTHS = (1.5, 0.8, 2.5, 0.5)


def _log_channels(rec: rr.RecordingStream, res: RunResult, t: np.ndarray) -> None:
    """The declared telemetry channels: one series per channel and vehicle that has it, named
    ``VEHICLE CHANNEL [UNIT]`` in the view's legend."""
    for c, (name, values) in enumerate(res.channels.items()):
        unit = res.channel_units.get(name, "")
        for j, vehicle in enumerate(res.names):
            if not np.isfinite(values[:, j]).any():
                continue
            path = f"plots/telemetry/{name}/{vehicle}"
            _send(rec, path, t, lambda w, v=values[:, j]: rr.Scalars.columns(scalars=v[w]))
            rec.log(path, rr.SeriesLines(colors=[list(vehicle_colour(j))], widths=[CHANNEL_WIDTHS[c % len(
                CHANNEL_WIDTHS)]], names=[f"{vehicle} {name} [{unit}]"]), static=True)


def logged_plots(res: RunResult) -> list[tuple[str, str]]:
    """The plots this run has data for (a view for an empty quantity would be a blank panel)."""
    dynamic = res.mode is Mode.DYNAMIC
    c, s = res.control, res.scenario.formation
    fired = any(rows is not None and np.any(rows) for rows in (c.broadcasts_auv, c.broadcasts_asv, c.broadcasts_cmfc))
    has = {"cross_track": any(p is not None for p in res.paths) or len(s.asv) > 0,
           "pf_error": c.pf_error_m is not None, "yaw_rate": True, "surge": True, "gamma": c.gamma is not None,
           "coordination": bool(network_coordination(res)),
           "broadcasts": c.broadcasts_auv is not None and bool(fired),
           "filter_error": c.ekf is not None,
           "thrust": dynamic, "sideslip": dynamic, "inner_loop_error": dynamic, "telemetry": bool(res.channels)}
    return [(k, title) for k, title in PLOTS + (DYNAMIC_PLOTS if dynamic else ()) + TELEMETRY_PLOTS if has[k]]


def write_rrd(res: RunResult, path: str | os.PathLike) -> Path:
    """Log a run to an .rrd file (no viewer is spawned).

    Args:
        res: the run.
        path: output file.

    Returns:
        The path written.
    """
    path = Path(path)
    rid = f"{res.scenario.name}-{res.mode.value}-seed{res.scenario.run.seed}"
    rec = rr.RecordingStream("medusa-sim", recording_id=rid)
    rec.save(str(path))
    t = res.t_s
    stride = max(1, int(round(SLOW_PERIOD_S / res.dt_s))) if len(res.t_s) > 1 else 1
    slow = np.arange(0, len(res.t_s), stride)
    _log_world(rec, res, t, slow)
    _log_filters(rec, res, t, slow)
    _log_plots(rec, res, t)
    _log_channels(rec, res, t)
    rec.send_blueprint(blueprint(res.mode is Mode.DYNAMIC, logged_plots(res), scene_bounds(res)))
    rec.flush()
    del rec
    return path
