"""`ccmc teleop` under a flood: many lines as fast as a pipe takes them, then silence.

    .venv/bin/python benchmarks/teleop_flood.py --lines 100000

It starts `ccmc teleop` on the shipped translate-gaze task and PLRCM robot and waits for its
``ready`` record. For each kind of flood (``dx`` lines, ``v`` lines, and a hostile mix of
motion commands, invalid lines and weight changes) it writes the lines to its stdin in one
go, notes the time the last byte was written (``time.monotonic`` once the write returned,
the clock of the records' ``time`` field) and stays silent for a while; then it sends a stop.

All floods go to one process, one after the other. It prints, per flood: the lines and the
rate the pipe took them at (lines/s absorbed), the moving cycles during the flood and the
largest ``age_ms`` of a command that moved, the latest motion after the last byte (must be
at most the timeout); then the peak memory (VmHWM) of the `ccmc teleop` process when ready
and after the floods, and its end record (with the count of error records). Exit status 1
if any motion came later than the timeout after the last byte. Linux only (reads /proc).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
TASK = ROOT / "tasks" / "translate-gaze.yaml"
ROBOT = ROOT / "robots" / "plrcm.yaml"
MOVING = ("ok", "outside-limits")

DX = b'{"dx": [0.0001, 0, 0, 0, 0, 0]}\n'
V = b'{"v": [0.01, 0, 0, 0, 0, 0]}\n'
HOSTILE = [
    DX,
    V,
    b'{"dx": [1' + b"0" * 400 + b", 0, 0, 0, 0, 0]}\n",
    b'{"v": [0, 0, 0, 0, 0, 0], "t": 1e308}\n',
    b'{"dx": [NaN, 0, 0, 0, 0, 0]}\n',
    b'{"dx": [true, 0, 0, 0, 0, 0], "dx": [0, 0, 0, 0, 0, 0]}\n',
    b'{"weights": {"gaze": "HHHLLH"}}\n',
    b'{"weights": {"gaze": 1e300}}\n',
    b"[" * 5000 + b"\n",
    b"\xff\xfe not utf-8\n",
    b"not json at all\n",
]


def payload(kind: str, lines: int) -> bytes:
    if kind == "dx":
        return DX * lines
    if kind == "v":
        return V * lines
    return b"".join(HOSTILE[i % len(HOSTILE)] for i in range(lines))


@dataclass
class Flood:
    """What one flood showed (times in s on time.monotonic)."""

    kind: str
    lines: int
    bytes: int
    first_byte: float
    last_byte: float
    moving: list[dict[str, Any]] = field(default_factory=list)
    """the moving cycles from the flood's first byte until the next flood (or the stop)"""

    @property
    def write_s(self) -> float:
        return self.last_byte - self.first_byte

    @property
    def latest_after_last_byte_ms(self) -> float | None:
        if not self.moving:
            return None
        return (max(c["time"] for c in self.moving) - self.last_byte) * 1e3

    @property
    def moving_during(self) -> int:
        return sum(1 for c in self.moving if c["time"] <= self.last_byte)


@dataclass
class Run:
    floods: list[Flood]
    peak_kib: int
    """VmHWM of the ccmc teleop process (KiB), read before the stop"""
    ready_kib: int
    """its VmHWM once it was ready, before the first flood (KiB)"""
    end: dict[str, Any] | None
    returncode: int | None


def _peak_kib(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def run_floods(
    kinds: list[str], lines: int, timeout_ms: float = 250.0, rate: float = 100.0, silence_s: float = 1.0
) -> Run:
    """One `ccmc teleop` process; each flood in turn, each followed by silence; then a stop."""
    cmd = [sys.executable, "-m", "ccmc.cli.main", "teleop", str(TASK), "--robot", str(ROBOT)]
    cmd += ["--rate", str(rate), "--timeout", str(timeout_ms)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    assert proc.stdin is not None and proc.stdout is not None
    records: list[dict[str, Any]] = []
    ready = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for raw in proc.stdout:
            record = json.loads(raw)
            if record["type"] == "ready":
                ready.set()
            records.append(record)
        ready.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    floods: list[Flood] = []
    try:
        if not ready.wait(300) or proc.poll() is not None:
            raise RuntimeError("ccmc teleop did not start")
        ready_kib = _peak_kib(proc.pid)
        for kind in kinds:
            data = payload(kind, lines)
            t0 = time.monotonic()
            proc.stdin.write(data)
            proc.stdin.flush()
            floods.append(Flood(kind, lines, len(data), t0, time.monotonic()))
            time.sleep(max(silence_s, 4 * timeout_ms / 1e3))
        peak = _peak_kib(proc.pid)
        proc.stdin.write(b'{"stop": true}\n')
        proc.stdin.close()
        proc.wait(120)
        reader.join(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    end = None
    bounds = [f.first_byte for f in floods[1:]] + [math.inf]
    for r in records:
        if r["type"] == "end":
            end = r
            continue
        if r["type"] != "cycle" or r["status"] not in MOVING:
            continue
        for f, until in zip(floods, bounds, strict=True):
            if f.first_byte <= r["time"] < until:
                f.moving.append(r)
    return Run(floods, peak, ready_kib, end, proc.returncode)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lines", type=int, default=100_000)
    parser.add_argument("--timeout", type=float, default=250.0, help="dead-man timeout (ms)")
    parser.add_argument("--kinds", default="dx,v,hostile")
    args = parser.parse_args(argv)
    run = run_floods(args.kinds.split(","), args.lines, args.timeout)
    late = 0
    for f in run.floods:
        latest = f.latest_after_last_byte_ms
        max_age = max((c["age_ms"] for c in f.moving), default=float("nan"))
        print(
            f"{f.kind}: {f.lines} lines ({f.bytes / 1e6:.1f} MB) in {f.write_s:.2f} s = {f.lines / f.write_s:,.0f}"
            f" lines/s absorbed; moving cycles: {f.moving_during} during the flood, {len(f.moving)} in all, largest"
            f" age_ms {max_age:.1f}; latest motion {'none' if latest is None else f'{latest:+.1f} ms'} after the"
            f" last byte (timeout {args.timeout:g} ms)"
        )
        if latest is not None and latest > args.timeout:
            late += 1
    print(
        f"peak memory (VmHWM) of ccmc teleop: {run.ready_kib / 1024:.0f} MiB when ready, {run.peak_kib / 1024:.0f} MiB"
        f" after the floods; end record: {run.end}; exit status {run.returncode}"
    )
    print(f"floods with motion later than the timeout after the last byte: {late}")
    return 1 if late or run.returncode != 0 else 0


if __name__ == "__main__":
    sys.exit(main())
