"""Testing logged plans from a CSV file in the paper's column format (``python -m robot test-plans``)."""

from __future__ import annotations

import collections
from pathlib import Path

import pandas as pd
import torch
from tqdm import tqdm

from robot.experiment.episodes import PLAN_FIELDS, read_csv
from robot.experiment.loop import PlanTester, safe_test
from robot.tester.plans import Plans, remap

VERDICT_COLUMNS = ("plan_id", "passed", "first_failing_stage", "milk_end_z", "reason")


def plans_of(frame: pd.DataFrame) -> torch.Tensor:
    """``[B, 5]`` plan tensor (counter x, y, table x, y, arm code) of a :func:`read_csv` frame."""
    columns = [frame[name].to_numpy(dtype=float) for name in PLAN_FIELDS] + [
        frame["arm_encoded"].to_numpy(float)
    ]
    return torch.tensor(list(zip(*columns, strict=True)), dtype=torch.float64).reshape(len(frame), 5)


def check_plan_file(
    path: str | Path,
    world: str,
    out: str | Path,
    *,
    tau: float = 0.7,
    batch: int = 256,
    progress: bool = True,
    tester: PlanTester | None = None,
    coordinates: str | None = None,
) -> collections.Counter:
    """Test every plan of ``path`` in world ``world`` in batches of ``batch``; write the verdicts CSV
    (:data:`VERDICT_COLUMNS`) to ``out``; return the count per first failing stage (None = passed).
    ``coordinates`` names the world whose frame the file's approaches are given in (default: ``world``);
    plans are remapped from it (``robot.plans.remap``). A tester fault fails only the plans it concerns
    (stage ``tester_error``)."""
    frame = read_csv(path)
    if tester is None:
        from robot.experiment.tester_judge import RobotTester

        tester = RobotTester(world, tau)
    plans = plans_of(frame)
    if coordinates is not None and coordinates != world:
        plans = remap(Plans.from_tensor(plans), coordinates, world).to_tensor()
    rows = []
    for start in tqdm(
        range(0, len(plans), batch), desc=f"testing {Path(path).name}", disable=not progress, unit="batch"
    ):
        verdicts, _ = safe_test(tester, plans[start : start + batch])
        for j in range(len(verdicts.passed)):
            rows.append(
                {
                    "plan_id": frame["plan_id"].iloc[start + j],
                    "passed": bool(verdicts.passed[j]),
                    "first_failing_stage": verdicts.stage[j],
                    "milk_end_z": float(verdicts.z[j]),
                    "reason": verdicts.reason[j],
                }
            )
    result = pd.DataFrame(rows, columns=list(VERDICT_COLUMNS))
    result.to_csv(out, index=False)
    return collections.Counter(
        None if passed else stage
        for passed, stage in zip(result["passed"], result["first_failing_stage"], strict=True)
    )
