"""The design sweep: its ranges, its variants, and the paper's steady state against the measured one."""

from __future__ import annotations

import csv
import io
import json
import math

import pytest

from tests.scenes import audit_graph, audit_layout, benchmark_train, make_train
from trailerplan.errors import InvalidRequestError, InvalidTrainError
from trailerplan.fleet.audit import AuditOptions, serial_runner
from trailerplan.fleet.sweep import (
    MAX_VARIANTS,
    Vary,
    measured_steady_offtracking,
    parse_vary,
    run_sweep,
    vary_train,
    write_sweep,
)
from trailerplan.maps.refs import InlineLayout
from trailerplan.maps.routegraph import route_graph_from_doc


def _paper(radius: float, n: int, link: float, offset: float) -> float:
    """Off-tracking of the last of n equal off-axle trailers on a circle: R_i^2 = R_{i-1}^2 + D^2 - L^2."""
    return radius - math.sqrt(radius**2 + n * (offset**2 - link**2))


def test_vary_reads_ranges_and_caps_them():
    assert parse_vary("hitch_offset=0.1:0.9:0.1").values() == (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
    one = parse_vary("link_length[2]=0.4:0.6:0.1")
    assert one.index == 2 and one.values() == (0.4, 0.5, 0.6) and "trailers[2]" in one.label
    assert parse_vary("trailers=1:4:1").values() == (1, 2, 3, 4)
    for bad, match in [
        ("hitch_ofset=0.1:0.9:0.1", "unknown key 'hitch_ofset'; did you mean 'hitch_offset'"),
        ("hitch_offset=0.1:0.9", "START:STOP:STEP"),
        ("hitch_offset=0.9:0.1:0.1", "START <= STOP"),
        ("hitch_offset=0.1:0.9:0", "STEP > 0"),
        ("hitch_offset=0:nan:0.1", "finite"),
        (
            f"hitch_offset=0:{MAX_VARIANTS}:1",
            f"{MAX_VARIANTS + 1} variants, over the limit of {MAX_VARIANTS}",
        ),
        ("trailers[1]=1:3:1", "takes no index"),
        ("trailers=1:2.5:0.5", "whole numbers"),
        ("hitch_offset", "KEY=START:STOP:STEP"),
    ]:
        with pytest.raises(InvalidRequestError, match=match) as info:
            parse_vary(bad)
        assert info.value.field == "--vary"


def test_variants_change_only_what_they_name():
    train = benchmark_train()
    one = vary_train(train, Vary("hitch_offset", 0.1, 0.9, 0.1, index=1), 0.8)
    assert [t.hitch_offset for t in one.trailers] == [0.5, 0.8, 0.5]
    every = vary_train(train, Vary("max_hitch_angle", 0.5, 1.0, 0.1), 0.9)
    assert [t.max_hitch_angle for t in every.trailers] == [0.9] * 3
    more = vary_train(train, Vary("trailers", 1, 5, 1), 5)
    assert len(more.trailers) == 5 and more.trailers[4] == train.trailers[2]
    assert vary_train(train, Vary("trailers", 0, 1, 1), 0).trailers == ()
    with pytest.raises(InvalidTrainError, match="must be 0 for an on_axle hitch") as info:
        vary_train(make_train("on_axle", 2, 0.8), Vary("hitch_offset", 0.1, 0.2, 0.1), 0.1)
    assert info.value.field == "trailers[0].hitch_offset"
    with pytest.raises(InvalidTrainError, match="no trailers\\[5\\]"):
        vary_train(train, Vary("link_length", 0.1, 0.2, 0.1, index=5), 0.1)


@pytest.mark.parametrize("offset", [0.1, 0.3, 0.5, 0.7, 0.9])
def test_the_measured_steady_state_matches_the_papers_formula(offset):
    train = make_train("off_axle", 3, 0.5, offset)
    got = measured_steady_offtracking(train, 1.2)
    assert got == pytest.approx(_paper(1.2, 3, 0.5, offset), abs=0.02)


def test_a_hitch_offset_sweep_finds_the_papers_optimum_on_the_hall(tmp_path):
    ref = InlineLayout(audit_layout(), "audit-hall")
    graph = route_graph_from_doc(audit_graph(), "hall")
    sweep = run_sweep(
        ref,
        benchmark_train(),
        graph,
        parse_vary("hitch_offset=0.1:0.9:0.2"),
        AuditOptions(fallback_time_s=0.0),
        lambda: serial_runner,
    )
    doc = write_sweep(sweep, tmp_path)
    rows = doc["rows"]
    assert [r["value"] for r in rows] == [0.1, 0.3, 0.5, 0.7, 0.9]
    turn = doc["tightest_turn"]
    # Every turn of the hall turns 90° on a 1.2 m arc; the first such turn by id is the tightest.
    assert turn["radius_m"] == 1.2 and abs(turn["turn_deg"]) == 90.0
    for r in rows:
        paper = _paper(1.2, 3, 0.5, r["value"])
        assert r["formula_offtracking_m"] == pytest.approx(paper, abs=1e-4)
        assert r["steady_offtracking_m"] == pytest.approx(paper, abs=0.02)
        assert 0 < r["share_drivable"] <= 1
    least = min(rows, key=lambda r: abs(r["steady_offtracking_m"]))
    assert least["value"] == 0.5 and abs(least["steady_offtracking_m"]) < 0.01
    # A 90° turn is too short for the train to settle: as driven, off-tracking is not the steady one.
    assert any(abs(r["max_offtracking_m"] - r["steady_offtracking_m"]) > 0.05 for r in rows)
    assert doc["prediction"]["optimum"] == 0.5 and "D = L" in doc["prediction"]["optimum_label"]
    table = (tmp_path / "sweep.md").read_text().splitlines()
    assert len(table) == 2 + 5 and table[0].startswith("| hitch_offset |")
    assert len(list(csv.DictReader(io.StringIO((tmp_path / "sweep.csv").read_text())))) == 5
    assert json.loads((tmp_path / "sweep.json").read_text())["rows"] == rows
    assert (tmp_path / "sweep.png").read_bytes()[:4] == b"\x89PNG"
