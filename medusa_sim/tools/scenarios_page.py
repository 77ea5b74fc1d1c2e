"""The documentation's Scenarios page, generated from the registry, and its pictures.

One section per registered scenario (:mod:`medusa_sim.sim.scenarios`): its factory's docstring,
a table of what it holds (vehicles, laws, networks, filters, duration, current, faults), the
command that runs it, and a picture of a kinematic run of it (tracks over the paths, and each
vehicle's distance to its path).

    python -m medusa_sim.tools.scenarios_page --out docs/scenarios.md             # the page
    python -m medusa_sim.tools.scenarios_page --out docs/scenarios.md --pictures  # and the pictures

The page is text only and quick to write, so a test keeps it equal to the registry; the pictures
take a kinematic run of every scenario (about a minute in all on two cores) and are written only
with ``--pictures``, into :data:`PICTURES` beside the page.
"""

from __future__ import annotations

import argparse
import inspect
import re
import sys
from collections.abc import Sequence
from pathlib import Path

#: The pictures' folder, relative to the page's.
PICTURES = "images/scenarios"
#: A picture's size [in] and resolution [dots per inch]: 720 x 300 pixels, some 50 kB each.
PICTURE_SIZE_IN = (9.0, 3.75)
PICTURE_DPI = 80

_COMMAND = "python -m medusa_sim.tools.scenarios_page --out docs/scenarios.md"


def _facts(name: str) -> list[tuple[str, str]]:
    """What a registered scenario holds, as (what, value) rows of the page's table."""
    from medusa_sim.sim.scenarios import get

    sc = get(name)
    f = sc.formation
    laws = sorted({a.law for a in f.auv})
    rows = [("AUVs", f"{len(f.auv)} (" + ", ".join(f"{a.speed_mps:g} m/s" for a in f.auv) + ")"),
            ("law", ", ".join(f"`{law}`" for law in laws))]
    if f.asv:
        rows.append(("ASVs", f"{len(f.asv)} on R {f.trackers.radius_m:g} m circles about "
                             f"`{f.trackers.frame.value}`"))
    networks = [f"AUVs `{getattr(f.auv_network.comm, 'value', f.auv_network.comm)}`"] if len(f.auv) > 1 else []
    if len(f.asv) > 1:
        networks.append("ASVs event-triggered")
    if f.cmfc is not None:
        networks.append("CMFC (virtual circle - elected AUV)")
    if networks:
        rows.append(("networks", ", ".join(networks)))
    filters = []
    if f.filters is not None and f.asv and sc.sensors.ranges:
        filters.append("EKF per AUV from ranges")
    if f.filters is not None and f.filters.ckf:
        filters.append("CKF per AUV" + (" (navigates on it)" if f.filters.navigate_on_ckf else ""))
    if filters:
        rows.append(("filters", ", ".join(filters)))
    rows.append(("duration", f"{sc.run.duration_s:g} s"))
    current = sc.run.current
    rows.append(("current", f"{current.speed_mps:g} m/s towards {current.direction_deg:g} deg ({current.model.value})"
                 if current.speed_mps > 0 else "none"))
    for fault in sc.run.faults:
        end = f"-{fault.t_end_s:g}" if fault.t_end_s is not None else ""
        rows.append(("fault", f"`{fault.vehicle}:{fault.thruster}:{fault.t_start_s:g}{end}:{fault.kind}`"))
    return rows


def _markdown_of(obj: object) -> str:
    """An object's docstring as Markdown: reST roles (``:data:`X```) and double backquotes
    become plain code spans."""
    doc = inspect.getdoc(obj) or ""
    return re.sub(r"``([^`]+)``", r"`\1`", re.sub(r":\w+:`([^`]+)`", r"`\1`", doc))


def sc_duration(name: str) -> str:
    """A registered scenario's duration [s], as the page writes it."""
    from medusa_sim.sim.scenarios import get

    return f"{get(name).run.duration_s:g}"


def markdown() -> str:
    """The Scenarios page: an introduction, then one section per registered scenario, in the
    registry's order."""
    from medusa_sim.sim.scenarios import SCENARIOS

    lines = [
        "# Scenarios",
        "",
        f"Generated from the scenario registry by `{_COMMAND}`; the pictures with `--pictures`",
        "added to that command (a kinematic run of each scenario, its full duration, seed 0; a dynamic",
        "one where a fault needs the thrusters).",
        "`medusa-sim list scenarios` gives the same names, one line each, in alphabetical order. Each",
        "scenario runs as",
        "`medusa-sim run NAME --mode kinematic|dynamic --out DIR`, with any override",
        "([Concepts](concepts.md#scenarios-and-scenario-files)); a scenario file starts from one with",
        '`base = "NAME"`. Section numbers are the thesis\'s',
        "([The thesis and its code](thesis.md)). In each picture, left: the vehicles' tracks",
        "(North up, East right) over their paths (wide, pale) from their starts (circles); right:",
        "each vehicle's distance to its path (linear below 1 cm, logarithmic above).",
        "",
    ]
    for name in SCENARIOS:  # the registry's order: the thesis's chapters, then the benches
        doc = re.sub(r"^(\d+(?:\.\d+)+): ", r"Section \1 of the thesis: ", _markdown_of(SCENARIOS[name]))
        lines += [f"## `{name}`", "", doc, ""]
        lines += [f"- **{what}**: {value}" for what, value in _facts(name)]
        skip = f'<!-- skip: next "a full {sc_duration(name)} s dynamic run" -->'
        lines += ["", skip, "```sh", f"medusa-sim run {name} --mode dynamic --out out/{name}", "```", "",
                  f"![{name}, {picture_mode(name)}]({PICTURES}/{name}.png)", ""]
    return "\n".join(lines)


def picture_mode(name: str) -> str:
    """The plant a scenario's picture is drawn from: kinematic, or dynamic where the scenario has a
    fault that needs the thrusters (a kinematic run refuses it)."""
    from controllers.errors import ConfigError
    from medusa_sim.sim.loop import Mode
    from medusa_sim.sim.scenarios import get

    try:
        get(name).check_mode(Mode.KINEMATIC)
    except ConfigError:
        return "dynamic"
    return "kinematic"


def picture(name: str, path: Path) -> None:
    """A kinematic run of scenario ``name`` drawn small: tracks over the paths, and each
    vehicle's distance to its path against time. Written without the PNG's software stamp, so
    the same run gives the same file."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from medusa_sim.output.compare import colour, draw_cross_track, draw_tracks
    from medusa_sim.sim.scenario import simulate
    from medusa_sim.sim.scenarios import get

    res = simulate(get(name), picture_mode(name))
    fig = plt.figure(figsize=PICTURE_SIZE_IN)
    grid = fig.add_gridspec(1, 2, width_ratios=[1.0, 1.5])
    ax = fig.add_subplot(grid[0, 0])
    for j, p in enumerate(res.paths):
        if p is not None:
            xy = p.sample(800)
            ax.plot(xy[:, 1], xy[:, 0], color=colour(j), lw=3, alpha=0.25)
        ax.plot(res.pose_ned[0, j, 1], res.pose_ned[0, j, 0], "o", color=colour(j), mec="k", ms=4)
    draw_tracks(ax, res)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("East [m]", fontsize=8)
    ax.set_ylabel("North [m]", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_title(f"{name} (kinematic)", fontsize=9)
    a = fig.add_subplot(grid[0, 1])
    draw_cross_track(a, res)
    a.set_xlabel("t [s]", fontsize=8)
    a.set_ylabel("distance to path [m]", fontsize=8)
    a.tick_params(labelsize=7)
    a.legend(fontsize=6, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=PICTURE_DPI, metadata={"Software": None})
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """Write the page (and, with ``--pictures``, every scenario's picture beside it)."""
    parser = argparse.ArgumentParser(prog="python -m medusa_sim.tools.scenarios_page",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, help="the page to write (docs/scenarios.md)")
    parser.add_argument("--pictures", action="store_true",
                        help=f"also run every scenario (kinematic) and draw its picture into {PICTURES}/ "
                             "beside the page")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.write_text(markdown(), encoding="utf-8")
    print(f"wrote {out}")
    if args.pictures:
        from medusa_sim.sim.scenarios import names

        folder = out.parent / PICTURES
        folder.mkdir(parents=True, exist_ok=True)
        for name in names():
            picture(name, folder / f"{name}.png")
            print(f"wrote {folder / f'{name}.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
