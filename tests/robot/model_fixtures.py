"""Shared helpers of the robot model tests: the bundled model and, when ../shared exists, the real PR2."""

from functools import lru_cache
from pathlib import Path

import pytest

from robot.model.pr2 import RobotModel, load_robot

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
REAL_URDF = SHARED / "pr2_description" / "pr2.urdf"
needs_real_pr2 = pytest.mark.skipif(not REAL_URDF.is_file(), reason=f"{REAL_URDF} is not available")


@lru_cache(maxsize=1)
def bundled_model() -> RobotModel:
    return load_robot()


@lru_cache(maxsize=1)
def real_model() -> RobotModel:
    """The real PR2 as published (callers are marked ``needs_real_pr2``)."""
    return load_robot(REAL_URDF)
