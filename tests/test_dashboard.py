"""The Rerun dashboard as users open it (issue 17): every view's query resolves to logged data,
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
        if rb.num_rows and any(n.startswith(("Scalars:", "Points2D:positions", "LineStrips2D:strips",
                                             "Arrows2D:vectors")) for n in data):
            out.add(chunk.entity_path)
    return out


def resolve(origin: str, expressions: list[str], entities: set[str]) -> set[str]:
    """Rerun's documented query rules: one expression per line, ``+`` (default) includes and
    ``-`` excludes; ``$origin`` is the view's origin; a trailing ``/**`` matches the path and its
    whole subtree; anything else matches that exact path (no other wildcard exists)."""
    included, excluded = set(), set()
    for line in expressions:
        for expr in line.splitlines():
            expr = expr.strip()
            if not expr:
                continue
            sign = expr[0] if expr[0] in "+-" else "+"
            expr = expr.lstrip("+-").strip().replace("$origin", origin.rstrip("/") or "")
            if expr.endswith("/**"):
                root = expr[:-3] or "/"
                hits = {e for e in entities if root == "/" or e == root or e.startswith(root + "/")}
            else:
                hits = {e for e in entities if e == expr}
            (included if sign == "+" else excluded).update(hits)
    return included - excluded


@pytest.mark.parametrize("mode", ["kinematic", "dynamic"])
@pytest.mark.parametrize("scenario", names())
def test_every_view_of_every_scenario_shows_data(tmp_path, scenario, mode):
    """Each registered scenario (60 s), both plants: every view of the stored blueprint resolves,
    by the rules above, to at least one entity with logged data (the first wave's
    ``/vehicles/*/...`` queries matched nothing: Rerun has no ``*``)."""
    res = simulate(get(scenario, duration_s=60.0), mode)
    rrd = write_rrd(res, tmp_path / "run.rrd")
    entities = _entities_with_data(rrd)
    views = _views(rrd)
    assert len(views) >= 6  # the 2D view and at least cross-track, PF error, yaw rate, surge, gamma
    for origin, expressions in views:
        assert resolve(origin, expressions, entities), (scenario, mode, origin, expressions)


def test_query_resolution_follows_rerun_rules():
    """The resolver itself: ``/**`` is a subtree, ``*`` matches nothing, exclusions remove."""
    e = {"/plots/a/x", "/plots/a/y", "/plots/b", "/vehicles/auv0/gamma"}
    assert resolve("/plots/a", ["$origin/**"], e) == {"/plots/a/x", "/plots/a/y"}
    assert resolve("/", ["/vehicles/*/gamma"], e) == set()
    assert resolve("/plots", ["$origin/**\n- /plots/a/**"], e) == {"/plots/b"}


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
                ekf = res.control["ekf"][:, 1, :2]
                np.testing.assert_allclose(pts[:, 0], ekf[:, 1], rtol=1e-6, atol=1e-4)  # East
                np.testing.assert_allclose(-pts[:, 1], ekf[:, 0], rtol=1e-6, atol=1e-4)  # North up


def test_a_real_browser_draws_every_panel(tmp_path):
    """cmfc_filters (300 s, kinematic) served by Rerun's own web viewer on 127.0.0.1 and opened in
    headless Chromium: after the viewer has loaded, every time-series panel of the dashboard has
    drawn curves: in each, at least 8 % of the pixel columns hold a series' colour (measured
    0.21-0.86 with the dashboard's plots; a panel whose query matches nothing measures 0.00,
    a legend's dots alone a few percent)."""
    from medusa_sim.output.rerun_log import logged_plots
    from medusa_sim.tools.screenshot import panel_ink, screenshot

    res = simulate(get("cmfc_filters", duration_s=300.0), "kinematic")
    rrd = write_rrd(res, tmp_path / "run.rrd")
    png = screenshot(rrd, tmp_path / "dashboard.png", wait_s=30.0)
    ink = panel_ink(png, len(logged_plots(res)))
    assert len(ink) == 8 and min(ink) >= 0.08, ink
