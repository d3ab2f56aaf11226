"""Top-down PNG pictures of a world, optionally with tested plans drawn on it (matplotlib, Agg).

Boxes are filled by height (furniture light, walls dark) with their names; the object, the target and the
robot start are marked. Each plan is drawn as its counter approach (circle) and its table approach (square),
green when it passed, red when it failed, with the first failing stage's number (1, 2, ... in the report's
stage order) written next to the approach the stage is judged at (``Stage.approach``); optionally with the
planned base paths of the first plans (``robot.tester.base_planner.BasePaths``).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon, Rectangle  # noqa: E402

from robot.tester.base_planner import BasePaths  # noqa: E402
from robot.tester.plans import Plans  # noqa: E402
from robot.tester.tester import TestReport  # noqa: E402
from robot.worlds.loader import World  # noqa: E402

PASS_COLOR, FAIL_COLOR = "#1a9850", "#d73027"
FOOTPRINT = 0.668  # m, PR2 base square, drawn at the robot start


def draw_world(ax, world: World, *, labels: bool = True) -> None:
    """Draw the world's boxes, object, target and start on ``ax`` (metres, equal aspect)."""
    for box in world.boxes:
        corners = box.corners()[::2, :2][[0, 1, 3, 2]]  # the four bottom corners, in order around
        shade = "#555555" if box.size[2] > 1.5 else "#c8b27d"
        ax.add_patch(Polygon(corners, closed=True, facecolor=shade, edgecolor="black", lw=0.6, alpha=0.85))
        if labels and box.size[0] * box.size[1] > 0.05:
            ax.text(*box.center[:2], box.name, ha="center", va="center", fontsize=6)
    x, y, yaw = world.robot_start
    ax.add_patch(
        Rectangle(
            (x - FOOTPRINT / 2, y - FOOTPRINT / 2),
            FOOTPRINT,
            FOOTPRINT,
            angle=0.0,
            facecolor="none",
            edgecolor="#3366cc",
            lw=1.0,
            ls="--",
        )
    )
    ax.annotate(
        "",
        (x + 0.4 * np.cos(yaw), y + 0.4 * np.sin(yaw)),
        (x, y),
        arrowprops={"arrowstyle": "->", "color": "#3366cc"},
    )
    ax.plot(*world.object.position[:2], marker="s", color="white", mec="black", ms=5, label=world.object.name)
    ax.plot(*world.target[:2], marker="x", color="black", ms=7, label=world.target_name)
    (x0, x1), (y0, y1) = world.bounds
    ax.set_xlim(x0 - 0.2, x1 + 0.2)
    ax.set_ylim(y0 - 0.2, y1 + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(world.name)


def draw_plans(
    ax, plans: Plans, report: TestReport | None = None, *, max_plans: int = 400, links: bool = False
) -> None:
    """Draw up to ``max_plans`` plans: counter approach (circle), table approach (square), optionally a thin
    line between the two (``links``); green/red and the first failing stage's number from ``report``. Passed
    plans are drawn last, on top."""
    n = min(len(plans), max_plans)  # report rows align with plan rows
    counter, table = plans.counter_xy[:n].numpy(), plans.table_xy[:n].numpy()
    passed = np.ones(n, bool) if report is None else report.passed[:n].numpy()
    for group, color, size in ((~passed, FAIL_COLOR, 2.5), (passed, PASS_COLOR, 4.0)):
        if links:
            for c, t in zip(counter[group], table[group], strict=True):
                ax.plot([c[0], t[0]], [c[1], t[1]], color=color, lw=0.3, alpha=0.35)
        ax.plot(counter[group, 0], counter[group, 1], ls="none", marker="o", ms=size, color=color, alpha=0.8)
        ax.plot(table[group, 0], table[group, 1], ls="none", marker="s", ms=size, color=color, alpha=0.8)
    if report is not None:
        names = report.stage_names
        for i in np.flatnonzero(~passed):
            stage = report.first_failing_stage[i]
            if stage is not None:
                number = names.index(stage) + 1
                ax.text(
                    *(counter[i] if report.stages[number - 1].approach == "counter" else table[i]),
                    str(number),
                    fontsize=5,
                    color="black",
                    ha="center",
                    va="center",
                )
        key = ", ".join(f"{k + 1} {name}" for k, name in enumerate(names))
        ax.set_title(
            f"{ax.get_title()}: {int(passed.sum())}/{len(passed)} passed\nfirst failing stage: {key}",
            fontsize=8,
        )


def draw_paths(ax, paths: BasePaths, *, max_paths: int = 30) -> None:
    """Draw the planned base paths of the first ``max_paths`` plans: start -> counter approach dashed,
    counter -> table approach solid (the legs' routes; a leg without a path is not drawn)."""
    for k, (leg, style) in enumerate(zip(paths.legs, ("--", "-"), strict=True)):
        routes = leg.routes
        for i in range(min(len(routes), max_paths)):
            if bool(routes.found[i]):
                points = routes.waypoints[i, : int(routes.count[i])].numpy()
                ax.plot(points[:, 0], points[:, 1], ls=style, color="#3366cc", lw=0.5, alpha=0.5,
                        label=("base path, start -> counter", "base path, counter -> table")[k] if i == 0 else None)


def render(
    world: World,
    path: str | Path,
    plans: Plans | None = None,
    report: TestReport | None = None,
    *,
    paths: BasePaths | None = None,
    dpi: int = 120,
) -> Path:
    """Write a top-down PNG of ``world`` to ``path`` (folders created); with ``plans`` (B plans), their
    ``report`` (B rows, in the same order) and their base ``paths`` drawn on it if given. Returns the path."""
    return render_panels([(world, plans, report)], path, paths=[paths], dpi=dpi)


def render_panels(
    panels: list[tuple[World, Plans | None, TestReport | None]], path: str | Path, *,
    paths: list[BasePaths | None] | None = None, dpi: int = 120
) -> Path:
    """Write one PNG with a top-down panel per (world, plans or None, report or None) to ``path``, with the
    panels' base ``paths`` (one per panel, or None) if given."""
    fig, axes = plt.subplots(1, len(panels), figsize=(8.0 * len(panels), 7.5), dpi=dpi, squeeze=False)
    try:
        for ax, (world, plans, report), base in zip(axes[0], panels, paths or [None] * len(panels), strict=True):
            draw_world(ax, world)
            if base is not None:
                draw_paths(ax, base)
            if plans is not None:
                draw_plans(ax, plans, report)
            ax.legend(loc="lower right", fontsize=6)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, bbox_inches="tight")
    finally:
        plt.close(fig)
    return path
