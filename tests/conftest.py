"""Shared fixtures: the shipped robots, from tests/shipped.py (one shared Robot per file).

The robot fixtures hand out the shared robots of :func:`shipped.robot`: never change one (its
joint limits) in a test; take your own with :func:`shipped.fresh_robot`.
:func:`_shared_robots_stay_unchanged` fails the test after which a shared robot has changed,
so that such a test cannot leak its change into the tests after it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
import shipped

from ccmc import Robot

# ccmc validate's cache is off in the tests (a test that changes ccmc in the process, or runs
# the CLI in a subprocess to see what it imports, must check the files); tests/test_validate_cache.py
# turns it on in a folder of its own.
os.environ["CCMC_NO_CACHE"] = "1"


@pytest.fixture(scope="session")
def robots_dir() -> Path:
    """The repository's robots/ directory."""
    return shipped.ROBOTS


@pytest.fixture(scope="session")
def plrcm() -> Robot:
    """The 8-axis PLRCM of Section V-A (robots/plrcm.yaml); shared, do not change it."""
    return shipped.robot("plrcm")


@pytest.fixture(scope="session")
def distal() -> Robot:
    """The 5-axis task-deficient PLRCM of Section V-B (robots/plrcm-distal.yaml); shared."""
    return shipped.robot("plrcm-distal")


@pytest.fixture(scope="session")
def panda() -> Robot:
    """The Franka Panda with a 30 deg laparoscope, no mechanical RCM (robots/panda-laparoscope.yaml); shared."""
    return shipped.robot("panda-laparoscope")


@pytest.fixture(scope="session")
def wrist() -> Robot:
    """The HISAR-like wrist with two passive joints (robots/passive-wrist.yaml); shared."""
    return shipped.robot("passive-wrist")


@pytest.fixture(autouse=True)
def _shared_robots_stay_unchanged(request: pytest.FixtureRequest) -> Iterator[None]:
    """No test may change a shared robot (tests/shipped.py): checked after every test (a
    robot's revision counts every change of its limits). A changed one gets its limits back,
    so that only the test that changed it fails."""
    yield
    changed = shipped.changed_robots()
    assert not changed, (
        f"{request.node.nodeid} changed the shared robot(s) {changed} (their limits); "
        "use shipped.fresh_robot(name) for a robot of the test's own"
    )
