"""The README's examples are run, and what they show is what they print (issue 28 item 4).

Every ``console`` block of README.md is found and run, in order, in one scratch
directory against one real server on a loopback port (``127.0.0.1:8000`` in a
block stands for it); the rules of the comparison (numbers at their shown
precision, elisions, masked ids and times) are bench/readme_blocks.py's, and
``python bench/readme_blocks.py --write`` regenerates the blocks in place.
Blocks marked ``<!-- readme: vehicle -->`` need an MQTT vehicle, ``postgres`` ones a
PostgreSQL server of the reader's, and are
skipped; ``<!-- readme: slow -->`` ones run with TRAILERPLAN_README_SLOW=1.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys

import pytest

from bench.readme_blocks import README, ROOT, blocks, compare, regenerate, run_block, workdir
from tests.service.server import Server

BLOCKS = blocks(README.read_text())


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    base = tmp_path_factory.mktemp("readme")
    srv = Server(base / "server", workers=1).start()
    try:
        yield workdir(base / "work"), srv
    finally:
        srv.stop()


def test_the_tools_the_blocks_use_are_installed():
    # .ci/run installs them; a README block that pipes through jq must not pass by skipping.
    missing = [tool for tool in ("bash", "jq", "curl") if shutil.which(tool) is None]
    assert missing == [], f"the README's blocks need {missing} (.ci/run installs them)"


def test_the_readme_has_blocks_to_run():
    runnable = [b for b in BLOCKS if not b.tag]
    assert len(runnable) >= 8 and sum(len(b.commands) for b in runnable) >= 15
    assert any("curl" in c.text for b in runnable for c in b.commands)


@pytest.mark.parametrize("block", BLOCKS, ids=[f"line-{b.line}" for b in BLOCKS])
def test_block_prints_what_it_shows(block, scene):
    if block.tag == "vehicle":
        pytest.skip("needs a vehicle on an MQTT broker (tests/vda5050 drive the same flow)")
    if block.tag == "postgres":
        pytest.skip("needs a PostgreSQL server (tests/service/test_backup.py imports into a real one)")
    if block.tag == "slow" and not os.environ.get("TRAILERPLAN_README_SLOW"):
        pytest.skip("takes minutes; TRAILERPLAN_README_SLOW=1 runs it")
    cwd, srv = scene
    printed = run_block(block, cwd, srv.url)
    problems = [
        f"$ {cmd.text.splitlines()[0]}: {p}"
        for cmd, out in zip(block.commands, printed, strict=True)
        for p in compare(cmd.shown, out)
    ]
    assert problems == [], "\n".join(problems) + "\n(python bench/readme_blocks.py --write regenerates them)"


ANALYZE = """```console
$ trailerplan analyze --train examples/onaxle6.yaml --radius 3
{
  "radius_m": 3.0,
  "trailers": [
    ... 5 more ...,
    {
      "hitch_angle_rad": 0.523598776,
      "radius_m": 1.732050808,
      "offtracking_m": 1.267949192,
      "stable": true,
      "equilibria": [...]
    }
  ]
}
```
"""


def test_the_comparison_catches_drift_and_masks_ids_and_times():
    shown = ANALYZE.split("\n", 2)[2].rsplit("```", 1)[0].strip()
    printed = subprocess.run(
        [sys.executable, "-m", "trailerplan.cli", "analyze", "--train", "examples/onaxle6.yaml",
         "--radius", "3"], cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    assert compare(shown, printed) == []
    drifted = shown.replace("1.267949192", "1.267949", 1)  # the same to 6 decimals: agrees
    assert compare(drifted, printed) == []
    drifted = shown.replace("1.267949192", "1.367949192", 1)
    assert len(compare(drifted, printed)) == 1 and "1.367949192" in compare(drifted, printed)[0]
    assert regenerate(drifted, printed) == shown
    assert "shape" in compare(shown.replace('"stable": true', '"stable": false', 1), printed)[0]
    # Ids and times match any value; other numbers do not.
    assert (
        compare(
            '{"id": "' + "a" * 32 + '", "total_time_s": 1.5}',
            '{"id": "' + "b" * 32 + '", "total_time_s": 9.1}',
        )
        == []
    )
    assert compare('{"length_m": 1.5}', '{"length_m": 9.1}') != []
    csv = "id,planning_time_s,length_m\na,0.01,2.5"
    assert compare(csv, "id,planning_time_s,length_m\na,0.07,2.5") == []
    assert compare(csv, "id,planning_time_s,length_m\na,0.01,2.6") != []


def test_the_script_fails_on_a_drifted_block_and_writes_it_right(tmp_path):
    copy = tmp_path / "README.md"
    copy.write_text("Intro.\n\n" + ANALYZE.replace("1.732050808", "1.832050808"))
    script = [sys.executable, str(ROOT / "bench" / "readme_blocks.py"), str(copy)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(script, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 1 and "shown 1.832050808, printed 1.732050808" in proc.stderr
    assert subprocess.run([*script, "--write"], capture_output=True, env=env, timeout=300).returncode == 0
    assert copy.read_text() == "Intro.\n\n" + ANALYZE
    assert subprocess.run(script, capture_output=True, env=env, timeout=300).returncode == 0


def test_links_point_at_files_in_the_repository():
    text = README.read_text()
    links = re.findall(r"\]\(([^)\s]+)\)", text)
    local = [
        link.split("#")[0] for link in links if not re.match(r"[a-z]+:", link) and not link.startswith("#")
    ]
    assert local, "the README links no file"
    missing = [link for link in local if link and not (ROOT / link).exists()]
    outside = [link for link in local if (ROOT / link).resolve().is_relative_to(ROOT) is False]
    assert missing == [] and outside == []
    # Nothing outside a clone is named, in a link or in code: the paper is cited by its title.
    assert "../" not in "".join(local) and "../shared" not in text and "A Passive Multiple Trailer" in text


def test_a_copy_of_the_examples_dir_is_what_blocks_see(tmp_path):
    cwd = workdir(tmp_path / "w")
    assert (cwd / "examples" / "onaxle6.yaml").exists() and shutil.which(
        "trailerplan", path=str(cwd / ".bin")
    )
