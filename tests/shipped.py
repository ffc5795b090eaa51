"""The shipped robots and tasks for every test, and random states on them.

One place loads them: test modules import from here (``from shipped import robot, task``) or
use the fixtures of tests/conftest.py (``plrcm``, ``distal``, ``panda``, ``wrist``), which
are built on it.

* :func:`robot` is **shared**: one Robot per name for the whole session (loading is slow, and
  a robot holds no per-step state). A Robot can be changed at run time, though: its joint
  limits (``set_limits``, ``robot.lower = ...``, ``robot.upper = ...``) and whatever else it
  lets one set (each such change bumps ``robot.revision``). A test that changes a robot must
  use its own copy, :func:`fresh_robot` (a new ``load_robot``), never the shared one:
  tests/conftest.py fails any test after which a shared robot's revision has moved (and puts
  its limits back, so that the tests after it are not affected).
* :func:`task` loads the task file anew on every call: a test may edit ``task.spec`` freely.
  Per-task run-time state (weights, bounds, an rcm port: ``set_port``) lives in a
  Controller's compiled task, so a test that changes it uses a controller of its own.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ccmc import Robot, load_robot, load_task
from ccmc.task_file import Task

ROOT = Path(__file__).resolve().parent.parent
"""The repository."""
ROBOTS = ROOT / "robots"
TASKS = ROOT / "tasks"
ROBOT_NAMES = tuple(sorted(p.stem for p in ROBOTS.glob("*.yaml")))
"""Every shipped robot file's name (robots/<name>.yaml)."""
TASK_NAMES = tuple(sorted(p.stem for p in TASKS.glob("*.yaml")))
"""Every shipped task file's name (tasks/<name>.yaml)."""
VIEW_TASKS = ("translate-gaze", "zoom-gaze", "rotate-view", "pivot-gaze")
"""The four view tasks of Table I (Section V-B)."""
KIND_ROBOTS = ("plrcm", "plrcm-distal", "panda-laparoscope", "passive-wrist")
"""The robots every term kind's rows are checked on (tests/terms/): the redundant 8-axis
PLRCM, the task-deficient PLRCM with its base locked, a 7-axis serial arm with no mechanical
RCM, and a wrist with passive joints."""


def robot_path(name: str) -> Path:
    return ROBOTS / f"{name}.yaml"


def task_path(name: str) -> Path:
    return TASKS / f"{name}.yaml"


_SHARED: dict[str, Robot] = {}
_LOADED: dict[str, tuple[int, tuple[np.ndarray, np.ndarray]]] = {}
"""name -> (a shared robot's revision count, its limits) as loaded (or last restored)."""


def robot(name: str) -> Robot:
    """The shipped robot ``name``, shared by every test that does not change it (see the
    module doc: a test that changes limits uses :func:`fresh_robot`)."""
    if name not in _SHARED:
        r = load_robot(robot_path(name))
        _SHARED[name] = r
        _LOADED[name] = (r.revision.count, r.limits)
    return _SHARED[name]


def fresh_robot(name: str) -> Robot:
    """A new copy of the shipped robot ``name``, the test's own: change it at will."""
    return load_robot(robot_path(name))


def changed_robots() -> list[str]:
    """The shared robots changed since they were loaded. Their limits are put back, so that
    only the test that changed one fails, not the tests after it."""
    changed = []
    for name, r in _SHARED.items():
        count, (lower, upper) = _LOADED[name]
        if r.revision.count != count:
            changed.append(name)
            r.set_limits(lower, upper)
            _LOADED[name] = (r.revision.count, r.limits)
    return changed


def task(name: str) -> Task:
    """The shipped task ``name``, loaded anew (a test may edit it)."""
    return load_task(task_path(name))


def protocol(t: Task) -> tuple[np.ndarray, int]:
    """A task's protocol: (per-step command, steps)."""
    assert t.spec.protocol is not None
    return np.asarray(t.spec.protocol.command, dtype=float), t.spec.protocol.steps


def random_q(r: Robot, rng: np.random.Generator) -> np.ndarray:
    """q uniform within the joint limits (infinite limits clipped to +-1)."""
    lo = np.where(np.isfinite(r.lower), r.lower, -1.0)
    hi = np.where(np.isfinite(r.upper), r.upper, 1.0)
    return rng.uniform(lo, hi)


def random_command(rng: np.random.Generator) -> np.ndarray:
    """A step command: N(0, 1) mm and N(0, 0.01) rad."""
    return np.concatenate((rng.normal(0.0, 1.0, 3), rng.normal(0.0, 0.01, 3)))
