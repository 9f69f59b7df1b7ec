"""The motion model's strict twin against the final check between samples."""

import numpy as np
import pytest

from tests.scenes import TRACTOR, tractor_in_hall
from trailerplan.planner.motion import VERIFY_SLACK_M, MotionModel


def _hall_with_wall() -> MotionModel:
    # A wall whose lower face is the line y = 5 exactly.
    return tractor_in_hall((0, 0, 20, 10), (2, 5, 18, 6))


@pytest.mark.parametrize("gap_mm", [0.5, 1.0, 1.5, 1.9, 2.2, 3.0, 4.5, 6.0])
def test_what_the_strict_model_refuses_the_final_check_refuses_too(gap_mm):
    model = _hall_with_wall()
    half_width = TRACTOR["width"] / 2
    y = 5.0 - half_width - gap_mm / 1000
    # Along the wall, every sample the same gap from it.
    start, target = np.array([4.0, y, 0.0]), np.array([12.0, y, 0.0])
    ok, poses = model.motion(start, target)
    strict_ok, _ = model.strict().motion(start, target)
    assert ok  # the samples themselves are clear of the wall
    if not strict_ok:
        assert not model.verify(poses)
    # The twin refuses exactly the samples within its slack of the wall.
    assert strict_ok == (gap_mm > VERIFY_SLACK_M * 1000 + 0.05)


def test_the_strict_model_counts_its_own_motions():
    model = _hall_with_wall()
    strict = model.strict()
    assert strict is model.strict() and strict.strict() is strict
    model.motion(np.array([4.0, 2.0, 0.0]), np.array([8.0, 2.0, 0.0]))
    strict.motion(np.array([4.0, 2.0, 0.0]), np.array([8.0, 2.0, 0.0]))
    assert (model.motions_checked, strict.motions_checked, model.all_motions) == (1, 1, 2)
