"""Fuzzing ``ccmc replay``: hostile step logs each end fast in a located error (or a replay).

    .venv/bin/python benchmarks/fuzz_replay.py [--count 10000] [--seed 0]

Makes a real 10-step log (PLRCM, translate-gaze, a weight change at step 5), then replays
``--count`` seeded hostile variants of it in this process, each under a 5 s alarm:

- ``bytes``:  bytes of the real log flipped, inserted, deleted or duplicated;
- ``lines``:  lines deleted, duplicated, swapped, moved, cut, or garbage lines added;
- ``fields``: a field of the header, a step or the closing record replaced by a hostile
  value (wrong type, huge or tiny number, long or control-character text, deep nesting,
  10^5-entry arrays, special paths), the chain recomputed as a forger would;
- ``tokens``: raw text no JSON encoder writes (``NaN``, ``1e999``, a 401- or 5000-digit
  number, 10^5 ``[``, duplicate keys, bytes that are not UTF-8) put in a line, the chain
  recomputed;
- ``whole``:  whole files of garbage (deep nesting, a 2 MB line, random bytes, NUL bytes);
- ``paths``:  the header's robot or task file set to a special or foreign file (``/dev/zero``,
  a FIFO, a directory, a 2 GB sparse file, ``/etc/passwd`` directly or by a symlink, a
  symlink loop, ``/proc/self/mem``), with a made-up or the file's real SHA-256;
- ``special``: the log itself a special file (``/dev/zero``, a FIFO, a directory, ...).

Every input must end with a ``LogIntegrityError`` (the log is not whole), a ``SpecError``
whose issues are located (``file:line`` >= 1 in the log, or the file that cannot be read),
another ``CcmcError`` (a file changed since the run, ...), or a replay report; anything else,
an alarm, a message with a control character or with the first line of /etc/passwd is a
failure, printed with the input's kind and description. Prints per kind the count of each
outcome, the slowest input and its time, the process's peak RSS, and the warnings that
replaying raised (numpy overflow in the kinematics of a forged, absurd q, for one).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import resource
import shutil
import signal
import sys
import tempfile
import time
import traceback
import warnings
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import ccmc
from ccmc.errors import CcmcError, SpecError
from ccmc.simulate import simulate
from ccmc.steplog import LogIntegrityError, StepLog, file_hash, replay
from ccmc.steplog.chain import Chain

ROOT = Path(__file__).resolve().parent.parent
ALARM_S = 5
KINDS = {"bytes": 25, "lines": 15, "fields": 30, "tokens": 15, "whole": 5, "paths": 6, "special": 4}
PASSWD = Path("/etc/passwd").read_text().splitlines()[0] if Path("/etc/passwd").is_file() else "root:x:0:0"


@dataclass
class Case:
    kind: str
    what: str
    data: bytes | None = None
    """The log's bytes (written to the case file), or None: replay ``path`` as it is."""
    path: str | None = None
    content_known: bool = False
    """The header gives the named file's real SHA-256: whoever wrote the log knew its content."""


@dataclass
class Results:
    outcomes: dict[str, Counter[str]] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)
    slowest: tuple[float, str] = (0.0, "")
    warnings: Counter[str] = field(default_factory=Counter)
    """Warnings raised while replaying (by the code that raised them): not failures, but told."""
    count: int = 0
    seconds: float = 0.0

    def add(self, case: Case, outcome: str, elapsed: float) -> None:
        self.outcomes.setdefault(case.kind, Counter())[outcome] += 1
        self.count += 1
        if elapsed > self.slowest[0]:
            self.slowest = (elapsed, f"{case.kind}: {case.what}")


class AlarmError(Exception):
    """The alarm rang: an input took longer than ALARM_S."""


def _ring(signum: int, frame: Any) -> None:
    raise AlarmError


# -- the real log and the special files ---------------------------------------------------


def make_real_log(folder: Path) -> Path:
    """A 10-step log from outside the theta4 limit (moving and held steps), weights changed at step 5."""
    robot_file, task_file = folder / "plrcm.yaml", folder / "translate-gaze.yaml"
    shutil.copy(ROOT / "robots" / "plrcm.yaml", robot_file)
    shutil.copy(ROOT / "tasks" / "translate-gaze.yaml", task_file)
    robot, task = ccmc.load_robot(robot_file), ccmc.load_task(task_file)
    controller = ccmc.Controller(robot, task)
    q0 = robot.home.copy()
    q0[robot.joint_index("theta4")] = 1.21
    path = folder / "real.jsonl"
    with StepLog(path, controller) as log:

        def on_step(step: int, q: np.ndarray, command: np.ndarray, result: ccmc.StepResult) -> None:
            log.on_step(step, q, command, result)
            if step == 5:
                controller.set_weights("joints", [1.0] * 3 + [0.1] * 5)

        simulate(
            robot,
            task,
            steps=10,
            command=[4.0, 0, 0, 0, 0, 0.01],
            q0=q0,
            controller=controller,
            on_step=on_step,
        )
    return path


def make_special_files(folder: Path) -> dict[str, str]:
    """Special and foreign files, by name: what a hostile header or log path may point at."""
    special = folder / "special"
    special.mkdir()
    os.mkfifo(special / "fifo.yaml")
    os.mkfifo(special / "fifo.jsonl")
    (special / "dir.yaml").mkdir()
    (special / "dir.jsonl").mkdir()
    with (special / "big.yaml").open("wb") as f:
        f.truncate(2 * 1024**3)  # sparse
    with (special / "big.jsonl").open("wb") as f:
        f.truncate(2 * 1024**3)
    (special / "empty.yaml").write_bytes(b"")
    (special / "secret.yaml").write_text("password: hunter2\n")
    (special / "zero.yaml").symlink_to("/dev/zero")
    (special / "zero.jsonl").symlink_to("/dev/zero")
    (special / "passwd.yaml").symlink_to("/etc/passwd")
    (special / "loop-a.yaml").symlink_to(special / "loop-b.yaml")
    (special / "loop-b.yaml").symlink_to(special / "loop-a.yaml")
    names = {p.name: str(p) for p in special.iterdir()}
    for device in ("/dev/zero", "/dev/full", "/dev/null", "/dev/urandom", "/dev/stdin", "/dev/tty"):
        names[device] = device
    for foreign in ("/etc/passwd", "/etc/shadow", "/proc/self/mem", "/proc/self/environ", "/proc/self/fd/0"):
        names[foreign] = foreign
    names["relative passwd"] = "../../../../../../etc/passwd"
    names["relative robot"] = "plrcm.yaml"
    names["missing"] = str(folder / "missing.yaml")
    names["long"] = "/" + "a" * 5000 + ".yaml"
    names["NUL"] = "a\0.yaml"
    names["empty"] = ""
    return names


# -- hostile values -----------------------------------------------------------------------


def _deep(depth: int) -> Any:
    value: Any = 1.0
    for _ in range(depth):
        value = [value]
    return value


HOSTILE_VALUES: list[Callable[[], Any]] = [
    lambda: None,
    lambda: True,
    lambda: False,
    lambda: 0,
    lambda: -1,
    lambda: 1,
    lambda: 2**53,
    lambda: 2**53 + 1,
    lambda: -(2**63),
    lambda: 10**15,
    lambda: 1e308,
    lambda: -1e308,
    lambda: 5e-324,
    lambda: 0.5,
    lambda: -0.0,
    lambda: "",
    lambda: "x",
    lambda: "nan",
    lambda: "inf",
    lambda: "-inf",
    lambda: "1e999",
    lambda: "\ud800",
    lambda: "\x00",
    lambda: "\x1b[31mred",
    lambda: "a" * 10_000,
    lambda: "é" * 1000,
    lambda: "/dev/zero",
    lambda: "/etc/passwd",
    lambda: "../../etc/passwd",
    lambda: [],
    lambda: [1],
    lambda: [[1]],
    lambda: _deep(20),
    lambda: _deep(12),
    lambda: {},
    lambda: {"repr": "x"},
    lambda: {"repr": 5},
    lambda: {"a": 1},
    lambda: [0.0] * 10_000,
    lambda: [0.0] * 100_000,
    lambda: ["x"] * 300,
    lambda: [None] * 8,
    lambda: ["nan"] * 8,
    lambda: [1e308] * 8,
    lambda: [True] * 8,
    lambda: "0" * 64,
    lambda: "f" * 63,
    lambda: "clarabel",
    lambda: "cvxpy",
    lambda: "ok",
    lambda: "deadline",
    lambda: "invalid-input",
    lambda: "infeasible",
]

RAW_TOKENS = [
    "NaN",
    "Infinity",
    "-Infinity",
    "1e999",
    "-1e999",
    "9" * 401,
    "9" * 5000,
    "0." + "0" * 100 + "1",
    "[" * 100_000,
    "[" * 17 + "]" * 17,
    "{" * 50_000,
    "true",
    "null",
    '"x"',
    "{}",
    "1,1",
    "01",
    "-",
    "1e",
    '"\\ud800"',
    '"\\u0000"',
    '"' + "\\" * 10_000 + '"',
    '"' + '\\"' * 10_000,
]


def _records(lines: list[bytes]) -> list[dict[str, Any]]:
    out = []
    for line in lines:
        record = json.loads(line)
        del record["chain"], record["prev"]
        out.append(record)
    return out


def _seal_all(records: list[dict[str, Any]]) -> bytes:
    chain, prev, out = Chain(), "0" * 64, []
    for record in records:
        line, prev = chain.seal(record, prev)
        out.append(line.encode())
    return b"".join(out)


def _seal_raw(lines: list[bytes], index: int, content: bytes) -> bytes:
    """``lines`` with line ``index`` replaced by the raw ``content`` (sealed), later lines chained to it."""
    chain = Chain()
    out = list(lines[:index])
    prev = chain.digest(content)
    out.append(content[:-1] + b',"chain":"' + prev.encode() + b'"}\n')
    for line in lines[index + 1 :]:
        record = json.loads(line)
        del record["chain"], record["prev"]
        sealed, prev = chain.seal(record, prev)
        out.append(sealed.encode())
    return b"".join(out)


def _mutate(value: Any, rng: random.Random, depth: int = 0) -> Any:
    """``value`` with one part replaced, deleted or added (a copy)."""
    if isinstance(value, dict) and value and (depth == 0 or rng.random() < 0.7):
        key = rng.choice(list(value))
        out = dict(value)
        roll = rng.random()
        if roll < 0.1:
            del out[key]
        elif roll < 0.15:
            out[rng.choice(["extra", "chain", "closed", "step", "\x1b", "prev"])] = rng.choice(HOSTILE_VALUES)()
        else:
            out[key] = _mutate(value[key], rng, depth + 1)
        return out
    if isinstance(value, list) and value and rng.random() < 0.6:
        out_list = list(value)
        i = rng.randrange(len(value))
        roll = rng.random()
        if roll < 0.1:
            del out_list[i]
        elif roll < 0.2:
            out_list.append(rng.choice(HOSTILE_VALUES)())
        else:
            out_list[i] = _mutate(value[i], rng, depth + 1)
        return out_list
    if isinstance(value, float) and rng.random() < 0.3:
        return float(np.nextafter(value, np.inf))  # a valid value, only different
    return rng.choice(HOSTILE_VALUES)()


# -- the cases ----------------------------------------------------------------------------


def cases(real: list[bytes], special: dict[str, str], rng: random.Random, count: int) -> Iterator[Case]:
    """``count`` hostile cases made from the real log's lines, mixed by KINDS."""
    blob = b"".join(real)
    records = _records(real)
    kinds = rng.choices(list(KINDS), weights=list(KINDS.values()), k=count)
    for kind in kinds:
        if kind == "bytes":
            data = bytearray(blob)
            for _ in range(rng.randint(1, 8)):
                at = rng.randrange(len(data))
                op = rng.choice(["flip", "insert", "delete", "duplicate"])
                if op == "flip":
                    data[at] = rng.randrange(256)
                elif op == "insert":
                    data[at:at] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
                elif op == "delete":
                    del data[at : at + rng.randint(1, 64)]
                else:
                    data[at:at] = data[at : at + rng.randint(1, 256)]
            yield Case(kind, f"byte mutations (seeded) of {len(blob)} bytes", bytes(data))
        elif kind == "lines":
            lines = list(real)
            op = rng.choice(["delete", "duplicate", "swap", "move", "cut", "cut-line", "garbage", "truncate"])
            i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
            if op == "delete":
                del lines[i]
            elif op == "duplicate":
                lines.insert(j, lines[i])
            elif op == "swap":
                lines[i], lines[j] = lines[j], lines[i]
            elif op == "move":
                lines.insert(j, lines.pop(i))
            elif op == "cut":
                lines = lines[:i]
            elif op == "cut-line":
                lines = [*lines[:i], lines[i][: rng.randrange(len(lines[i]))]]
            elif op == "garbage":
                lines.insert(
                    j, rng.choice([b"\n", b"{}\n", b"null\n", b"\r\n", b"[" * 1000 + b"\n", b"\x00" * 10 + b"\n"])
                )
            else:
                lines[i] = lines[i][: rng.randrange(len(lines[i]))] + b"\n"
            yield Case(kind, f"{op} lines {i}, {j}", b"".join(lines))
        elif kind == "fields":
            index = rng.randrange(len(records))
            mutated = [*records[:index], _mutate(records[index], rng), *records[index + 1 :]]
            yield Case(kind, f"record {index} mutated", _seal_all(mutated))
        elif kind == "tokens":
            index = rng.randrange(len(real))
            content = real[index][: real[index].index(b',"chain":"')] + b"}"
            spots = [m.span() for m in re.finditer(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?", content)]
            token = rng.choice(RAW_TOKENS).encode()
            roll = rng.random()
            if roll < 0.15:
                content = content.replace(b'{"', b'{"step":1,"', 1)  # a duplicate key, or an unknown one
                what = "duplicate key"
            elif roll < 0.3:
                at = rng.randrange(1, len(content) - 1)
                content = content[:at] + bytes([rng.choice([0xFF, 0xC0, 0x80, 0xED])]) + content[at:]
                what = "a byte that is not UTF-8"
            else:
                a, b = rng.choice(spots)
                content = content[:a] + token + content[b:]
                what = f"token {token[:20]!r}... for a number"
            yield Case(kind, f"line {index + 1}: {what}", _seal_raw(real, index, content))
        elif kind == "whole":
            choice = rng.randrange(7)
            data = [
                b"[" * 100_000 + b"\n",
                b'{"format":"ccmc-steplog","x":"' + b"y" * (2 * 1024 * 1024) + b'"}\n',
                bytes(rng.randrange(256) for _ in range(rng.randint(1, 4096))),
                b"\x00" * 100_000,
                b"\n" * 10_000,
                b"",
                real[0] + b"{" * 100_000 + b"\n",
            ][choice]
            yield Case(kind, f"whole file #{choice}", data)
        elif kind == "paths":
            name = rng.choice(sorted(special))
            target = special[name]
            which = rng.choice(["robot", "task"])
            header = json.loads(json.dumps(records[0]))
            try:
                digest = file_hash(target) if rng.random() < 0.5 else "0" * 64
            except CcmcError:
                digest = "0" * 64
            header[which] = {"path": target, "files": [{"path": target, "sha256": digest}]}
            known = digest != "0" * 64
            yield Case(kind, f"{which} file: {name}", _seal_all([header, *records[1:]]), content_known=known)
        else:
            name = rng.choice(
                [
                    "fifo.jsonl",
                    "dir.jsonl",
                    "big.jsonl",
                    "zero.jsonl",
                    "/dev/zero",
                    "/dev/null",
                    "/dev/full",
                    "/proc/self/mem",
                    "/proc/self/environ",
                    "/etc/passwd",
                    "NUL",
                    "missing",
                ]
            )
            yield Case(kind, f"the log is {name}", None, special.get(name, name))


# -- running ------------------------------------------------------------------------------

_CONTROL = re.compile(r"[\x00-\x09\x0b-\x1f\x7f]")


def run_case(case: Case, file: Path, show: str = "") -> str:
    """Replay one case; its outcome, or raise AssertionError describing a failure.

    ``show``: print the case and its message when its outcome starts with this.
    """
    path = file if case.path is None else case.path
    if case.data is not None:
        file.write_bytes(case.data)
    signal.alarm(ALARM_S)
    try:
        report = replay(path)
        outcome = "replayed: identical" if report.identical else "replayed: different"
        text = report.summary()
    except LogIntegrityError as exc:
        outcome, text = "integrity error", str(exc)
        assert exc.line >= 1, f"integrity error without a line: {exc}"
    except SpecError as exc:
        outcome, text = "located error", str(exc)
        for issue in exc.issues:
            in_log = issue.file == str(path) and issue.line >= 1
            unreadable = issue.message.startswith(("cannot read the step log", "cannot read the"))
            other_file = issue.file != str(path)  # a logged file (checked against its hash) that does not load
            assert in_log or unreadable or other_file, f"issue not located: {issue}"
    except AlarmError:
        raise AssertionError(f"no answer within {ALARM_S} s") from None
    except CcmcError as exc:
        outcome, text = f"refused: {type(exc).__name__}", str(exc)
    finally:
        signal.alarm(0)
    if show and outcome.startswith(show):
        print(f"{case.kind}: {case.what}: {outcome}: {text[:500]}")
    assert not _CONTROL.search(text), f"a control character in the message: {text[:300]!r}"
    assert PASSWD not in text, f"the first line of /etc/passwd in the message: {text[:300]!r}"
    if not case.content_known:
        assert "hunter2" not in text, f"the content of secret.yaml in the message: {text[:300]!r}"
    return outcome


def campaign(count: int, seed: int, show: str = "") -> Results:
    """Run ``count`` seeded hostile cases; their outcomes, the failures, the slowest."""
    results = Results()
    previous = signal.signal(signal.SIGALRM, _ring)
    with tempfile.TemporaryDirectory(prefix="fuzz-replay-") as tmp:
        folder = Path(tmp)
        real_path = make_real_log(folder)
        special = make_special_files(folder)
        assert replay(real_path).identical  # warm up: compile, caches
        blob = real_path.read_bytes()
        real = blob.splitlines(keepends=True)
        file = folder / "case.jsonl"
        rng = random.Random(seed)
        start = time.perf_counter()
        for n, case in enumerate(cases(real, special, rng, count)):
            t0 = time.perf_counter()
            try:
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always")
                    outcome = run_case(case, file, show)
                for w in caught:
                    where = f"{Path(w.filename).relative_to(ROOT) if w.filename.startswith(str(ROOT)) else w.filename}"
                    results.warnings[f"{w.category.__name__} at {where}:{w.lineno}: {w.message}"] += 1
                if case.data == blob and outcome == "replayed: identical":
                    outcome = "unchanged (a mutation that undid itself)"
            except Exception as exc:  # anything but the allowed outcomes is a failure
                outcome = "FAILURE"
                detail = "".join(traceback.format_exception_only(type(exc), exc)).strip()
                results.failures.append(f"#{n} {case.kind}: {case.what}: {detail[:2000]}")
                keep = folder.parent / f"fuzz-replay-failure-{seed}-{n}.jsonl"
                if case.data is not None:
                    keep.write_bytes(case.data)
                    results.failures[-1] += f" (input kept in {keep})"
            results.add(case, outcome, time.perf_counter() - t0)
        results.seconds = time.perf_counter() - start
    signal.signal(signal.SIGALRM, previous)
    return results


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KB on Linux


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--count", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--show", default="", help="print the cases whose outcome starts with this")
    args = parser.parse_args()
    results = campaign(args.count, args.seed, args.show)
    print(f"{results.count} hostile logs (seed {args.seed}) in {results.seconds:.1f} s")
    for kind in KINDS:
        outcomes = results.outcomes.get(kind, Counter())
        listing = ", ".join(f"{name} {n}" for name, n in sorted(outcomes.items()))
        print(f"  {kind:8s} {sum(outcomes.values()):5d}: {listing}")
    print(f"slowest: {results.slowest[0] * 1000:.0f} ms ({results.slowest[1]})")
    print(f"peak RSS: {peak_rss_mb():.0f} MB")
    for text, n in results.warnings.most_common():
        print(f"warning ({n} inputs): {text}")
    print(f"failures: {len(results.failures)}")
    for failure in results.failures[:20]:
        print(f"  {failure}")
    return 1 if results.failures else 0


if __name__ == "__main__":
    sys.exit(main())
