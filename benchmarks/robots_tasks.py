"""Which task files run on which robot files: the README's "Robots x tasks" table.

Run from the repository root::

    python benchmarks/robots_tasks.py           # markdown table on stdout

Every tasks/*.yaml is compiled for every robots/*.yaml with the default backend and run
from the robot's home: a task with a ``protocol`` for its steps (stopping at the first step
that does not move, as the Section V runs do), a staged task with
:class:`ccmc.stages.StagedController` until its last stage ends. A cell gives the steps
that moved out of those run (``moved/steps``; a run stops at its first step that does not
move), or "no" when the task does not compile on that robot; footnotes give the first step's
status when it did not move, and why a task does not compile. For rcm tasks a cell also gives
the largest shaft-to-port distance after a step (nonlinear FK).
"""

from __future__ import annotations

from pathlib import Path

import ccmc
from ccmc.spec.task import RcmSpec
from ccmc.stages import StagedController
from ccmc.terms.rcm import port_distance

ROOT = Path(__file__).resolve().parent.parent


NOTES: dict[str, int] = {}


def note(text: str) -> str:
    """A footnote mark for ``text`` (numbered in order of first use)."""
    return f"[{NOTES.setdefault(text, len(NOTES) + 1)}]"


def cell(robot: ccmc.Robot, path: Path) -> str:
    task = ccmc.load_task(path)
    try:
        if task.spec.stages:
            staged = StagedController(robot, task)
            run = staged.run(max_steps=1000)
            moved = sum(s.result.moved for s in run.steps)
            end = "finished" if run.finished else "stopped " + note(run.steps[-1].result.message.split(";")[0])
            return f"{moved}/{len(run.steps)} ({end})"
        controller = ccmc.Controller(robot, task)
    except ccmc.SpecError as exc:
        return "no " + note(exc.issues[0].message.split(";")[0])
    if task.spec.protocol is None:
        return "no protocol"
    ports = [c for c in task.spec.constraints if isinstance(c, RcmSpec)]
    rcm_name = (ports[0].name or f"rcm {ports[0].frame}") if ports else ""
    port = controller.compiled.constraint(rcm_name).port if ports else None  # type: ignore[attr-defined]
    q = robot.home.copy()
    moved = 0
    worst = 0.0
    for k in range(task.spec.protocol.steps):
        result = controller.step(q, task.spec.protocol.command)
        if not result.moved:
            if k == 0:
                return f"0/{task.spec.protocol.steps} " + note(result.message.split(";")[0])
            break
        moved += 1
        q = q + result.dq
        if port is not None:
            worst = max(worst, port_distance(robot.fk(q, ports[0].frame), port))
    text = f"{moved}/{task.spec.protocol.steps}"
    return text + (f", port {worst:.2f} mm" if port is not None else "")


def main() -> None:
    robots = sorted((ROOT / "robots").glob("*.yaml"))
    tasks = sorted((ROOT / "tasks").glob("*.yaml"))
    loaded = [ccmc.load_robot(p) for p in robots]
    print("| task | " + " | ".join(p.stem for p in robots) + " |")
    print("|---|" + "---|" * len(robots))
    for t in tasks:
        print(f"| {t.stem} | " + " | ".join(cell(r, t) for r in loaded) + " |")
    print()
    for text, number in NOTES.items():
        print(f"[{number}] {text}  ")


if __name__ == "__main__":
    main()
