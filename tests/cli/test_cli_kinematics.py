"""The analyze and simulate commands, run as a user runs them (a real subprocess)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def run(*args, check_code=None):
    proc = subprocess.run(
        [sys.executable, "-m", "trailerplan.cli", *args], capture_output=True, text=True, timeout=120
    )
    if check_code is not None:
        assert proc.returncode == check_code, proc.stderr
    return proc


def test_analyze_reproduces_fig9():
    out = json.loads(
        run("analyze", "--train", str(EXAMPLES / "onaxle6.yaml"), "--radius", "3", check_code=0).stdout
    )
    last = out["trailers"][-1]
    assert last["offtracking_m"] == pytest.approx(1.27, abs=0.005)
    assert last["stable"] is True
    assert out["trailers"][0]["hitch_angle_rad"] == pytest.approx(math.asin(1 / 3))


def test_analyze_too_small_radius_exits_2_with_message():
    proc = run("analyze", "--train", str(EXAMPLES / "onaxle6.yaml"), "--radius", "1.5", check_code=2)
    assert "radius" in proc.stderr and "too small" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_simulate_writes_file_and_png(tmp_path):
    out, png = tmp_path / "sim.json", tmp_path / "sim.png"
    run(
        "simulate",
        "--train",
        str(EXAMPLES / "tugger3.yaml"),
        "--reference",
        str(EXAMPLES / "four_segments.json"),
        "--out",
        str(out),
        "--png",
        str(png),
        check_code=0,
    )
    doc = json.loads(out.read_text())
    assert len(doc["max_tracking_error_m"]) == 3
    assert max(doc["max_tracking_error_m"]) < 0.35  # paper: 0.32 m for L = D
    assert doc["corridor"]["width_m"] == pytest.approx(doc["corridor"]["left_m"] + doc["corridor"]["right_m"])
    assert len(doc["poses"][0]) == 4
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{", "is not valid JSON"),
        ('{"segments": [{"spiral": 1}]}', "segments[0]"),
        ('{"segments": [{"arc": {"radius": -1, "angle": 1}}]}', "segments[0].arc.radius: must be positive"),
    ],
)
def test_simulate_bad_reference_exits_2(tmp_path, content, message):
    ref = tmp_path / "ref.json"
    ref.write_text(content)
    proc = run("simulate", "--train", str(EXAMPLES / "tugger3.yaml"), "--reference", str(ref), check_code=2)
    assert message in proc.stderr
    assert str(ref) in proc.stderr
    assert "Traceback" not in proc.stderr
