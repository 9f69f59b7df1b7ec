"""The one reader of user YAML: aliases are refused where they stand, everything else reads as before."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from trailerplan._parse import MAX_YAML_VALUES, parse_text
from trailerplan.errors import InvalidMapError, InvalidTrainError

REPO = Path(__file__).resolve().parents[1]


def laughs(levels: int = 8) -> str:
    """A list whose last item is ``9 ** levels`` leaves, written in a few hundred bytes with aliases."""
    items = ["&l0 [" + ",".join(["lol"] * 9) + "]"]
    items += [f"&l{k} [" + ",".join([f"*l{k - 1}"] * 9) + "]" for k in range(1, levels)]
    return "[" + ",".join(items) + "]"


def _refusal(text: str, **kw) -> InvalidMapError:
    with pytest.raises(InvalidMapError) as info:
        parse_text(text, "yaml", InvalidMapError, source="m.yaml", **kw)
    return info.value


def test_billion_laughs_is_refused_from_its_expanded_size_and_fast():
    text = f"image: m.pgm\nmode: {laughs()}\n"
    assert len(text) < 400  # 43 million leaves
    t0 = time.process_time()
    err = _refusal(text)
    assert time.process_time() - t0 < 0.5
    assert str(err) == f"m.yaml: its YAML aliases (*name) expand it to over {MAX_YAML_VALUES} values"
    assert "lol" not in str(err)
    err = _refusal(text, field="body")
    assert err.field == "body"


def test_aliases_within_the_budget_read_as_copies():
    # yaml.dump writes anchors and aliases for shared lists: such files must still load.
    import yaml

    pose = [6.0, 4.0, 0.0]
    doc = {"missions": [{"id": "a", "start": pose}, {"id": "b", "start": pose}]}
    text = yaml.safe_dump(doc)
    assert "&id001" in text and "*id001" in text
    assert parse_text(text, "yaml", InvalidMapError, source=None) == doc
    assert parse_text("a: &x {k: 1}\nb:\n  <<: *x\n", "yaml", InvalidMapError, source=None) == {
        "a": {"k": 1},
        "b": {"k": 1},
    }
    # Just over the budget, in a file of a few hundred bytes: refused.
    assert len(laughs(6)) < 300  # 9**6 = 531441 leaves
    _refusal(laughs(6))
    assert parse_text(laughs(5), "yaml", InvalidMapError, source=None)[-1] is not None  # 59049


def test_anchors_without_aliases_and_plain_yaml_read_as_before():
    assert parse_text("a: &x 1\nb: [2, {c: 3}]\n", "yaml", InvalidMapError, source=None) == {
        "a": 1,
        "b": [2, {"c": 3}],
    }
    # Still the safe loader: no Python objects.
    with pytest.raises(InvalidTrainError, match="could not determine a constructor"):
        parse_text("!!python/object/apply:os.system [ls]", "yaml", InvalidTrainError, source="t.yaml")


def test_syntax_problems_quoting_the_input_are_cut():
    err = _refusal("a: !<" + "t" * 100_000 + "> 1\n")
    assert "is not valid YAML (line 1, column 4: could not determine a constructor" in str(err)
    assert len(str(err)) < 200


def test_no_file_we_ship_uses_anchors():
    # Refusing aliases costs nothing only if none of our own files needs them.
    files = [
        p
        for folder in ("examples", "maps/data", "service/trains", "tests")
        for p in (REPO / folder).rglob("*")
        if p.suffix in (".yaml", ".yml")
    ]
    assert len(files) >= 10
    for path in files:
        assert parse_text(path.read_bytes(), "yaml", InvalidMapError, source=str(path)) is not None
