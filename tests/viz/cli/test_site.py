"""`memoguard site import` as a user meets it (in-process, so the corridors are priced with the shipped fit):
the choices and the next command printed, warnings on stderr, one line and exit 2 with nothing written on
bad input, and the family it writes generates scenarios."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from memoguard.viz.cli import main
from site_files import DEPOT, graph_doc, use_shipped_fit, write_graph, write_map



@pytest.fixture(autouse=True)
def shipped_fit(monkeypatch):
    use_shipped_fit(monkeypatch)


@pytest.fixture
def site(tmp_path):
    return write_map(tmp_path), write_graph(tmp_path / "route.geojson")


def run(capsys, *args) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_import_prints_each_choice_and_the_next_command(tmp_path, site, capsys):
    out = tmp_path / "site.toml"
    code, stdout, stderr = run(capsys, "site", "import", site[0], "--graph", site[1], "--out", out)
    assert code == 0 and stderr == ""
    lines = stdout.splitlines()
    for start in ("Base = ", "Safe_WP = ", "targets = ", "battery_choices = ", "alternates = ", "trap candidates = ",
                  "partial blockage on ", "base costs "):
        assert sum(line.startswith(start) for line in lines) == 1, start
    assert f"site Site: 7 nodes, 7 corridors → {out}" in lines
    assert lines[-1] == f"next: memoguard scenarios generate --family {out} --out scenarios_site"
    assert tomllib.loads(out.read_text(encoding="utf-8"))["class"] == "Site"


def test_flags_choose_the_roles_and_the_name(tmp_path, site, capsys):
    out = tmp_path / "lab.toml"
    code, stdout, _ = run(capsys, "site", "import", site[0], "--graph", site[1], "--out", out, "--base", "1",
                          "--charger", "2", "--targets", "6, N4", "--alternates", "0", "--name", "Lab")
    assert code == 0 and "Base = node 1 (N1): --base" in stdout
    doc = tomllib.loads(out.read_text(encoding="utf-8"))
    assert doc["class"] == "Lab" and doc["sampling_config"]["target_node_candidates"] == ["N6", "N4"]


def test_warnings_go_to_stderr_one_line_each(tmp_path, site, capsys):
    write_graph(site[1], graph_doc(both_ways=False))
    code, stdout, stderr = run(capsys, "site", "import", site[0], "--graph", site[1], "--out", tmp_path / "s.toml")
    assert code == 0
    [line] = stderr.splitlines()
    assert line.startswith("memoguard: warning: edges ") and "one-way" in line and "one-way" not in stdout


@pytest.mark.parametrize("extra, cause", [
    (("--clearance", "0.25"), "--clearance: 0.25 m is less than the 0.3 m the importer requires"),
    (("--graph", "ROUTE", "--spur", "2"), "go with a route graph derived from the map: leave out --graph"),
    (("--preview", "."), "--preview .: is a folder, not a file"),
    (("--graph", "missing.geojson"), "missing.geojson: cannot read route graph"),
    (("--graph", "ROUTE", "--base", "nowhere"), "--base: no node 'nowhere'"),
    (("--graph", "ROUTE", "--name", "has space"), "--name: 'has space' must be a letter"),
])
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, site, capsys, extra, cause):
    out = tmp_path / "out" / "site.toml"
    args = [str(site[1]) if a == "ROUTE" else str(tmp_path / a) if a.endswith(".geojson") else a for a in extra]
    code, stdout, stderr = run(capsys, "site", "import", site[0], *args, "--out", out)
    assert code == 2 and stdout == ""
    [line] = stderr.splitlines()
    assert line.startswith("memoguard: error: ") and cause in line
    assert not out.parent.exists() or list(out.parent.iterdir()) == []


def test_a_bad_graph_or_map_is_refused_in_one_line(tmp_path, site, capsys):
    site[1].write_text('{"type": "FeatureCollection", "features": [')
    code, _, stderr = run(capsys, "site", "import", site[0], "--graph", site[1], "--out", tmp_path / "s.toml")
    assert code == 2 and len(stderr.splitlines()) == 1 and "malformed JSON" in stderr
    write_graph(site[1], graph_doc())
    site[0].write_text("image: nowhere.pgm\nresolution: 0.05\n")
    code, _, stderr = run(capsys, "site", "import", site[0], "--graph", site[1], "--out", tmp_path / "s.toml")
    assert code == 2 and len(stderr.splitlines()) == 1 and str(site[0]) in stderr
    assert not (tmp_path / "s.toml").exists()


def test_the_imported_family_generates_scenarios_that_carry_the_site(tmp_path, site, capsys):
    family = tmp_path / "families" / "site.toml"
    assert run(capsys, "site", "import", site[0], "--graph", site[1], "--out", family)[0] == 0
    gen = tmp_path / "gen"
    code, stdout, stderr = run(capsys, "scenarios", "generate", "--family", family, "--out", gen, "--per-family", 3,
                               "--filter-trials", 2)
    assert code == 0, stderr
    scenarios = sorted((gen / "clean" / "clean_site_0").glob("scenario_*.json"))
    assert len(scenarios) == 3
    layout = json.loads(scenarios[0].read_text())["layout"]
    assert set(layout) >= {"positions", "widths", "grid"}
    assert layout["positions"]["Base"] == [2.5, 2.0]


@pytest.mark.skipif(not (DEPOT / "depot.yaml").is_file(), reason="the depot site is not available")
def test_the_depot_imports_and_prints_its_choices(tmp_path, capsys):
    out = tmp_path / "depot.toml"
    code, stdout, stderr = run(capsys, "site", "import", DEPOT / "depot.yaml", "--graph",
                               DEPOT / "depot_graph.geojson", "--out", out)
    assert code == 0
    assert "site Depot: 33 nodes, 36 corridors" in stdout and stdout.startswith("Base = node 0")
    assert "nodes 33 merged into node 6" in stderr
    assert tomllib.loads(out.read_text(encoding="utf-8"))["site"]["map"].endswith("depot.yaml")


def test_without_a_graph_one_is_derived_written_and_previewed(tmp_path, site, capsys):
    from PIL import Image
    out, graph, preview = tmp_path / "site.toml", tmp_path / "derived.geojson", tmp_path / "preview.png"
    code, stdout, stderr = run(capsys, "site", "import", site[0], "--out", out, "--write-graph", graph,
                               "--preview", preview)
    assert code == 0 and stderr == ""
    lines = stdout.splitlines()
    assert lines[0].startswith("route graph derived from the map alone (")
    assert f"route graph → {graph}" in lines and f"preview → {preview}" in lines
    with Image.open(preview) as image:
        assert image.format == "PNG" and max(image.size) >= 1000
    first = out.read_bytes()
    assert run(capsys, "site", "import", site[0], "--graph", graph, "--out", out)[0] == 0
    assert out.read_bytes() == first  # the file records this very command


def test_a_preview_of_a_given_graph(tmp_path, site, capsys):
    preview = tmp_path / "p.png"
    code, _, _ = run(capsys, "site", "import", site[0], "--graph", site[1], "--out", tmp_path / "s.toml",
                     "--preview", preview)
    assert code == 0 and preview.read_bytes().startswith(b"\x89PNG")
