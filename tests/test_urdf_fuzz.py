"""A seeded sample of the URDF fuzz campaign (benchmarks/fuzz_urdf.py runs 10^4 of them).

Every input (mutated and generated URDFs, hostile arguments, special files and ``--out``
targets) must end in a robot whose file reads back as that robot, or in a located error
(see ``fuzz_urdf.check_refusal``); nothing else, no hang, bounded memory. The sample runs in
a fresh process, so that its peak memory is its own.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from shipped import ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))

import fuzz_urdf


@pytest.mark.slow
def test_a_seeded_sample_ends_in_robots_or_located_errors() -> None:
    script = str(ROOT / "benchmarks" / "fuzz_urdf.py")
    run = subprocess.run(  # a generous time limit: the campaign's bound is 1 s of CPU
        [sys.executable, script, "--cases", "400", "--seed", "20261217", "--time-limit", "5"],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    assert run.returncode == 0 and "failures: 0" in run.stdout, run.stdout[-5000:] + run.stderr[-3000:]
    counts = {o: sum(int(n) for n in re.findall(rf"{o} (\d+)", run.stdout)) for o in ("robot", "refused")}
    assert counts["robot"] >= 20 and counts["refused"] >= 200, run.stdout  # both sides are exercised
    assert len(re.findall(r"^  \S", run.stdout, re.MULTILINE)) == 6, run.stdout  # every kind of input
    found = re.search(r"peak RSS: (\d+) MB \(after importing ccmc: (\d+) MB\)", run.stdout)
    assert found, run.stdout
    # what the inputs cost beyond the import (the import's own size depends on the machine's
    # libraries and cores: 160 MB here, 613 MB on a CI machine)
    assert float(found.group(1)) - float(found.group(2)) < 300, run.stdout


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
