"""What an installed package needs: its packaged files found through importlib.resources (and a
missing one reported on one line), ``--version`` and ``list``. Building and installing the wheel
itself is the CI's wheel check (``.ci/wheel-check``), not a test."""

from __future__ import annotations

import fnmatch
import os
import subprocess
import sys
import tomllib
from importlib import metadata, resources
from pathlib import Path

import pytest

from controllers.pf import LawName
from medusa_sim import listing
from medusa_sim import resources as packaged
from medusa_sim.cli import main
from medusa_sim.errors import ResourceError
from medusa_sim.sim import scenarios
from medusa_sim.sim.profiles import FilterProfile
from medusa_sim.vehicle.params import MEDUSA_VEHICLE_TOML
from medusa_sim.vehicle.scene import SCENE_XML, VEHICLE_XML

ROOT = Path(__file__).resolve().parents[1]


def test_model_files_are_found_as_package_data():
    """The vehicle file and both MJCF files are files of the ``models`` package, and the code
    uses those (not a path of its own)."""
    folder = Path(str(resources.files(packaged.MODELS_PACKAGE))) / packaged.MEDUSA_MODEL
    for name in ("vehicle.toml", "medusa.xml", "scene.xml", "README.md", "LICENSE"):
        assert packaged.model_file(name) == folder / name
        assert packaged.model_file(name).is_file()
    assert (MEDUSA_VEHICLE_TOML, VEHICLE_XML, SCENE_XML) == tuple(
        packaged.model_file(n) for n in ("vehicle.toml", "medusa.xml", "scene.xml"))
    assert "[hydro]" in packaged.read_text(MEDUSA_VEHICLE_TOML)
    assert packaged.read_toml(MEDUSA_VEHICLE_TOML)["hydro"]["x_udot_kg"] == -20.0
    assert packaged.example_file("survey.toml").is_file()


def test_every_model_file_is_in_the_package_data():
    """Every file of every model folder matches a package-data pattern of pyproject.toml, so the
    wheel carries it (a new kind of file would otherwise be left out of the wheel silently)."""
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    files = [p for p in (ROOT / "models").rglob("*") if p.is_file() and p.suffix not in (".py", ".pyc")]
    assert ROOT / "models" / "medusa" / "vehicle.toml" in files

    def packaged(path: Path) -> bool:
        package = ".".join(path.parent.relative_to(ROOT).parts)
        return package in setuptools["packages"] and any(
            fnmatch.fnmatch(path.name, pattern) for pattern in setuptools["package-data"].get(package, ()))

    assert [str(f) for f in files if not packaged(f)] == []


def test_a_missing_packaged_file_names_it():
    """A file the package does not have, or a broken install (the models' folder empty), is a
    ResourceError naming the file, on one line."""
    with pytest.raises(ResourceError, match=r"packaged file .*medusa[/\\]no_such\.xml is missing; .*reinstall"):
        packaged.model_file("no_such.xml")
    with pytest.raises(ResourceError, match=r"package 'no_such_package' not found"):
        packaged.packaged_file("no_such_package", "vehicle.toml")


def test_a_broken_install_names_the_file(monkeypatch, tmp_path):
    """The models' package found empty (a broken install) or its file unreadable: a ResourceError
    naming the file."""
    monkeypatch.setattr(packaged.resources, "files", lambda package: tmp_path)
    with pytest.raises(ResourceError) as err:
        packaged.model_file("vehicle.toml")
    assert str(tmp_path / "medusa" / "vehicle.toml") in str(err.value) and "\n" not in str(err.value)
    (tmp_path / "medusa").mkdir()
    (tmp_path / "medusa" / "vehicle.toml").write_text("[hydro]\n")

    def refuse(self, *args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "read_text", refuse)
    with pytest.raises(ResourceError, match=r"vehicle\.toml cannot be read \(Permission denied\)"):
        packaged.read_toml(packaged.model_file("vehicle.toml"))


def test_a_shadowing_package_is_named_as_such(monkeypatch, tmp_path):
    """A ``models`` package that is not medusa-sim's (a project's own, earlier on sys.path) is
    reported as shadowing it, with both places, not as a broken install."""
    (tmp_path / "models").mkdir()
    monkeypatch.setattr(packaged.resources, "files", lambda package: tmp_path / "models")
    with pytest.raises(ResourceError) as err:
        packaged.model_file("vehicle.toml")
    message = str(err.value)
    assert f"packaged file {tmp_path / 'models' / 'medusa' / 'vehicle.toml'} is missing" in message
    assert f"the 'models' imported is {tmp_path / 'models'}, not medusa-sim's (in {ROOT})" in message
    assert "shadows it" in message and "reinstall" not in message and "\n" not in message


def test_a_shadowing_module_is_named_as_such(tmp_path):
    """A module ``models.py`` in the current folder of ``python -m medusa_sim`` (first on
    sys.path) is reported as shadowing medusa-sim's models, naming the module's file."""
    (tmp_path / "models.py").write_text("")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "medusa_sim", "list", "laws"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert f"the 'models' imported is {tmp_path / 'models.py'}, not medusa-sim's" in proc.stderr


def test_the_command_line_reports_a_broken_install_on_one_line(tmp_path):
    """The console script's entry with an empty ``models`` package first on the path (one that
    shadows medusa-sim's): one line naming the vehicle file, status 2, no traceback."""
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "__init__.py").write_text("")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    proc = subprocess.run([sys.executable, "-c", "import sys; from medusa_sim.__main__ import main; "
                           "sys.exit(main(['list', 'laws']))"], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert lines[0].startswith("medusa-sim: error: packaged file ")
    assert str(tmp_path / "models" / "medusa" / "vehicle.toml") in lines[0]


def test_a_closed_output_pipe_ends_the_command_quietly():
    """``medusa-sim list | head -1``: standard output's reader gone before the listing is
    written ends the command with SIGPIPE's status and nothing on stderr (no traceback)."""
    proc = subprocess.Popen([sys.executable, "-m", "medusa_sim", "list"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    proc.stdout.close()  # the reader goes before anything is written
    stderr = proc.stderr.read()
    assert proc.wait(timeout=120) == 141, stderr
    assert stderr == ""


def test_version_is_the_distributions(capsys):
    """``--version`` prints the installed distribution's version, from its metadata."""
    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"medusa-sim {metadata.version('medusa-sim')}\n"


@pytest.mark.parametrize(("kind", "names"), [
    ("scenarios", scenarios.names()),
    ("laws", sorted(m.value for m in LawName)),
    ("controllers", ["formation"]),
    ("profiles", sorted(m.value for m in FilterProfile)),
])
def test_list_gives_every_entry_one_line_from_its_docstring(capsys, kind, names):
    """``list KIND``: one line per registered entry, its name then its docstring's first sentence
    (no reStructuredText markup, never empty)."""
    assert main(["list", kind]) == 0
    lines = capsys.readouterr().out.splitlines()
    if kind in listing.PLUG_IN_KINDS:  # then the line that says one's own may be named too
        assert lines.pop() == listing.PLUG_IN_KINDS[kind] and "FILE.py:Class" in listing.PLUG_IN_KINDS[kind]
    assert [line.split()[0] for line in lines] == names
    for line, (name, text) in zip(lines, listing.entries(kind), strict=True):
        assert text and line.split(None, 1)[1] == text, name
        assert "``" not in text and ":class:`" not in text and ":data:`" not in text


def test_list_without_a_kind_gives_every_kind(capsys):
    """``list``: every kind under its heading."""
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert [line for line in out.splitlines() if not line.startswith(" ")] == [f"{k}:" for k in listing.KINDS]
    assert "\n  lapierre " in out and "\n  pf_line " in out and "\n  thesis-code " in out and "\n  formation " in out


def test_a_registered_plug_in_is_listed_and_named_by_its_name(capsys, monkeypatch):
    """A controller an installed package registers (entry-point group medusa_sim.controllers) is
    listed with its docstring beside the formation, and --controller takes its name."""
    from importlib.metadata import EntryPoint

    from medusa_sim.sim import plugins

    registered = [EntryPoint("waypoints", "medusa_sim.examples.own_controller:WaypointLOS", "medusa_sim.controllers")]
    monkeypatch.setattr(plugins, "entry_points", lambda group: registered if group == "medusa_sim.controllers" else [])
    assert main(["list", "controllers"]) == 0
    lines = capsys.readouterr().out.splitlines()[:-1]  # the last says one's own may be named too
    assert [line.split()[0] for line in lines] == ["formation", "waypoints"]
    assert lines[1].split(None, 1)[1].startswith("Steer along the segment")
    cls, origin = plugins.load_class("waypoints", "controller")
    assert cls.__name__ == "WaypointLOS" and origin.file.endswith("own_controller.py")


def test_a_kind_is_one_entry_of_kinds(capsys, monkeypatch):
    """A new kind needs one entry of listing.KINDS: the parser and the listing follow."""
    monkeypatch.setitem(listing.KINDS, "things", lambda: {"b": "The second.\n\nMore.", "a": "The first one. Then."})
    assert main(["list", "things"]) == 0
    assert capsys.readouterr().out == "a  The first one.\nb  The second.\n"


def test_summary_is_the_first_sentence_without_markup():
    """The description: the first paragraph's first sentence, roles and literals unwrapped,
    decimal points and 'Eqs. 3.1' kept."""
    doc = "Enclosure LOS (Eqs. 3.1-3.7): see :class:`~x.Y` and ``law``,\n0.8 m/s. Second sentence.\n\nBody."
    assert listing.summary(doc) == "Enclosure LOS (Eqs. 3.1-3.7): see x.Y and law, 0.8 m/s."
    assert listing.summary("") == ""


def test_the_wheel_check_script_parses():
    """``.ci/wheel-check`` (too slow for the suite: it builds and installs into a fresh virtual
    environment) is at least valid bash, and executable."""
    script = ROOT / ".ci" / "wheel-check"
    assert os.access(script, os.X_OK)
    proc = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, proc.stderr


def test_the_citation_carries_the_packages_version():
    """CITATION.cff cites the version pyproject.toml builds (a release bumps both)."""
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    lines = (ROOT / "CITATION.cff").read_text(encoding="utf-8").splitlines()
    assert f"version: {version}" in lines


def test_every_python_package_of_the_tree_is_in_the_wheel():
    """pyproject's package list is explicit: a new package folder left out of it installs
    nothing (the benchmarks package was missing once). Every folder with an ``__init__.py``
    under the three code packages and models/ must be listed."""
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(init.parent.relative_to(ROOT).parts)
             for top in ("medusa_sim", "controllers", "inner_loops", "models")
             for init in (ROOT / top).rglob("__init__.py")}
    assert found <= listed, sorted(found - listed)
