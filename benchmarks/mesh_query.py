"""Closest-point queries on a 100,000-triangle mesh: the candidate libraries for mesh envelopes.

Each candidate answers "the nearest point of the surface to x" for the same 2,000 points
near the organ surface of examples/make_meshes.py at 100,320 triangles; the median time of
one query (after building its structure once) and the largest disagreement of its distances
with coal's are printed. Candidates that are not installed are listed as such:

- coal (``ccmc[mesh]``): BVH of OBBRSS nodes, a point as a zero-radius sphere;
- python-fcl: the Flexible Collision Library coal extends, the same query;
- trimesh: ``trimesh.proximity.closest_point`` (an R-tree of triangle bounds, needs rtree);
- the faces of ccmc's own compiled loop (``closest_on_faces``) over every triangle: a brute
  force baseline, no acceleration structure.

    pip install python-fcl rtree     # the optional candidates
    python benchmarks/mesh_query.py [--points 2000]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples"))

import make_meshes  # noqa: E402


def timed(query: Callable[[np.ndarray], float], points: np.ndarray) -> tuple[float, np.ndarray]:
    times, dist = [], []
    for x in points:
        t0 = time.perf_counter()
        d = query(x)
        times.append(time.perf_counter() - t0)
        dist.append(d)
    return float(np.median(times)), np.array(dist)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=2000)
    args = parser.parse_args()
    mesh = make_meshes.organ(265, 191)
    V, F = np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64)
    rng = np.random.default_rng(5)
    lo, hi = V.min(axis=0), V.max(axis=0)
    points = rng.uniform(lo, hi, size=(args.points, 3))
    points[:, 2] = rng.uniform(lo[2] - 5, hi[2] + 20, size=args.points)
    print(f"mesh: {len(F)} triangles; {args.points} query points; median time of one query")
    rows: list[tuple[str, str, float, np.ndarray | None]] = []

    import coal

    model = coal.BVHModelOBBRSS()
    model.beginModel(len(F), len(V))
    model.addVertices(V)
    model.addTriangles(F)
    model.endModel()
    sphere, eye, request, result = coal.Sphere(0.0), coal.Transform3s(), coal.DistanceRequest(), coal.DistanceResult()
    rot = np.eye(3)

    def coal_query(x: np.ndarray) -> float:
        result.clear()
        return float(coal.distance(model, eye, sphere, coal.Transform3s(rot, x), request, result))

    t, ref = timed(coal_query, points)
    rows.append(("coal", coal.__version__ if hasattr(coal, "__version__") else "", t, ref))

    try:
        import fcl

        bvh = fcl.BVHModel()
        bvh.beginModel(len(V), len(F))
        bvh.addSubModel(V, F)
        bvh.endModel()
        surface = fcl.CollisionObject(bvh, fcl.Transform())
        probe = fcl.CollisionObject(fcl.Sphere(1e-9), fcl.Transform())
        req = fcl.DistanceRequest()

        def fcl_query(x: np.ndarray) -> float:
            probe.setTranslation(x)
            return float(fcl.distance(surface, probe, req, fcl.DistanceResult()))

        t, d = timed(fcl_query, points)
        rows.append(("python-fcl", getattr(fcl, "__version__", ""), t, d))
    except ImportError:
        rows.append(("python-fcl", "not installed", 0.0, None))

    try:
        import rtree  # noqa: F401
        import trimesh

        def trimesh_query(x: np.ndarray) -> float:
            _, d, _ = trimesh.proximity.closest_point(mesh, x[None, :])
            return float(d[0])

        mesh.triangles_tree  # noqa: B018  (built once, not timed)
        t, d = timed(trimesh_query, points[: min(len(points), 300)])
        rows.append(("trimesh + rtree", trimesh.__version__, t, d))
    except ImportError:
        rows.append(("trimesh + rtree", "not installed", 0.0, None))

    from ccmc.envelope.mesh import closest_on_faces

    every = np.arange(len(F), dtype=np.int64)
    out, dist = np.zeros((len(F), 3)), np.zeros(len(F))

    def brute(x: np.ndarray) -> float:
        closest_on_faces(V, F, every, x, out, dist)
        return float(dist.min())

    brute(points[0])  # compiles
    t, d = timed(brute, points[:200])
    rows.append(("every face (ccmc loop)", "", t, d))

    print(f"{'candidate':<24} {'version':<14} {'median (us)':>12} {'max |d - coal| (mm)':>20}")
    for name, version, t, d in rows:
        if d is None:
            print(f"{name:<24} {version:<14} {'':>12} {'':>20}")
            continue
        err = float(np.max(np.abs(d - ref[: len(d)])))
        print(f"{name:<24} {version:<14} {t * 1e6:>12.1f} {err:>20.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
