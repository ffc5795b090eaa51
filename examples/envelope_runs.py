"""Run the shipped envelope tasks and plot each envelope's clearance per step (docs/envelopes.png).

Each task runs its protocol (100 steps of its command from the robot's home) with the default
backend; after every step the exact clearance of each envelope's part (``Controller.clearances``,
mm from the region's boundary on its allowed side, less the part's radius) is recorded and
plotted against the envelope's margin. It prints, per task and envelope, the smallest
clearance, the margin and the steps' statuses.

    .venv/bin/python examples/envelope_runs.py [--out docs/envelopes.png]   # needs ccmc[mesh,plot]
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np

import ccmc

ROOT = Path(__file__).resolve().parent.parent
RUNS = (("envelope-organ", "plrcm"), ("envelope-cavity", "panda-laparoscope"), ("envelope-elbow", "panda-laparoscope"))


def run(task_name: str, robot_name: str) -> tuple[dict[str, list[float]], dict[str, float], Counter[str]]:
    robot = ccmc.load_robot(ROOT / "robots" / f"{robot_name}.yaml")
    task = ccmc.load_task(ROOT / "tasks" / f"{task_name}.yaml")
    ctrl = ccmc.Controller(robot, task)
    protocol = task.spec.protocol
    assert protocol is not None
    q = robot.home.copy()
    series: dict[str, list[float]] = {name: [c] for name, c in ctrl.clearances(q).items()}
    statuses: Counter[str] = Counter()
    for _ in range(protocol.steps):
        result = ctrl.step(q, protocol.command)
        statuses[result.status] += 1
        q = q + result.dq
        for name, c in ctrl.clearances(q).items():
            series[name].append(c)
    margins = {name: ctrl.compiled.constraint(name).margin for name in series}  # type: ignore[attr-defined]
    return series, margins, statuses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "envelopes.png")
    args = parser.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(RUNS), figsize=(13, 3.6))
    for ax, (task_name, robot_name) in zip(axes, RUNS, strict=True):
        series, margins, statuses = run(task_name, robot_name)
        for name, values in series.items():
            line = ax.plot(np.arange(len(values)), values, label=f"{name}: clearance")[0]
            ax.axhline(margins[name], color=line.get_color(), linestyle="--", linewidth=1, label=f"{name}: margin")
            print(f"{task_name} on {robot_name}: {name} smallest clearance {min(values):.4f} mm, "
                  f"margin {margins[name]:g} mm; statuses: {dict(statuses)}")  # fmt: skip
        ax.set_title(f"{task_name} ({robot_name})", fontsize=10)
        ax.set_xlabel("step")
        ax.set_ylabel("clearance (mm)")
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
