"""How messages show values from the input: short, and without walking them."""

from __future__ import annotations

import datetime
import time

import pytest

from trailerplan.errors import closest, shown, suggest


@pytest.mark.parametrize(
    ("value", "text"),
    [
        ("trinry", "'trinry'"),
        ("it's", '"it\'s"'),
        ("x" * 38, "'" + "x" * 38 + "'"),  # 40 with its quotes: whole
        ("x" * 39, "'" + "x" * 35 + "...'"),
        ('"' + "'" * 60, "'\"" + "\\'" * 17 + "...'"),  # escapes count towards the 40
        ("\ud800", "'\\ud800'"),
        (None, "None"),
        (False, "False"),
        (1e308, "1e+308"),
        (-(2**63), "-9223372036854775808"),
        (2**64, "an integer of 20 digits"),
        (10**4000, "an integer of 4001 digits"),
        (-(10**99), "an integer of 100 digits"),
        (b"abc", "3 bytes"),
        ({}, "a mapping of 0 keys"),
        ([1], "a list of 1 item"),
        ((1, 2), "a list of 2 items"),
        ({1, 2, 3}, "a set of 3 items"),
        (datetime.date(2026, 12, 17), "a date"),
        (object(), "an object"),
    ],
)
def test_shown(value, text):
    assert shown(value) == text
    assert len(shown(value)) <= 40


def test_shown_never_walks_a_shared_tree():
    # What a billion-laughs YAML builds: 9 ** 9 leaves over nine shared lists.
    tree: list = ["lol"] * 9
    for _ in range(8):
        tree = [tree] * 9
    t0 = time.process_time()
    assert shown(tree) == "a list of 9 items"
    assert shown({"mode": tree}) == "a mapping of 1 key"
    assert time.process_time() - t0 < 0.01


def test_suggestions_look_only_at_strings_of_a_sensible_length():
    tree: list = ["trinary"] * 9
    for _ in range(8):
        tree = [tree] * 9
    t0 = time.process_time()
    assert closest(tree, ["trinary", "scale"]) is None  # str() of it would be gigabytes
    assert suggest(tree, ["trinary", "scale"]) == "; valid: scale, trinary"
    assert closest("t" * 10_000_000, ["trinary"]) is None
    assert time.process_time() - t0 < 0.05
    assert closest("trinry", ["trinary", "scale"]) == "trinary"
    assert suggest("of_axle", ["off_axle", "on_axle"]).startswith("; did you mean 'off_axle'?")
