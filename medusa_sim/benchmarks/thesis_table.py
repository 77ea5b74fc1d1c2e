"""The table of the thesis's scenarios: the thesis code's figures beside this project's under
``--profile thesis-code``, kinematic, regenerated from runs.

    python -m medusa_sim.benchmarks thesis_table        # prints the Markdown table (about 30 s)

The thesis code's figures are those measured with it (cmfc_filters: 3 seeds, 1000 s; docs/thesis.md).
"""

from __future__ import annotations

import sys

import numpy as np

from medusa_sim.benchmarks import run_benchmark
from medusa_sim.output.metrics import compute
from medusa_sim.sim import scenarios
from medusa_sim.sim.scenario import simulate

SEEDS = (0, 1, 2)


def _run(name: str, seed: int = 0):
    res = simulate(scenarios.get(name, seed=seed).with_profile("thesis-code"))
    return res, compute(res)


def _broadcasts(m: dict, net: str) -> int:
    return sum(m["networks"][net]["broadcasts"].values()) if net in m["networks"] else 0


def _worst_pf(m: dict, role: str = "auv") -> float:
    return max(v["pf_error_rms_last_quarter_m"] for k, v in m["vehicles"].items() if k.startswith(role))


def _filters(m: dict, kind: str, key: str) -> list[float]:
    """One figure of every filter of a kind ("ekf" or "ckf")."""
    return [v[key] for name, v in m["filters"].items() if name.startswith(kind)]


def _span(values: list[float], digits: int = 3) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.{digits}f}" if f"{lo:.{digits}f}" == f"{hi:.{digits}f}" else f"{lo:.{digits}f}-{hi:.{digits}f}"


def rows() -> list[tuple[str, str, str]]:
    """(scenario, the thesis code's figure, this project's) for each row of the table."""
    out = []
    _, m = _run("pf")
    out.append(("pf", "converges", f"PF error RMS (last quarter) {_worst_pf(m):.4f} m"))
    _, m = _run("cpf")
    final = m["networks"]["auv"]["coordination_error_final"]
    out.append(("cpf", "coordinate", f"final coordination error {final:.1e}"))
    _, m = _run("cpf_etc")
    out.append(("cpf_etc", "107 broadcasts", f"{_broadcasts(m, 'auv')} broadcasts"))
    _, m = _run("mpf")
    out.append(("mpf", "converges", f"tracker PF error RMS (last quarter) {_worst_pf(m, 'asv'):.4f} m"))
    _, m = _run("cmpf")
    out.append(("cmpf", "46 AUV / 54 ASV broadcasts", f"{_broadcasts(m, 'auv')} / {_broadcasts(m, 'asv')}"))
    for kind in ("ekf", "ckf"):
        mean = _filters(_run(kind)[1], kind, "position_error_mean_last_half_m")
        out.append((kind, f"small {kind.upper()} error", f"{kind.upper()} error mean (last half) {_span(mean)} m"))
    _, m = _run("cmfc")
    out.append(("cmfc", "formations coordinate",
                f"final circle-elected error {m['networks']['cmfc']['coordination_error_final']:.1e}"))
    ekf, ckf, pf, ekf_max, bc = [], [], [], [], []
    for seed in SEEDS:
        res, m = _run("cmfc_filters", seed)
        ekf += _filters(m, "ekf", "position_error_mean_last_half_m")
        ckf += _filters(m, "ckf", "position_error_mean_last_half_m")
        ekf_max += _filters(m, "ekf", "position_error_max_m")
        half = res.t_s >= 0.5 * res.t_s[-1]
        na = len(res.scenario.formation.auv)
        pf += np.sqrt(np.mean(res.control["pf_error_m"][half, :na] ** 2, axis=0)).tolist()
        bc.append((_broadcasts(m, "auv"), _broadcasts(m, "asv"), _broadcasts(m, "cmfc")))
    out += [("cmfc_filters", "EKF error mean (last half) 0.015-0.021 m", f"{_span(ekf)} m"),
            ("cmfc_filters", "EKF error max (whole run) 1.6-4.3 m", f"{_span(ekf_max, 1)} m"),
            ("cmfc_filters", "CKF error mean (last half) 0.035-0.049 m", f"{_span(ckf)} m"),
            ("cmfc_filters", "AUV PF error RMS (last half) 0.035-0.050 m", f"{_span(pf)} m"),
            ("cmfc_filters", "broadcasts AUV / ASV / link 28 / 300 / 39",
             " / ".join(_span([float(b[i]) for b in bc], 0) for i in range(3)))]
    return out


def main(argv: list[str] | None = None) -> dict:
    """Print the table (Markdown); return its rows (it takes no options)."""
    if argv:
        raise SystemExit(f"thesis_table takes no options (got {argv})")
    table = rows()
    print("| scenario | thesis code | medusa-sim, `--profile thesis-code`, kinematic |")
    print("|---|---|---|")
    for name, theirs, ours in table:
        print(f"| {name} | {theirs} | {ours} |")
    return {"rows": [{"scenario": n, "thesis_code": t, "medusa_sim": o} for n, t, o in table]}


if __name__ == "__main__":
    raise SystemExit(run_benchmark("thesis_table", sys.argv[1:]))
