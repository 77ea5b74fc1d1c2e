"""The Rerun dashboard as users open it: every view's query resolves to logged data,
the filters are in the log, and a real browser draws every panel."""

from __future__ import annotations

import numpy as np
import pytest
from rerun.chunk import RrdReader

from medusa_sim.output.rerun_log import write_rrd
from medusa_sim.sim.scenario import simulate
from medusa_sim.sim.scenarios import get, names


def _views(rrd) -> list[tuple[str, list[str]]]:
    """Each view's (origin, query expressions) as stored in the file's blueprint."""
    reader = RrdReader(rrd)
    origins, queries = {}, {}
    for chunk in reader.stream(store=reader.blueprints()[0]).to_chunks():
        rb = chunk.to_record_batch()
        path = chunk.entity_path
        if "ViewBlueprint:space_origin" in rb.schema.names:
            origins[path] = rb.column("ViewBlueprint:space_origin").to_pylist()[-1][0]
        if "ViewContents:query" in rb.schema.names:
            queries[path.removesuffix("/ViewContents")] = rb.column("ViewContents:query").to_pylist()[-1]
    return [(origins[v], queries[v]) for v in origins]


def _entities_with_data(rrd) -> set[str]:
    """Entity paths with logged (non-static) rows of a data component."""
    reader = RrdReader(rrd)
    out = set()
    for chunk in reader.stream(store=reader.recordings()[0]).to_chunks():
        rb = chunk.to_record_batch()
        data = [n for n in rb.schema.names if ":" in n and not n.startswith("rerun.controls")]
        if "Scalars:scalars" in data:  # a series of nothing but NaN draws nothing
            values = np.array([x[0] for x in rb.column("Scalars:scalars").to_pylist()], dtype=float)
            if np.isfinite(values).any():
                out.add(chunk.entity_path)
        elif rb.num_rows and any(n.startswith(("Points2D:positions", "LineStrips2D:strips", "Arrows2D:vectors"))
                                 for n in data):
            out.add(chunk.entity_path)
    return out


def resolve(origin: str, expressions: list[str], entities: set[str]) -> set[str]:
    """Rerun's documented query rules: one expression per line, ``+`` (default) includes and
    ``-`` excludes; ``$origin`` is the view's origin; a trailing ``/**`` matches the path and its
    whole subtree; anything else matches that exact path (no other wildcard exists). For each
    entity the most specific matching rule decides (an exact path over a subtree, a deeper
    subtree over a shallower one), the last of equally specific ones winning."""
    rules = []
    for line in expressions:
        for expr in line.splitlines():
            expr = expr.strip()
            if not expr:
                continue
            sign = expr[0] if expr[0] in "+-" else "+"
            expr = expr.lstrip("+-").strip().replace("$origin", origin.rstrip("/") or "")
            rules.append((sign, expr))

    def decide(entity: str) -> bool:
        best = None
        for i, (sign, expr) in enumerate(rules):
            if expr.endswith("/**"):
                root = expr[:-3] or "/"
                if not (root == "/" or entity == root or entity.startswith(root + "/")):
                    continue
                rank = (0, root.count("/") if root != "/" else 0, i)
            elif entity == expr:
                rank = (1, expr.count("/"), i)
            else:
                continue
            if best is None or rank > best[0]:
                best = (rank, sign)
        return best is not None and best[1] == "+"

    return {e for e in entities if decide(e)}


@pytest.mark.parametrize("mode", ["kinematic", "dynamic"])
@pytest.mark.parametrize("scenario", names())
def test_every_view_of_every_scenario_shows_data(tmp_path, scenario, mode):
    """Each registered scenario (60 s), both plants: every view of the stored blueprint resolves,
    by the rules above, to at least one entity with logged data (the first wave's
    ``/vehicles/*/...`` queries matched nothing: Rerun has no ``*``). A fault that would start
    after the 60 s goes (Scenario.shortened)."""
    sc = get(scenario).shortened(60.0)
    res = simulate(sc, mode)
    rrd = write_rrd(res, tmp_path / "run.rrd")
    entities = _entities_with_data(rrd)
    views = _views(rrd)
    f = sc.formation
    expected = {"/world", "/plots/cross_track", "/plots/pf_error", "/plots/yaw_rate", "/plots/surge", "/plots/gamma"}
    if mode == "dynamic":
        expected |= {"/plots/thrust", "/plots/sideslip", "/plots/inner_loop_error"}
    if f.filters is not None:
        expected.add("/plots/filter_error")
    if (len(f.auv) > 1 and f.auv_network.comm != "none") or len(f.asv) > 1 or f.cmfc is not None:
        expected.add("/plots/coordination")
    origins = {o for o, _ in views}
    assert expected <= origins <= expected | {"/plots/broadcasts"}, (scenario, mode, origins ^ expected)
    for origin, expressions in views:
        assert resolve(origin, expressions, entities), (scenario, mode, origin, expressions)


def test_query_resolution_follows_rerun_rules():
    """The resolver itself: ``/**`` is a subtree, ``*`` matches nothing, exclusions remove, and
    the most specific rule wins (the example of Rerun's entity-query documentation:
    ``+ /world/**``, ``- /world/car/**``, ``+ /world/car/driver`` keeps the house and the driver)."""
    e = {"/plots/a/x", "/plots/a/y", "/plots/b", "/vehicles/auv0/gamma"}
    assert resolve("/plots/a", ["$origin/**"], e) == {"/plots/a/x", "/plots/a/y"}
    assert resolve("/", ["/vehicles/*/gamma"], e) == set()
    assert resolve("/plots", ["$origin/**\n- /plots/a/**"], e) == {"/plots/b"}
    world = {"/world/house", "/world/car", "/world/car/driver", "/world/car/wheel"}
    assert resolve("/", ["+ /world/**\n- /world/car/**\n+ /world/car/driver"], world) == {
        "/world/house", "/world/car/driver"}


def test_cmfc_filters_log_holds_the_filters_for_every_auv(tmp_path):
    """The filters are in the log: for every AUV, its EKF and CKF estimates (a point per step,
    equal to the recorded estimate to float32), their 2-sigma ellipses and their errors; and the
    range lines of each ranging ASV."""
    res = simulate(get("cmfc_filters", duration_s=60.0), "kinematic")
    rrd = write_rrd(res, tmp_path / "run.rrd")
    entities = _entities_with_data(rrd)
    for kind in ("ekf", "ckf"):
        for i in range(3):
            for path in (f"/world/{kind}", f"/world/{kind}_ellipse", f"/plots/filter_error/{kind}"):
                assert f"{path}/auv{i}" in entities, (path, i)
    assert {"/world/ranges/asv0", "/world/ranges/asv1"} <= entities
    reader = RrdReader(rrd)
    for chunk in reader.stream(store=reader.recordings()[0]).to_chunks():
        if chunk.entity_path == "/world/ekf/auv1":
            rb = chunk.to_record_batch()
            if "Points2D:positions" in rb.schema.names and rb.num_rows > 1:
                pts = np.array([x[0] for x in rb.column("Points2D:positions").to_pylist()])
                ekf = res.control.ekf[:, 1, :2]
                np.testing.assert_allclose(pts[:, 0], ekf[:, 1], rtol=1e-6, atol=1e-4)  # East
                np.testing.assert_allclose(-pts[:, 1], ekf[:, 0], rtol=1e-6, atol=1e-4)  # North up


def test_a_real_browser_draws_every_panel(tmp_path):
    """cmfc_filters (300 s, kinematic) served by Rerun's own web viewer on 127.0.0.1 and opened in
    headless Chromium: after the viewer has loaded, every time-series panel of the dashboard has
    drawn curves: in each, at least 8 % of the pixel columns hold a series' colour (measured
    0.21-0.86 with the dashboard's plots; a panel whose query matches nothing measures 0.00,
    a legend's dots alone a few percent). The picture is taken once every panel has ink, within
    a deadline of 5 minutes (the wasm viewer loads in 10-40 s, longer on a loaded machine): the
    test waits for the drawing, not for a time."""
    from medusa_sim.output.rerun_log import logged_plots
    from medusa_sim.tools.screenshot import panel_ink, screenshot

    res = simulate(get("cmfc_filters", duration_s=300.0), "kinematic")
    rrd = write_rrd(res, tmp_path / "run.rrd")
    n = len(logged_plots(res))
    png = screenshot(rrd, tmp_path / "dashboard.png", wait_s=300.0, until=lambda p: min(panel_ink(p, n)) >= 0.08)
    ink = panel_ink(png, n)
    assert len(ink) == 8 and min(ink) >= 0.08, ink
