"""A log of executed plans as the training data of a run (``--train-log``), instead of a collection.

The log is a CSV in the paper's column format (``robot.experiment.episodes.read_csv``: plan_id, pick_arm,
arm_encoded, the four approach coordinates and milk_end_x/y/z), its approaches in the training world's frame.
What it says about each plan is what the tester would have said at the end: the carton's final height.
A plan succeeded where ``milk_end_z >= tau``; one with a lower final height failed on the outcome (the
registered stage that judges it, ``placed_height``, so that its height is its effect, as for a tested
plan); one without a final height never delivered the carton (stage ``LOGGED_FAILURE``, effect 0).
"""

from __future__ import annotations

import math

import pandas as pd
import torch

from robot.errors import EpisodeStoreError
from robot.experiment.episodes import ARM_NAMES, PLAN_FIELDS
from robot.experiment.loop import Attempt
from robot.tester.stages import STAGES
from robot.worlds.loader import World

LOGGED_FAILURE = "logged_failure"  # the log records no final height: the carton was not delivered


def logged_attempts(frame: pd.DataFrame, tau: float, source: str, world: World) -> list[Attempt]:
    """One attempt per row of a validated log ``frame`` (``read_csv``), iteration = row number, verdict from
    its final height against ``tau``; its approaches lie in the training ``world``.

    Raises:
        EpisodeStoreError: an approach lies outside the training world's bounds (the log is in another frame
            or unit; names the first row and the count), or no plan of the log succeeded (the planning
            distribution p(C | success) would be undefined); names ``source`` and tau.
    """
    _require_inside(frame, source, world)
    z = frame["milk_end_z"].to_numpy(dtype=float)
    passed = z >= tau  # NaN compares False
    if not passed.any():
        recorded = z[~pd.isna(z)]
        highest = (f"the highest final height is {float(recorded.max())} m" if len(recorded)
                   else "it records no final height")
        raise EpisodeStoreError(f"{source}: no plan of the log succeeded (milk_end_z >= tau = {tau:g} m); {highest}")
    outcome = next(stage.name for stage in STAGES if stage.judges_outcome)
    arm = frame["pick_arm"].map(ARM_NAMES.index).to_numpy(dtype=float)
    plans = torch.tensor(frame[list(PLAN_FIELDS)].to_numpy(dtype=float), dtype=torch.float64)
    plans = torch.cat([plans, torch.tensor(arm, dtype=torch.float64)[:, None]], dim=1)
    end_x, end_y = frame["milk_end_x"].to_numpy(dtype=float), frame["milk_end_y"].to_numpy(dtype=float)
    return [
        Attempt(
            iteration=row,
            attempt=1,
            plan=plans[row],
            passed=bool(passed[row]),
            stage=None if passed[row] else (LOGGED_FAILURE if math.isnan(z[row]) else outcome),
            z=float(z[row]),
            end_xy=(float(end_x[row]), float(end_y[row])),
            time_s=0.0,
            prep_time_s=0.0,
            corrected=False,
            out_of_support=False,
            reason=f"logged as plan {frame['plan_id'].iloc[row]}",
        )
        for row in range(len(frame))
    ]


def _require_inside(frame: pd.DataFrame, source: str, world: World) -> None:
    """Raises where an approach of the log lies outside ``world``'s bounds: no plan of that world does."""
    for approach, columns in (("counter", list(PLAN_FIELDS[:2])), ("table", list(PLAN_FIELDS[2:4]))):
        outside = ~world.in_bounds(frame[columns].to_numpy(dtype=float))
        if outside.any():
            row = int(outside.nonzero()[0][0])
            raise EpisodeStoreError(
                f"{source}: row {row + 1} (plan {frame['plan_id'].iloc[row]}; row 1 is the first below the "
                f"header): the {approach} approach "
                f"{tuple(float(v) for v in frame[columns].iloc[row])} lies outside the training world "
                f"{world.name!r} (bounds {world.bounds}), as do {int(outside.sum())} of {len(frame)} rows; a log "
                "holds approaches in the training world's frame (--train-world), in metres"
            )
