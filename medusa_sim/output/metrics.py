"""Per-run metrics (``metrics.json``) and the per-vehicle trajectory table (``trajectory.csv``).

metrics.json::

    {"scenario": str, "mode": "kinematic" | "dynamic", "current": {...},
     "vehicles": {NAME: {
         "pf_error_stays_below_0.5m_s": first time after which the distance to the virtual
             target stays below 0.5 m (null if it never does) [s],
         "pf_error_stays_below_0.1m_s": the same for 0.1 m [s],
         "pf_error_rms_last_quarter_m": RMS of that distance over the last quarter [m],
         "max_sideslip_rad": max |atan2(v_r, u_r)| while moving ahead (u_r > 0.1 m/s) (null kinematic),
         "thruster_saturation_fraction": fraction of control steps with a thruster commanded at
             its limit (null kinematic),
         "energy_j": propulsive work int |tau_u u_r| + |tau_r r| dt (null kinematic) [J]}},
     "networks": {"auv" | "asv" | "cmfc": {"broadcasts": {VEHICLE: count},
         "coordination_error_final": max |eps| at the end (gamma units; for cmfc
             gamma_circle - gamma_elected),
         "coordination_error_rms_last_quarter": RMS of max |eps| over the last quarter}},
     "filters": {"ekf/NAME" | "ckf/NAME": {"position_error_rms_m": ..., "position_error_max_m": ...}},
     "run": {"sim_s": ..., "wall_s": ..., "realtime_factor": ..., "control_steps": ...}}

The ASVs' distance is to their virtual target on the moving circle. AUV names are auv0.., ASV
names asv0.. in the scenario's order.
"""

from __future__ import annotations

import math

import numpy as np

from medusa_sim.sim.runner import RunResult

TRAJECTORY_COLUMNS = ("t_s", "vehicle", "x_m", "y_m", "psi_rad", "u_mps", "v_mps", "r_radps",
                      "thrust_port_n", "thrust_stbd_n", "gamma", "surge_cmd_mps", "yaw_rate_cmd_radps")


def _num(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _stays_below(res: RunResult, e: np.ndarray, thr: float) -> float | None:
    t = res.run.settle_time(e, thr)
    return None if math.isinf(t) else t


def _rms_last_quarter(series: np.ndarray) -> float | None:
    return _num(np.sqrt(np.mean(series[3 * len(series) // 4:] ** 2)))


def pf_errors(res: RunResult) -> np.ndarray:
    """(K, N) distance of every vehicle to its virtual target [m], AUVs then ASVs."""
    return res.run.all_vehicles("pf_error")


def sideslip(res: RunResult) -> np.ndarray | None:
    """(K, N) sideslip through the water atan2(v_r, u_r) [rad] while the vehicle moves ahead
    (u_r > 0.1 m/s; NaN otherwise, e.g. at rest in a current), or None (kinematic)."""
    if res.dynamic is None:
        return None
    nu = res.dynamic.nu_r
    slip = np.arctan2(nu[..., 1], nu[..., 0])
    return np.where(nu[..., 0] > 0.1, slip, np.nan)


def compute(res: RunResult) -> dict:
    """The metrics dictionary of a run (see the module docstring)."""
    r, s = res.run, res.run.setup
    t = r.t
    names = res.names
    err = pf_errors(res)
    slip = sideslip(res)
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    vehicles = {}
    for j, name in enumerate(names):
        e = err[:, j]
        v = {"pf_error_stays_below_0.5m_s": _stays_below(res, e, 0.5),
             "pf_error_stays_below_0.1m_s": _stays_below(res, e, 0.1),
             "pf_error_rms_last_quarter_m": _rms_last_quarter(e),
             "max_sideslip_rad": None, "thruster_saturation_fraction": None, "energy_j": None}
        if res.dynamic is not None:
            v["max_sideslip_rad"] = _num(np.nanmax(np.abs(slip[:, j]))) if np.isfinite(slip[:, j]).any() else None
            v["thruster_saturation_fraction"] = float(res.dynamic.saturated[:, j].mean())
            v["energy_j"] = _num(np.nansum(res.dynamic.power_w[:, j]) * dt)
        vehicles[name] = v
    auv, asv = s.vehicle_names()
    networks = {}

    def network(eps_all: np.ndarray, fired: np.ndarray, members: list[str]) -> dict:
        eps = np.abs(eps_all).max(axis=1)
        return {"broadcasts": {m: int(c) for m, c in zip(members, fired.sum(axis=0), strict=True)},
                "coordination_error_final": _num(eps[-1]),
                "coordination_error_rms_last_quarter": _rms_last_quarter(eps)}

    if len(auv) > 1 and s.auv_comm != "none":
        networks["auv"] = network(r.auv_coordination_error(), r.broadcasts_auv, auv)
    if len(asv) > 1:
        networks["asv"] = network(r.asv_coordination_error(), r.broadcasts_asv, asv)
    if s.cmfc is not None:
        eps = (r.circle_gamma - r.auv_gamma[:, s.frame_auv])[:, None]
        networks["cmfc"] = network(eps, r.broadcasts_cmfc, ["circle", auv[s.frame_auv]])
    filters = {}
    for kind, arr in (("ekf", r.ekf_x), ("ckf", r.ckf_x)):
        if np.isnan(arr).all():
            continue
        e = r.ekf_error() if kind == "ekf" else r.ckf_error()
        for i, name in enumerate(auv):
            filters[f"{kind}/{name}"] = {"position_error_rms_m": _num(np.sqrt(np.mean(e[:, i] ** 2))),
                                         "position_error_max_m": _num(np.max(e[:, i]))}
    sim_s = float(t[-1] + dt) if len(t) else 0.0
    cur = res.current
    return {"scenario": s.name, "mode": res.mode,
            "current": {"kind": type(cur).__name__, "velocity_ned_at_0": [float(x) for x in cur.sample(0.0)[0]]},
            "vehicles": vehicles, "networks": networks, "filters": filters,
            "run": {"sim_s": sim_s, "wall_s": res.wall_s, "realtime_factor": sim_s / max(res.wall_s, 1e-9),
                    "control_steps": len(t)}}


def trajectory_table(res: RunResult) -> tuple[np.ndarray, list[str]]:
    """Rows (time-major, then vehicle) of trajectory.csv.

    Returns:
        (numeric (K*N, 12) array of every column but ``vehicle``, the vehicle name per row).
    """
    r = res.run
    t = r.t
    pose = r.all_vehicles("pose")
    n_t, n = pose.shape[:2]
    gamma, cmd_u, cmd_r = r.all_vehicles("gamma"), r.all_vehicles("speed"), r.all_vehicles("omega")
    if res.dynamic is not None:
        nu, thrust = res.dynamic.nu, res.dynamic.thrust
    else:
        dpsi = np.diff(pose[:, :, 2], axis=0, append=pose[-1:, :, 2]) / max(t[1] - t[0], 1e-12)
        nu = np.stack([cmd_u, np.zeros_like(cmd_u), dpsi], axis=2)
        nu[-1, :, 2] = nu[-2, :, 2] if n_t > 1 else 0.0
        thrust = np.full((n_t, n, 2), np.nan)
    cols = [np.repeat(t[:, None], n, axis=1), pose[..., 0], pose[..., 1], pose[..., 2], nu[..., 0],
            nu[..., 1], nu[..., 2], thrust[..., 0], thrust[..., 1], gamma, cmd_u, cmd_r]
    table = np.stack([c.reshape(-1) for c in cols], axis=1)
    return table, res.names * n_t
