"""A seeded sample of the envelope property campaign (benchmarks/envelope_property.py runs 10^4
steps per region kind): random robots, starts and parts, commands pushing into the boundary,
every step checked by the independent oracle (tests/envelope_oracle.py)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from envelope_scenarios import KINDS, campaign, describe

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("kind", KINDS)
def test_no_executed_step_leaves_its_envelope_and_every_hold_names_it(kind: str) -> None:
    if kind == "mesh":
        pytest.importorskip("trimesh", reason="the scenarios write their meshes with trimesh (the test extra)")
        pytest.importorskip("coal", reason="mesh regions need the mesh extra: pip install 'ccmc[mesh]'")
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Solution may be inaccurate")  # the oracle's, checked
        tally = campaign(kind, 120, seed=20261218)
    summary = describe(tally)
    assert tally.steps == 120, summary
    assert not tally.violations, (summary, tally.violations[:5])
    assert not tally.unnamed, (summary, tally.unnamed[:5])
    assert tally.moved >= 60, summary  # the sample is not vacuous: most steps move
    assert tally.statuses["ok"] >= 40, summary


def test_the_campaign_finds_violations_when_the_envelope_is_not_enforced(monkeypatch: pytest.MonkeyPatch) -> None:
    """With its rows and its check switched off, the same pushes go through the wall: the oracle
    must see it (the property test above is not vacuous)."""
    from ccmc.terms import envelope

    def no_rows(self, step, J, t):  # type: ignore[no-untyped-def]
        J[:] = 0.0
        t[:] = envelope.UNBOUNDED
        self._now.clearance = [float("inf")] * len(self.part.points)
        self._now.inside = ""

    monkeypatch.setattr(envelope.EnvelopeRows, "write", no_rows)
    monkeypatch.setattr(envelope.EnvelopeRows, "actual_error", lambda self, displacement: np.zeros(self.size))
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Solution may be inaccurate")
        tally = campaign("sphere", 120, seed=20261218)
    assert len(tally.violations) >= 10, describe(tally)
