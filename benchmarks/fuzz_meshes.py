"""Mesh files: reading the shipped ones, and 10^4 hostile mutations through ``ccmc validate``'s check.

Times ccmc's reader (``ccmc.envelope.mesh_file``: read, merge) on the shipped meshes (median
of 20), then checks seeded mutations of a file of each format and variant (the generator and
files of tests/test_mesh_file.py: bytes flipped, inserted, deleted, cut, repeated, digits
changed, huge counts written in) as ``ccmc validate`` checks a task's mesh region
(:func:`ccmc.validate.check_task`). Prints per format the files that passed and that were
refused, failures (any exception, any warning, an issue not located at the task's mesh entry
or of more than one line), the slowest check and the peak RSS. Needs the test extra (trimesh
and pytest, for the test module). Exit status 1 on a failure or a check slower than
``--max-seconds``.

    .venv/bin/python benchmarks/fuzz_meshes.py [--count 10000] [--max-seconds 1]
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import test_mesh_file as corpus  # noqa: E402

import ccmc  # noqa: E402
from ccmc.envelope.mesh_file import merge_vertices, read_mesh  # noqa: E402
from ccmc.validate import check_task  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=10_000, help="mutated files in all (default 10^4)")
    parser.add_argument("--max-seconds", type=float, default=1.0, help="slowest check allowed (default 1 s)")
    args = parser.parse_args()
    for path in sorted(corpus.MESHES.glob("*.stl")):
        data = path.read_bytes()
        times = []
        for _ in range(20):
            start = time.perf_counter()
            merge_vertices(*read_mesh(data, "stl", corpus.LIMIT))
            times.append(time.perf_counter() - start)
        median = 1e3 * statistics.median(times)
        print(f"{path.name} ({len(data)} bytes): read and merged in {median:.2f} ms (median of 20)")
    per_file = max(1, args.count // len(corpus.FUZZED))
    failures: list[str] = []
    slowest = (0.0, "")
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        for index, (kind, data) in enumerate(corpus.FUZZED):
            (work / "task.yaml").write_text(corpus.TASK.format(file=f"m{index}.{kind}"))
            task = ccmc.load_task(work / "task.yaml")
            mesh = work / f"m{index}.{kind}"
            rng = np.random.default_rng(1000 + index)
            outcomes = {"ok": 0, "refused": 0}
            for n, mutated in enumerate(corpus._mutations(data, rng, per_file)):
                mesh.write_bytes(mutated)
                start = time.perf_counter()
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("error")
                        issues = check_task(task)
                except Exception as exc:  # the finding: anything but located issues
                    failures.append(f"{kind}-{index} mutation {n}: {type(exc).__name__}: {exc}"[:300])
                    continue
                took = time.perf_counter() - start
                if took > slowest[0]:
                    slowest = (took, f"{kind}-{index} mutation {n}")
                for issue in issues:
                    if (issue.file, issue.line) != (str(work / "task.yaml"), corpus.FILE_LINE) or "\n" in str(issue):
                        failures.append(f"{kind}-{index} mutation {n}: not located: {issue}"[:300])
                outcomes["refused" if issues else "ok"] += 1
            print(f"{kind}-{index}: {per_file} mutations, {outcomes['ok']} read, {outcomes['refused']} refused")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"failures: {len(failures)}; slowest check {1e3 * slowest[0]:.1f} ms ({slowest[1]}); peak RSS {rss:.0f} MB")
    for line in failures[:20]:
        print("  " + line)
    return 1 if failures or slowest[0] > args.max_seconds else 0


if __name__ == "__main__":
    sys.exit(main())
