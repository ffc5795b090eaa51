"""A seeded sample of the URDF fuzz campaign (benchmarks/fuzz_urdf.py runs 10^4 of them).

Every input (mutated and generated URDFs, hostile arguments, special files and ``--out``
targets) must end in a robot whose file reads back as that robot, or in a located error
(see ``fuzz_urdf.check_refusal``); nothing else, no hang, bounded memory.
"""

from __future__ import annotations

import resource
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import fuzz_urdf  # noqa: E402


def test_a_seeded_sample_ends_in_robots_or_located_errors() -> None:
    report = fuzz_urdf.campaign(seed=20261217, n=400, time_limit=5.0)  # generous: the campaign's bound is 1 s
    assert not report.failures, "\n".join(f"#{i} {kind}: {message}" for i, kind, message in report.failures[:5])
    outcomes = {o: sum(n for (_, oo), n in report.counts.items() if oo == o) for o in ("robot", "refused")}
    assert outcomes["robot"] >= 20 and outcomes["refused"] >= 200, report.counts  # both sides are exercised
    assert len({kind for kind, _ in report.counts}) == 6
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 < 500


def test_the_checker_is_not_vacuous(tmp_path: Path) -> None:
    from ccmc.errors import CcmcError, SpecError, SpecIssue

    path = tmp_path / "robot.urdf"
    assert fuzz_urdf.check_refusal(SpecError([SpecIssue(str(path), 3, 1, "", "x")]), path) is None
    assert fuzz_urdf.check_refusal(SpecError([SpecIssue(str(path), 0, 0, "", "x")]), path) is not None
    assert fuzz_urdf.check_refusal(SpecError([SpecIssue(str(path), 3, 1, "", "a\nb")]), path) is not None
    assert fuzz_urdf.check_refusal(SpecError([SpecIssue("other", 3, 1, "", "x")]), path) is not None
    assert fuzz_urdf.check_refusal(CcmcError("internal error: x"), path) is not None
    assert fuzz_urdf.check_refusal(KeyError("x"), path) is not None
    case = fuzz_urdf.Case("byte mutation", b"<robot", tip="a")
    assert fuzz_urdf.run(case, tmp_path).kind == "refused"
