"""The one reader of user YAML: aliases are refused where they stand, everything else reads as before."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from trailerplan._parse import parse_text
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


def test_billion_laughs_is_refused_at_its_first_alias_and_fast():
    text = f"image: m.pgm\nmode: {laughs()}\n"
    assert len(text) < 400  # 43 million leaves
    t0 = time.process_time()
    err = _refusal(text)
    assert time.process_time() - t0 < 0.5
    assert err.field == "mode[1][0]"
    assert str(err) == "m.yaml: mode[1][0]: YAML aliases (*l0) are not allowed (line 2, column 55)"
    assert "lol" not in str(err)


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("a: &x 1\nb: *x\n", "b"),  # a plain value
        ("a: &x {k: 1}\nb:\n  <<: *x\n", "b.<<"),  # a merge key is an alias too
        ("trailers:\n  - &t {hitch: on_axle}\n  - *t\n", "trailers[1]"),
        ("*x\n", None),  # the whole document (and an undefined anchor: refused all the same)
        ("? &k [a]\n: 1\n? *k\n: 2\n", None),  # a key: the path is its mapping's
    ],
)
def test_an_alias_anywhere_is_refused_naming_its_place(text, field):
    err = _refusal(text)
    assert err.field == field
    assert "YAML aliases (*" in err.problem and "are not allowed (line" in err.problem


def test_the_callers_field_comes_first_and_long_names_are_cut():
    anchor = "a" * 500
    err = _refusal(f"x: &{anchor} 1\n{'k' * 300}: *{anchor}\n", field="body")
    assert err.field is not None and err.field.startswith("body.'kkk") and len(err.field) < 60
    assert len(str(err)) < 200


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
