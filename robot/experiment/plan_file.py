"""Testing logged plans from a CSV file in the paper's column format (``python -m robot test-plans``)."""

from __future__ import annotations

import collections
import math
from pathlib import Path

import pandas as pd
import torch
from tqdm import tqdm

from robot.experiment.episodes import PLAN_FIELDS, completed, read_csv
from robot.experiment.tester_judge import TesterJudge
from robot.experiment.verdicts import Judge, safe_test
from robot.tester.plans import Plans, remap
from robot.worlds.loader import World
from torch_causal_pc import OutputPathError
from torch_causal_pc.core.files import atomic_write, check_output_path

VERDICT_COLUMNS = ("plan_id", "passed", "first_failing_stage", "milk_end_z", "reason")


def plans_of(frame: pd.DataFrame) -> torch.Tensor:
    """``[B, 5]`` plan tensor (counter x, y, table x, y, arm code) of a :func:`read_csv` frame."""
    columns = [frame[name].to_numpy(dtype=float) for name in PLAN_FIELDS] + [
        frame["arm_encoded"].to_numpy(float)
    ]
    return torch.tensor(list(zip(*columns, strict=True)), dtype=torch.float64).reshape(len(frame), 5)


def check_plan_file(
    path: str | Path,
    world: World | str | Path,
    out: str | Path,
    *,
    tau: float = 0.7,
    batch: int = 256,
    progress: bool = True,
    judge: Judge | None = None,
    coordinates: World | str | Path | None = None,
) -> collections.Counter:
    """Test every plan of a CSV file and write one verdict per plan.

    Args:
        path: plans in the paper's column format (``robot.experiment.episodes.read_csv``).
        world: the world to test them in (a World, a bundled world's name or a world file's path).
        out: the verdicts CSV to write (:data:`VERDICT_COLUMNS`; ``milk_end_z`` is the carton's final height,
            empty where the plan stopped at a geometric stage and never delivered it, as in a log of
            executions, ``robot.experiment.episodes.export_csv``).
        tau: success threshold (m) on the final height z.
        batch: plans per judge call.
        progress: show a progress bar.
        judge: who gives the verdicts (default: ``TesterJudge(world, tau)``, the PR2 tester).
        coordinates: the world whose frame the file's approaches are given in (default: ``world``); the
            plans are remapped from it (``robot.tester.plans.remap``).

    Returns:
        The count of plans per first failing stage (None = passed). A fault of the judge fails only the
        plans it concerns (stage ``tester_error``).

    Raises:
        EpisodeStoreError: the file is not a valid plans CSV (names the file, column and rows).
        WorldFileError: a world cannot be loaded.
        OutputPathError: ``out`` is a directory, device node, FIFO or socket, or the plans file itself
            (checked before any test).
        OSError: ``out`` cannot be written.
    """
    check_output_path(out)
    if Path(out).resolve() == Path(path).resolve():
        raise OutputPathError(f"{out}: is the plans file itself; the verdicts would replace the plans (choose "
                              "another --out)")
    frame = read_csv(path)
    judge = TesterJudge(world, tau) if judge is None else judge
    plans = plans_of(frame)
    if coordinates is not None and coordinates != world:
        plans = remap(Plans.from_tensor(plans), coordinates, world).to_tensor()
    rows = []
    for start in tqdm(
        range(0, len(plans), batch), desc=f"testing {Path(path).name}", disable=not progress, unit="batch"
    ):
        verdicts, _ = safe_test(judge, plans[start : start + batch])
        delivered = completed(verdicts.passed.numpy(), list(verdicts.stage))
        for j in range(len(verdicts.passed)):
            rows.append(
                {
                    "plan_id": frame["plan_id"].iloc[start + j],
                    "passed": bool(verdicts.passed[j]),
                    "first_failing_stage": verdicts.stage[j],
                    "milk_end_z": float(verdicts.z[j]) if delivered[j] else math.nan,
                    "reason": verdicts.reason[j],
                }
            )
    result = pd.DataFrame(rows, columns=list(VERDICT_COLUMNS))
    atomic_write(out, lambda temporary: result.to_csv(temporary, index=False))
    return collections.Counter(
        None if passed else stage
        for passed, stage in zip(result["passed"], result["first_failing_stage"], strict=True)
    )
