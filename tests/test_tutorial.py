"""docs/tutorial.md cannot go stale: every command in it is run, every edit applied, every output compared.

In a temporary copy of tasks/ and robots/, the tutorial's code blocks are executed in order:

* a ```bash block is run with bash (``set -e -o pipefail``), with this venv's ``ccmc`` first on PATH;
* a ```diff block is applied as a patch (``patch -p1 --fuzz=0``), as the reader would edit the file;
* a ```text block right after a bash block is that block's output (stdout and stderr): it must
  match line by line; numbers match to 5 units of their last printed digit (or 0.1%), and a
  number followed by ``ms`` (a timing) is not compared.

Run ``python tests/test_tutorial.py`` to print every bash block's actual output (for pasting).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from shipped import ROOT

pytestmark = pytest.mark.slow
TUTORIAL = ROOT / "docs" / "tutorial.md"
FENCE = re.compile(r"^```(\w*)\n(.*?)^```\n", re.MULTILINE | re.DOTALL)
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


@dataclass
class Block:
    kind: str  # bash, diff, text
    body: str
    line: int  # line of the opening fence in the tutorial
    output: Block | None = None  # the text block showing a bash block's output


def blocks(text: str) -> list[Block]:
    """The bash and diff blocks in order; each bash block carries the text block that follows it."""
    out: list[Block] = []
    last_end = 0
    for m in FENCE.finditer(text):
        block = Block(m.group(1), m.group(2), text.count("\n", 0, m.start()) + 1)
        between = text[last_end : m.start()]
        if block.kind == "text" and out and out[-1].kind == "bash" and out[-1].output is None and not between.strip():
            out[-1].output = block
        elif block.kind in ("bash", "diff"):
            out.append(block)
        last_end = m.end()
    return out


def numbers_match(expected: str, actual: str) -> bool:
    if NUMBER.sub("#", expected) != NUMBER.sub("#", actual):
        return False
    exp = list(NUMBER.finditer(expected))
    act = NUMBER.findall(actual)
    for m, a in zip(exp, act, strict=True):
        if expected[m.end() : m.end() + 3] == " ms":
            continue  # a timing
        e = m.group()
        if "." not in e and "e" not in e:
            if e != a:
                return False
            continue
        decimals = len(e.split(".")[1].split("e")[0]) if "." in e else 0
        tol = max(5 * 10.0**-decimals, 1e-3 * abs(float(e)))
        if abs(float(a) - float(e)) > tol:
            return False
    return True


def workdir(tmp: Path) -> Path:
    for sub in ("tasks", "robots"):
        shutil.copytree(ROOT / sub, tmp / sub)
    return tmp


def run_bash(block: Block, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    env["PYTHONUNBUFFERED"] = "1"  # stdout and stderr interleave in the order they are written
    env["COLUMNS"] = "100"
    return subprocess.run(
        ["bash", "-e", "-o", "pipefail", "-c", block.body],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=300,
    )


def apply_diff(block: Block, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["patch", "-p1", "--forward", "--fuzz=0", "--no-backup-if-mismatch"],
        cwd=cwd,
        input=block.body,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def test_tutorial_has_commands_edits_and_outputs() -> None:
    found = blocks(TUTORIAL.read_text())
    kinds = [b.kind for b in found]
    assert kinds.count("bash") >= 5 and kinds.count("diff") >= 2
    commands = " ".join(b.body for b in found if b.kind == "bash")
    for needed in ("cp tasks/", "ccmc validate", "ccmc simulate", "--plot", "ccmc reproduce"):
        assert needed in commands, needed
    assert sum(b.output is not None for b in found) >= 4


@pytest.mark.skipif(shutil.which("patch") is None, reason="the tutorial's edits are applied with patch(1)")
def test_every_command_in_the_tutorial_runs_and_prints_what_it_shows(tmp_path: Path) -> None:
    cwd = workdir(tmp_path)
    for block in blocks(TUTORIAL.read_text()):
        where = f"docs/tutorial.md:{block.line}"
        if block.kind == "diff":
            res = apply_diff(block, cwd)
            assert res.returncode == 0, f"{where}: the edit does not apply:\n{res.stdout}"
            continue
        res = run_bash(block, cwd)
        assert res.returncode == 0, f"{where}: exit {res.returncode}:\n{res.stdout}"
        if block.output is None:
            continue
        expected = block.output.body.rstrip("\n").splitlines()
        actual = res.stdout.rstrip("\n").splitlines()
        assert len(actual) == len(expected), f"{where}: output has {len(actual)} lines, the tutorial shows " + (
            f"{len(expected)}:\n{res.stdout}"
        )
        for e, a in zip(expected, actual, strict=True):
            assert numbers_match(e, a), f"{where}: the tutorial shows\n  {e}\nbut the command prints\n  {a}"


def test_number_matching() -> None:
    assert numbers_match("max 21.0030 mm, 13.013 mrad", "max 21.0032 mm, 13.013 mrad")
    assert not numbers_match("max 21.0030 mm", "max 22.0030 mm")
    assert numbers_match("median step time 0.60 ms", "median step time 3.75 ms")
    assert not numbers_match("step 71: infeasible", "step 72: infeasible")
    assert not numbers_match("ok 100", "ok 100 more")


if __name__ == "__main__":  # print the actual outputs, to paste into the tutorial
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        cwd = workdir(Path(tmp))
        for block in blocks(TUTORIAL.read_text()):
            if block.kind == "diff":
                print(f"--- diff at line {block.line}: {apply_diff(block, cwd).stdout.strip()}")
                continue
            res = run_bash(block, cwd)
            print(f"--- bash at line {block.line} (exit {res.returncode}):\n{res.stdout}", end="")
        if len(sys.argv) > 1:  # copy the run directory out, e.g. for the tutorial's pictures
            shutil.copytree(cwd / "runs", sys.argv[1], dirs_exist_ok=True)
