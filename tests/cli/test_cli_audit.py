"""``trailerplan audit`` as a user runs it: the outputs, exit codes 0 / 1 / 2, and a sweep."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.scenes import audit_graph, audit_layout

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def run(*args, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "trailerplan.cli", *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture
def hall(tmp_path):
    (tmp_path / "hall.geojson").write_text(json.dumps(audit_layout()))
    (tmp_path / "graph.geojson").write_text(json.dumps(audit_graph()))
    return tmp_path


def _audit(hall, *extra, graph="graph.geojson"):
    return run(
        "audit",
        "--map",
        str(hall / "hall.geojson"),
        "--train",
        str(EXAMPLES / "tugger3.yaml"),
        "--graph",
        str(hall / graph),
        "--out",
        str(hall / "out"),
        "--workers",
        "1",
        *extra,
    )


def test_an_audit_with_failures_writes_everything_and_exits_1(hall):
    proc = _audit(hall, "--fallback-time", "0", "--png")
    assert proc.returncode == 1, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["moves"] == 18 and summary["drivable"] == 13 and summary["failures"] == 5
    assert "5 of 18 moves not drivable as drawn" in proc.stderr
    for name in ("audit.json", "audit.csv", "audit.geojson", "report.html", "audit.png"):
        assert (hall / "out" / name).stat().st_size > 0, name


def test_a_network_the_train_fits_exits_0(hall):
    # A loop road north of the pillar: five lanes and five turns (four left, one straight on).
    nodes = {1: (3, 9), 2: (20, 9), 3: (20, 15), 4: (3, 15), 6: (20, 12)}
    loop = {10: (1, 2), 11: (2, 6), 12: (6, 3), 13: (3, 4), 14: (4, 1)}
    (hall / "loop.geojson").write_text(json.dumps(audit_graph(loop, nodes)))
    proc = _audit(hall, "--fallback-time", "0", graph="loop.geojson")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["share_drivable"] == 1.0


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--workers", "0"], "--workers: must lie in 1..256, got 0"),
        (["--clearance", "-1"], "--clearance: must be a number in [0, 2]"),
        (["--fallback-time", "1e9"], "--fallback-time: must be a number in [0, 60]"),
        (["--vary", "hitch=1:2:1"], "--vary: unknown key 'hitch'"),
        (["--vary", "trailers=0:99:1"], "--vary: makes 100 variants"),
    ],
)
def test_bad_flags_exit_2_with_one_line(hall, extra, needle):
    proc = _audit(hall, *extra)
    assert proc.returncode == 2 and needle in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr


def test_a_graph_with_a_missing_node_exits_2_naming_the_feature(hall):
    bad = audit_graph()
    bad["features"][8]["properties"]["startid"] = 99
    (hall / "bad.geojson").write_text(json.dumps(bad))
    proc = _audit(hall, graph="bad.geojson")
    assert proc.returncode == 2
    assert "bad.geojson: features[8].properties.startid: edge 10 starts at node 99" in proc.stderr
    assert not (hall / "out" / "audit.json").exists()


def test_a_sweep_prints_its_rows_and_writes_table_and_plot(hall):
    proc = _audit(hall, "--vary", "hitch_offset=0.3:0.7:0.2")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert [r["value"] for r in doc["rows"]] == [0.3, 0.5, 0.7]
    assert min(doc["rows"], key=lambda r: abs(r["steady_offtracking_m"]))["value"] == 0.5
    for name in ("sweep.json", "sweep.csv", "sweep.md", "sweep.png"):
        assert (hall / "out" / name).stat().st_size > 0, name


def test_a_variant_that_is_no_train_is_refused_before_any_audit(hall):
    spec = hall / "onaxle.yaml"
    spec.write_text((EXAMPLES / "onaxle6.yaml").read_text())
    proc = run(
        "audit",
        "--map",
        str(hall / "hall.geojson"),
        "--train",
        str(spec),
        "--graph",
        str(hall / "graph.geojson"),
        "--out",
        str(hall / "out"),
        "--vary",
        "hitch_offset=0.1:0.2:0.1",
    )
    assert proc.returncode == 2 and "hitch_offset=0.1" in proc.stderr and "on_axle" in proc.stderr, (
        proc.stderr
    )
