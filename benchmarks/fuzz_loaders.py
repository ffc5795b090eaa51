"""10^4 hostile inputs through the robot and task loaders and ``ccmc validate``: time and memory.

The inputs are the hostile corpus of tests/test_fuzz_loaders.py (the suite runs a sample of
it): mutations of the shipped files, wrong types, huge numbers, booleans, pathological
strings, deep nesting, special files (/dev/zero, FIFOs, directories, symlinks), files over
the size limit, hostile ``extend`` chains and inputs at every size limit. Each is a file,
loaded with ``ccmc.load_robot`` / ``ccmc.load_task`` and checked with
``ccmc.validate.validate_paths`` (what ``ccmc validate FILE`` runs); a loaded robot is then
run through FK at home and a loaded task compiled for the PLRCM.

    .venv/bin/python benchmarks/fuzz_loaders.py --count 10000 --seed hostile

prints the counts, failures (anything but a located SpecError, a message showing a planted
secret, a sentinel file created by a YAML tag), the slowest input's time for loading and for
validate, and the peak RSS with the input that raised it most. Exit status 1 on a failure, an
input slower than --max-seconds (1 s) or a peak RSS over --max-rss-mb (500 MB).
"""

from __future__ import annotations

import argparse
import collections
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import test_fuzz_loaders as fl  # noqa: E402


def _rss_mb() -> float:
    """Peak resident set size of this process so far, MB (ru_maxrss is KiB on Linux)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1024 if sys.platform != "darwin" else peak / 2**20


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=10_000)
    parser.add_argument("--seed", default="hostile")
    parser.add_argument("--max-seconds", type=float, default=1.0)
    parser.add_argument("--max-rss-mb", type=float, default=500.0)
    args = parser.parse_args()

    started = time.perf_counter()
    rss_start = _rss_mb()
    failures: list[str] = []
    by_generator: collections.Counter[str] = collections.Counter()
    loaded = errors = 0
    slowest = (0.0, "")
    slowest_validate = (0.0, "")
    rss_step = (0.0, "")
    with tempfile.TemporaryDirectory(prefix="ccmc-fuzz-") as tmp:
        sentinel = fl.Sentinel(Path(tmp) / "pwned")
        (Path(tmp) / "work").mkdir()
        corpus = fl.Corpus(Path(tmp) / "work", sentinel)
        for case in fl.hostile_corpus(corpus, args.count, args.seed):
            by_generator[case.label.split(" ", 2)[1].rstrip(":")] += 1
            before = _rss_mb()
            try:
                outcome = fl.run_case(case)
            except BaseException as exc:  # pytest.fail raises an exception outside Exception
                if isinstance(exc, KeyboardInterrupt):
                    raise
                failures.append(f"{case.label}: {str(exc).splitlines()[0][:300]}")
                continue
            after = _rss_mb()
            if after - before > rss_step[0]:
                rss_step = (after - before, case.label)
            loaded += outcome.loaded
            errors += not outcome.loaded
            if outcome.seconds > slowest[0]:
                slowest = (outcome.seconds, case.label)
            if outcome.validate_seconds > slowest_validate[0]:
                slowest_validate = (outcome.validate_seconds, case.label)
        if sentinel.path.exists():
            failures.append("a YAML tag executed code (the sentinel file was created)")
    elapsed = time.perf_counter() - started
    peak = _rss_mb()

    print(f"fuzz_loaders: {args.count} hostile inputs (seed {args.seed!r}) in {elapsed:.1f} s")
    print("generators: " + ", ".join(f"{name} {n}" for name, n in by_generator.most_common()))
    print(f"loaded {loaded}, located SpecError {errors}, failures {len(failures)}")
    print(f"slowest load: {slowest[0]:.3f} s ({slowest[1]})")
    print(f"slowest validate: {slowest_validate[0]:.3f} s ({slowest_validate[1]})")
    print(f"peak RSS: {peak:.0f} MB (after imports {rss_start:.0f} MB)")
    print(f"largest rise of the peak in one input: {rss_step[0]:.0f} MB ({rss_step[1]})")
    for failure in failures[:20]:
        print("FAILURE", failure)
    bad = failures or max(slowest[0], slowest_validate[0]) > args.max_seconds or peak > args.max_rss_mb
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
