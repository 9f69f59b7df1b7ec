import json
import subprocess
import sys


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "trailerplan.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_maps_list():
    proc = run("maps", "list")
    assert proc.returncode == 0, proc.stderr
    names = {m["name"]: m for m in json.loads(proc.stdout)["maps"]}
    assert set(names) == {"nav2-warehouse", "nav2-depot", "aws-small-warehouse", "demo-warehouse"}
    assert names["nav2-warehouse"]["resolution_m"] == 0.03
    assert names["nav2-warehouse"]["bounds"][0] == -15.1


def test_maps_info_and_render(tmp_path):
    info = json.loads(run("maps", "info", "nav2-warehouse").stdout)
    assert info["size_cells"] == {"width": 1006, "height": 1674}
    assert 100 < info["obstacle_count"] < 20000
    out = tmp_path / "m.png"
    proc = run("maps", "render", "demo-warehouse", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert out.read_bytes()[:4] == b"\x89PNG"


def test_maps_info_bad_file_exits_2(tmp_path):
    bad = tmp_path / "broken.yaml"
    bad.write_text(
        "image: nothing.pgm\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\n"
    )
    proc = run("maps", "info", str(bad))
    assert proc.returncode == 2
    assert "broken.yaml: image: image nothing.pgm cannot be read" in proc.stderr
    assert "Traceback" not in proc.stderr
