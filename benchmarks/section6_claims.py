"""Measurements behind docs/section6.md: upright drift, coaxial split, passive-wrist prediction.

Run from the repository root::

    python benchmarks/section6_claims.py        # markdown on stdout, ~10 s

1. Upright: the largest projected-angle error (rad) over each Section V run (protocol from
   home, until the first step that does not move) with the plain task and its ``-upright``
   variant, on plrcm and plrcm-distal. The reference is 0, except on rotate-view: the start
   angle minus the commanded roll so far.
2. Coaxial: rotate-view on plrcm-0deg: the per-step ratio min/max of |dtheta7|, |dtheta8|;
   with theta8 narrowed to +-0.2 rad, the step it reaches its limit and theta7's share after.
3. Passive wrist: the rcm tasks on robots/passive-wrist.yaml with the real wrist simulated
   (servos execute the active dq, the passive joints settle where the port puts the shaft):
   the largest gap between predicted and settled passive joints, and the largest predicted
   shaft-to-port distance.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path

import numpy as np

import ccmc
from ccmc.passive import commanded, settle_passive
from ccmc.terms.rcm import port_distance
from ccmc.terms.upright import projected_angle

ROOT = Path(__file__).resolve().parent.parent
TASKS = ["translate-gaze", "zoom-gaze", "rotate-view", "pivot-gaze"]
UP = np.array([0.0, 0.0, 1.0])


def horizon(robot: ccmc.Robot, path: Path) -> tuple[float, int]:
    task = ccmc.load_task(path)
    assert task.spec.protocol is not None
    command = np.array(task.spec.protocol.command)
    controller = ccmc.Controller(robot, task)
    q = robot.home.copy()
    phi0 = projected_angle(robot.fk(q, "gaze")[:3, :3], UP)
    worst, moved = 0.0, 0
    for k in range(1, task.spec.protocol.steps + 1):
        result = controller.step(q, command)
        if not result.moved:
            break
        moved += 1
        q = q + result.dq
        reference = phi0 - k * command[5] if task.spec.command == "gaze" else 0.0
        phi = projected_angle(robot.fk(q, "gaze")[:3, :3], UP)
        worst = max(worst, abs(math.remainder(phi - reference, 2 * math.pi)))
    return worst, moved


def upright() -> None:
    print("| robot | task | steps moved | max error, plain (rad) | max error, upright (rad) |")
    print("|---|---|---|---|---|")
    for name in ("plrcm", "plrcm-distal"):
        robot = ccmc.load_robot(ROOT / "robots" / f"{name}.yaml")
        for task in TASKS:
            plain, moved = horizon(robot, ROOT / "tasks" / f"{task}.yaml")
            kept, _ = horizon(robot, ROOT / "tasks" / f"{task}-upright.yaml")
            print(f"| {name} | {task} | {moved} | {plain:.4f} | {kept:.4f} |")


def coaxial() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        narrow = Path(tmp) / "narrow.yaml"
        for base in ("plrcm.yaml", "plrcm-0deg.yaml"):  # extend names a file in the same folder
            shutil.copy(ROOT / "robots" / base, tmp)
        narrow.write_text("extend: plrcm-0deg.yaml\njoints:\n  theta8: {lower: -0.2, upper: 0.2}\n")
        for label, path in (("plrcm-0deg", ROOT / "robots" / "plrcm-0deg.yaml"), ("theta8 in +-0.2 rad", narrow)):
            robot = ccmc.load_robot(path)
            controller = ccmc.Controller(robot, ccmc.load_task(ROOT / "tasks" / "rotate-view.yaml"))
            i7, i8 = robot.joint_index("theta7"), robot.joint_index("theta8")
            q = robot.home.copy()
            d7, d8 = [], []
            for _ in range(100):
                result = controller.step(q, [0, 0, 0, 0, 0, 0.01])
                d7.append(result.dq[i7])
                d8.append(result.dq[i8])
                q = q + result.dq
            a7, a8 = np.abs(d7), np.abs(d8)
            limit = np.flatnonzero(np.isclose(np.abs(np.cumsum(d8)), 0.2, atol=1e-9))
            if limit.size:
                k = int(limit[0])
                print(f"- {label}: theta8 reaches its limit at step {k + 1}; after it |dtheta8| <= "
                      f"{a8[k + 1:].max():.1e}, |dtheta7| in [{a7[k + 1:].min():.5f}, {a7[k + 1:].max():.5f}] rad "
                      f"(the whole roll); theta7 = {q[i7]:.4f}, theta8 = {q[i8]:.4f} rad at the end")
            else:
                ratio = np.minimum(a7, a8) / np.maximum(a7, a8)
                print(f"- {label}: per-step min/max of |dtheta7|, |dtheta8| >= {ratio.min():.6f}; "
                      f"theta7 = {q[i7]:.4f}, theta8 = {q[i8]:.4f} rad after 100 steps")


def passive() -> None:
    robot = ccmc.load_robot(ROOT / "robots" / "passive-wrist.yaml")
    port = np.zeros(3)
    print("| task | steps ok | max predicted vs settled passive (rad) | max predicted distance (mm) |")
    print("|---|---|---|---|")
    for name in TASKS:
        task = ccmc.load_task(ROOT / "tasks" / f"rcm-{name}.yaml")
        assert task.spec.protocol is not None
        controller = ccmc.Controller(robot, task)
        q = robot.home.copy()
        gap = dist = 0.0
        ok = 0
        for _ in range(task.spec.protocol.steps):
            result = controller.step(q, task.spec.protocol.command)
            ok += result.ok
            predicted = q + result.dq
            dist = max(dist, port_distance(robot.fk(predicted, "tool"), port))
            q = settle_passive(robot, q + commanded(robot, result.dq), "tool", port)
            gap = max(gap, float(np.abs(q - predicted).max()))
        print(f"| rcm-{name} | {ok} | {gap:.4f} | {dist:.4f} |")


if __name__ == "__main__":
    print("## Upright\n")
    upright()
    print("\n## Coaxial\n")
    coaxial()
    print("\n## Passive wrist\n")
    passive()
