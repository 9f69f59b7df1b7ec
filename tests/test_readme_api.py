"""The README's Python API block runs as shown, from the repository's root."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_python_api_block_runs_and_plans(monkeypatch):
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Python API") :]
    block = re.search(r"```python\n(.*?)```", section, re.S)
    assert block is not None
    scope: dict = {}
    monkeypatch.chdir(ROOT)  # the block names examples/ by a relative path
    exec(compile(block.group(1), "README.md", "exec"), scope)
    result, planner = scope["result"], scope["planner"]
    assert result.status == "solved" and planner.restart_processes == 2
    # The Planner's plan is the one-shot plan of the same request.
    once = scope["trailerplan"].plan(
        scope["warehouse"], scope["train"], start=(6, 4, 0), goal=(19.75, 19.5, 1.5708), seed=3
    )
    assert once.metrics["length_m"] == result.metrics["length_m"]
