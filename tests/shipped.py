"""Helpers shared by the fast-path tests: the shipped robots and tasks, random states."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np

from ccmc import Robot, load_robot, load_task
from ccmc.task_file import Task

ROOT = Path(__file__).resolve().parent.parent


@cache
def robot(name: str) -> Robot:
    """A shipped robot, shared by the tests that do not change it."""
    return load_robot(ROOT / "robots" / f"{name}.yaml")


def task(name: str) -> Task:
    return load_task(ROOT / "tasks" / f"{name}.yaml")


def protocol(t: Task) -> tuple[np.ndarray, int]:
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
