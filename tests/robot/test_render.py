"""Top-down PNGs: written, sized, and coloured by verdict."""

import matplotlib.image as mpimg
import numpy as np
import torch

from robot.tester.plans import OPEN_PLAN_SPACE
from robot.tester.render import render, render_panels
from robot.tester.stages import STAGES
from robot.tester.tester import TestReport
from robot.worlds.loader import load_world


def _report(passed):
    n = len(passed)
    stages = torch.tensor(passed)[:, None].expand(n, len(STAGES)).clone()
    first = [None if p else "grasp" for p in passed]
    stages[~torch.tensor(passed), 1:] = False
    nan = torch.full((n,), float("nan"), dtype=torch.float64)
    return TestReport(
        passed=torch.tensor(passed),
        first_failing_stage=first,
        stage_passed=stages,
        clearance=torch.zeros(n, 5, dtype=torch.float64),
        closest=[[""] * 5] * n,
        ik_position_error=torch.zeros(n, 2, dtype=torch.float64),
        z=nan,
        reason=[None] * n,
        seconds=0.0,
        seconds_per_plan=0.0,
        stages=tuple(STAGES),
    )


def _has_color(image, rgb, tolerance=0.08):
    return bool((np.abs(image[..., :3] - np.array(rgb)) < tolerance).all(-1).any())


def test_world_picture_is_written(tmp_path):
    path = render(load_world("apartment"), tmp_path / "a.png")
    image = mpimg.imread(path)
    assert image.shape[0] > 300 and image.shape[1] > 300


def test_plans_are_green_or_red(tmp_path):
    plans = OPEN_PLAN_SPACE.sample(6, seed=0)
    green, red = (0x1A / 255, 0x98 / 255, 0x50 / 255), (0xD7 / 255, 0x30 / 255, 0x27 / 255)
    only_failed = mpimg.imread(render(load_world("open"), tmp_path / "f.png", plans, _report([False] * 6)))
    assert _has_color(only_failed, red) and not _has_color(only_failed, green)
    mixed = mpimg.imread(
        render_panels(
            [(load_world("open"), plans, _report([True, False] * 3)), (load_world("apartment"), None, None)],
            tmp_path / "m.png",
        )
    )
    assert _has_color(mixed, red) and _has_color(mixed, green)
    assert mixed.shape[1] > only_failed.shape[1]  # two panels side by side


def test_report_rows_align_with_the_first_plans(tmp_path):
    plans = OPEN_PLAN_SPACE.sample(6, seed=0)
    path = render(load_world("open"), tmp_path / "s.png", plans[:2], _report([True, True, False, False, False, False]))
    green = (0x1A / 255, 0x98 / 255, 0x50 / 255)
    assert _has_color(mpimg.imread(path), green)
