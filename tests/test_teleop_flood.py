"""`ccmc teleop` under a flood of lines: no motion later than the timeout after the last byte was written.

The in-suite size of benchmarks/teleop_flood.py (which does 10**5 lines a flood): one process,
a flood of dx lines, silence, a flood of v lines, silence, a hostile mix, silence, a stop. The
times compared are the records' ``time`` (the loop's ``time.monotonic`` at the cycle's start)
and ``time.monotonic`` in this process once the write of the last byte returned: the same
clock on Linux.
"""

from __future__ import annotations

import importlib.util
import sys

import pytest
from shipped import ROOT

pytestmark = pytest.mark.slow
_spec = importlib.util.spec_from_file_location("teleop_flood", ROOT / "benchmarks" / "teleop_flood.py")
assert _spec is not None and _spec.loader is not None
teleop_flood = importlib.util.module_from_spec(_spec)
sys.modules["teleop_flood"] = teleop_flood
_spec.loader.exec_module(teleop_flood)

TIMEOUT_MS = 250.0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the flood driver reads /proc")
def test_no_motion_later_than_the_timeout_after_a_flood() -> None:
    run = teleop_flood.run_floods(["dx", "v", "hostile"], 10_000, TIMEOUT_MS, silence_s=0.6)
    assert run.returncode == 0 and run.end is not None and run.end["reason"] == "stop"
    v = run.floods[1]
    for flood in run.floods:
        latest = flood.latest_after_last_byte_ms
        assert latest is None or latest <= TIMEOUT_MS, (flood.kind, latest)
        assert all(c["age_ms"] <= TIMEOUT_MS for c in flood.moving)
    # a held velocity moves after the flood, and stops within the timeout of the last write
    assert v.moving and v.latest_after_last_byte_ms is not None
    assert all(c["source"] == "v" for c in v.moving)
