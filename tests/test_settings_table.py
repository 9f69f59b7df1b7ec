"""One table of settable options (planner.problem.SETTINGS), read by every front end."""

from __future__ import annotations

import dataclasses

import pytest

from trailerplan.cli import _build_parser
from trailerplan.errors import InvalidRequestError
from trailerplan.fleet.batch import FleetError, fleet_from_doc
from trailerplan.planner.problem import SETTINGS, Goal, PlanOptions, split_settings
from trailerplan.service.schemas import GoalIn, OptionsIn

TRAIN = {"tractor": {"kind": "car", "min_turning_radius": 1.2, "front": 0.6, "rear": 0.2, "width": 0.6}}


def test_the_http_models_have_exactly_the_tables_options_with_its_defaults():
    owned = {s.owner: set() for s in SETTINGS}
    for s in SETTINGS:
        owned[s.owner].add(s.name)
    assert set(OptionsIn.model_fields) == owned["options"]
    assert set(GoalIn.model_fields) - {"x", "y", "yaw"} == owned["goal"]
    for s in SETTINGS:
        model = OptionsIn if s.owner == "options" else GoalIn
        if s.name == "time_limit":
            continue  # over HTTP the server's own default applies
        assert model.model_fields[s.name].default == s.default, s.name


def test_every_setting_is_a_field_of_its_domain_value():
    names = {f.name for f in dataclasses.fields(PlanOptions)} | {f.name for f in dataclasses.fields(Goal)}
    assert {s.name for s in SETTINGS} <= names


def test_the_cli_has_a_flag_for_every_setting_and_the_same_defaults():
    plan = _build_parser()._subparsers._group_actions[0].choices["plan"]  # type: ignore[union-attr]
    flags = {opt: action for action in plan._actions for opt in action.option_strings}
    for s in SETTINGS:
        action = flags[s.flag or "--goal-tolerance"]
        if s.flag is not None:
            assert action.default == s.default, s.name
    assert flags["--goal-tolerance"].default == f"{Goal(0, 0, 0).tolerance_xy},{Goal(0, 0, 0).tolerance_yaw}"


@pytest.mark.parametrize("setting", [s.name for s in SETTINGS])
def test_a_fleet_file_can_set_every_option(setting):
    value = {s.name: s.default for s in SETTINGS}[setting]
    if isinstance(value, bool):
        value = not value
    elif setting == "planner":
        value = "kpiece"
    elif isinstance(value, int):
        value = value + 1
    else:
        value = value / 2
    doc = {
        "map": "demo-warehouse",
        "trains": {"t": TRAIN},
        "missions": [{"id": "m", "train": "t", "start": [6, 4, 0], "goal": [12, 4, 0]}],
        "defaults": {setting: value},
    }
    (mission,) = fleet_from_doc(doc, "fleet", None).missions
    owner = mission.job.options if setting in PlanOptions.__dataclass_fields__ else mission.job.goal
    assert getattr(owner, setting) == value


def test_unknown_settings_are_named_with_the_closest_everywhere():
    with pytest.raises(InvalidRequestError, match="did you mean 'straight_tolerance'"):
        split_settings({"straight_tolerence": 0.1})
    doc = {
        "map": "demo-warehouse",
        "trains": {"t": TRAIN},
        "missions": [{"id": "m", "train": "t", "start": [6, 4, 0], "goal": [12, 4, 0]}],
        "defaults": {"straight_tolerence": 0.1},
    }
    with pytest.raises(FleetError, match="did you mean 'straight_tolerance'"):
        fleet_from_doc(doc, "fleet", None)


def test_the_viewer_starts_with_the_default_margin():
    import re
    from pathlib import Path

    page = (Path(__file__).resolve().parents[1] / "render" / "static" / "index.html").read_text()
    value = re.search(r'<input id="clearance"[^>]*\svalue="([^"]+)"', page)
    assert value is not None and float(value.group(1)) == PlanOptions().clearance_m == 0.10
