"""Benchmark: FK + body Jacobian of the PLRCM gaze frame at random q, through the public API.

Run from the repository root::

    python benchmarks/bench_kinematics.py            # median and p90 per call, microseconds

Each of ``--repeat`` samples times ``--number`` calls of ``Robot.fk_jacobian(q, "gaze")``,
each call at a different seeded random q within the joint limits, and reports the mean
call time of the sample; the median and 90th percentile are over the samples. The target
(issue 2) is a median <= 30 us on a 2-core machine. This is a script, not a timed test.
"""

from __future__ import annotations

import argparse
import itertools
import os
import platform
import statistics
import timeit
from pathlib import Path

import numpy as np

import ccmc

ROBOT = Path(__file__).resolve().parent.parent / "robots" / "plrcm.yaml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=200, help="number of samples (default 200)")
    parser.add_argument("--number", type=int, default=500, help="calls per sample (default 500)")
    parser.add_argument("--frame", default="gaze", help="frame (default gaze)")
    args = parser.parse_args()

    robot = ccmc.load_robot(ROBOT)
    rng = np.random.default_rng(0)
    configs = list(rng.uniform(robot.lower, robot.upper, size=(1009, robot.n)))
    qs = itertools.cycle(configs)
    fk_jacobian, frame = robot.fk_jacobian, args.frame
    fk_jacobian(configs[0], frame)  # warm up

    samples = timeit.repeat(lambda: fk_jacobian(next(qs), frame), number=args.number, repeat=args.repeat)
    per_call_us = sorted(s / args.number * 1e6 for s in samples)
    median = statistics.median(per_call_us)
    p90 = per_call_us[min(len(per_call_us) - 1, int(0.9 * len(per_call_us)))]
    print(
        f"{robot.name} {frame}: fk_jacobian median {median:.1f} us, p90 {p90:.1f} us, best {per_call_us[0]:.1f} us "
        f"({args.repeat} x {args.number} calls at random q; numpy {np.__version__}, "
        f"Python {platform.python_version()}, {os.cpu_count()} cores)"
    )
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    if load > 0.5 * (os.cpu_count() or 1):
        print(f"note: load average {load:.1f} on {os.cpu_count()} cores: other work inflates these times")


if __name__ == "__main__":
    main()
