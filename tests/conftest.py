"""Shared fixtures: the shipped robots (loaded once; a Robot holds no per-test state)."""

from __future__ import annotations

from pathlib import Path

import pytest

from ccmc import Robot, load_robot

ROBOTS = Path(__file__).resolve().parent.parent / "robots"


@pytest.fixture(scope="session")
def robots_dir() -> Path:
    """The repository's robots/ directory."""
    return ROBOTS


@pytest.fixture(scope="session")
def plrcm() -> Robot:
    """The 8-axis PLRCM of Section V-A (robots/plrcm.yaml)."""
    return load_robot(ROBOTS / "plrcm.yaml")


@pytest.fixture(scope="session")
def distal() -> Robot:
    """The 5-axis task-deficient PLRCM of Section V-B (robots/plrcm-distal.yaml)."""
    return load_robot(ROBOTS / "plrcm-distal.yaml")
