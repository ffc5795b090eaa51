"""What a step log costs a teleoperation cycle: the loop with and without ``--log``, one process.

    .venv/bin/python benchmarks/teleop_log.py [--cycles 2000] [--rates 100,10000] [--backend clarabel]

``ccmc.TeleopLoop`` runs in this process on the real clock (``time.monotonic``, ``time.sleep``),
translate-gaze on the 8-axis PLRCM, fed a held velocity from a thread (re-sent every 20 ms,
within the 250 ms timeout). At each rate it runs ``--cycles`` cycles three ways, in turn
(``--rounds`` times, so that machine load hits each alike): no log, a step log (SHA-256 chain),
a keyed step log (HMAC-SHA256). Per way it prints, over the cycles that stepped a velocity:

- ``log_us``: the median time of logging a step, timed around the loop's own calls (making
  the line: fingerprint, encoding, chain; and writing it: one ``write``), µs;
- ``work_ms`` and ``step_ms``: the medians of the cycle records' fields; ``work - step`` is
  what the cycle spends besides the controller's step (the log's share is in it);
- ``missed``: cycles whose work took longer than one period (of all cycles run that way).

The logs go to a temporary folder (the file system of ``$TMPDIR``).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ccmc.controller import Controller
from ccmc.robot_file import load_robot
from ccmc.steplog import StepLog
from ccmc.task_file import load_task
from ccmc.teleop import QueueSource, TeleopLoop

ROOT = Path(__file__).resolve().parent.parent
V = {"v": [0.5, 0, 0, 0, 0, 0.001]}
KEY = b"0123456789abcdef0123456789abcdef"


def timed(calls: list[float], method: Callable[..., Any]) -> Callable[..., Any]:
    def wrapper(*args: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return method(*args)
        finally:
            calls.append(time.perf_counter() - t0)

    return wrapper


def session(controller: Controller, rate: float, cycles: int, log: StepLog | None) -> dict[str, Any]:
    """One session of ``cycles`` cycles; the cycle records and the logging times (s) per step."""
    source = QueueSource()
    records: list[dict[str, Any]] = []
    seal: list[float] = []
    write: list[float] = []
    if log is not None:
        log.seal = timed(seal, log.seal)  # type: ignore[method-assign]
        log.write = timed(write, log.write)  # type: ignore[method-assign]
    loop = TeleopLoop(controller, source, records.append, rate_hz=rate, timeout_s=0.25, max_cycles=cycles, log=log)
    done = threading.Event()

    def feed() -> None:
        while not done.wait(0.02):
            source.put(V)

    source.put(V)
    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    try:
        loop.run()
    finally:
        done.set()
        feeder.join()
    steps = [r for r in records if r["type"] == "cycle" and r["source"] == "v"]
    return {
        "cycles": [r for r in records if r["type"] == "cycle"],
        "steps": steps,
        # per logged step: the line's making (once; twice on a held step) and its write
        "log": [s + w for s, w in zip(seal[1:], write[1:], strict=False)],  # [0]: the warm-up
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cycles", type=int, default=2000, help="cycles a session (default 2000)")
    parser.add_argument("--rates", default="100,10000", help="control rates (Hz), comma-separated")
    parser.add_argument("--rounds", type=int, default=3, help="sessions each way at each rate (default 3)")
    parser.add_argument("--backend", default="clarabel")
    args = parser.parse_args()
    robot = load_robot(ROOT / "robots" / "plrcm.yaml")
    task = load_task(ROOT / "tasks" / "translate-gaze.yaml")
    ways = ("no log", "log", "keyed log")
    with tempfile.TemporaryDirectory() as folder:
        for rate in (float(r) for r in args.rates.split(",")):
            results: dict[str, list[dict[str, Any]]] = {w: [] for w in ways}
            for n in range(args.rounds):
                for way in ways:
                    controller = Controller(robot, task, backend=args.backend)
                    log = None
                    if way != "no log":
                        key = KEY if way == "keyed log" else None
                        log = StepLog(Path(folder) / f"{rate:g}-{n}-{way}.jsonl", controller, key=key)
                    results[way].append(session(controller, rate, args.cycles, log))
            print(f"{rate:g} Hz ({1e3 / rate:g} ms period), {args.rounds} x {args.cycles} cycles each way:")
            for way in ways:
                steps = [s for run in results[way] for s in run["steps"]]
                cycles = [c for run in results[way] for c in run["cycles"]]
                logged = [t for run in results[way] for t in run["log"]]
                work = statistics.median(s["timing"]["work_ms"] for s in steps)
                step = statistics.median(s["timing"]["step_ms"] for s in steps)
                log_us = f"{statistics.median(logged) * 1e6:6.1f}" if logged else "     -"
                missed = sum(c["timing"]["missed"] for c in cycles)
                print(
                    f"  {way:9}  log_us {log_us}  work_ms {work:.4f}  step_ms {step:.4f}  work-step_us "
                    f"{(work - step) * 1e3:6.1f}  missed {missed}/{len(cycles)}  stepped {len(steps)}"
                )


if __name__ == "__main__":
    main()
