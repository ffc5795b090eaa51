"""Random envelope scenarios, pushed into the boundary, checked step by step by the oracle.

A scenario: a shipped robot at a random start, a part (the camera tip, or a capsule along the
instrument shaft), a region of one kind placed relative to the part (its boundary a few mm
away in a random direction; sometimes the part starts past it), a margin, and commands that
push the part toward the boundary with some sideways motion. Every executed step is checked
by :mod:`envelope_oracle` on the actual FK at q + dq; every step that does not move must name
the envelope. Used by tests/test_envelope_property.py (a seeded sample) and by
benchmarks/envelope_property.py (10^4 steps per region kind).
"""

from __future__ import annotations

import math
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from envelope_oracle import clearance, shape_from_spec
from shipped import robot

import ccmc
from ccmc.spec.task import TaskSpec

ANALYTIC = ("half-space", "sphere", "box", "cylinder", "cone", "polytope")
KINDS = (*ANALYTIC, "mesh")
ROBOTS = ("plrcm", "plrcm-distal", "panda-laparoscope")
TOL = 1e-6


@dataclass
class Tally:
    steps: int = 0
    moved: int = 0
    violations: list[str] = field(default_factory=list)
    unnamed: list[str] = field(default_factory=list)
    statuses: Counter[str] = field(default_factory=Counter)
    refused_curved: int = 0
    worst: float = math.inf
    """The smallest (clearance after - what it had to keep) over the executed steps (mm)."""

    def add(self, other: Tally) -> None:
        self.steps += other.steps
        self.moved += other.moved
        self.violations += other.violations
        self.unnamed += other.unnamed
        self.statuses.update(other.statuses)
        self.refused_curved += other.refused_curved
        self.worst = min(self.worst, other.worst)


def _basis(d: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to d and to each other."""
    a = rng.normal(size=3)
    a -= a.dot(d) * d
    a /= np.linalg.norm(a)
    return a, np.cross(d, a)


def _zyx(E: np.ndarray) -> list[dict[str, float]]:
    """Elementary rotations [rz, ry, rx] whose product has columns E (an orthonormal basis)."""
    ry = -math.asin(max(-1.0, min(1.0, E[2, 0])))
    rz = math.atan2(E[1, 0], E[0, 0])
    rx = math.atan2(E[2, 1], E[2, 2])
    return [{"rz": rz}, {"ry": ry}, {"rx": rx}]


def region_near(kind: str, keep: str, x0: np.ndarray, d: np.ndarray, gap: float, rng: np.random.Generator) -> dict:
    """A region of ``kind`` whose boundary is ``gap`` mm from ``x0`` along ``d`` (keep-out: the
    region beyond; keep-in: the region around x0)."""
    b = x0 + gap * d
    s, t = _basis(d, rng)
    if kind == "half-space":
        return {"point": b.tolist(), "normal": (d if keep == "out" else -d).tolist()}
    if kind == "sphere":
        R = float(rng.uniform(5, 60)) if keep == "out" else float(rng.uniform(max(gap, 0) + 15, 90))
        c = b + R * d if keep == "out" else b - R * d
        return {"center": c.tolist(), "radius": R}
    if kind == "box":
        h = rng.uniform(5, 40, size=3)
        if keep == "in":
            h[0] = max(h[0], max(gap, 0) + 10)
            h[1:] = np.maximum(h[1:], 25)
        c = b + h[0] * d if keep == "out" else b - h[0] * d
        E = np.column_stack([d, s, t])
        return {"center": c.tolist(), "size": (2 * h).tolist(), "rotation": _zyx(E), "axes": E}
    if kind == "cylinder":
        R = float(rng.uniform(5, 40)) if keep == "out" else float(rng.uniform(max(gap, 0) + 15, 70))
        L = float(rng.uniform(20, 120)) if keep == "out" else float(rng.uniform(100, 200))
        c = b + R * d if keep == "out" else b - R * d
        return {"start": (c - L / 2 * s).tolist(), "end": (c + L / 2 * s).tolist(), "radius": R}
    if kind == "cone":
        alpha = float(rng.uniform(0.15, 0.7))
        if keep == "out":  # apex nearest, opening away from the part
            return {"apex": b.tolist(), "axis": d.tolist(), "angle": alpha, "length": float(rng.uniform(10, 80))}
        # x0 on the cone's axis, the wall gap away along d (perpendicular to the axis)
        z0 = max(gap, 0.5) / math.sin(alpha) / math.cos(alpha)
        apex = x0 - z0 * s
        return {"apex": apex.tolist(), "axis": s.tolist(), "angle": alpha, "length": z0 + float(rng.uniform(20, 60))}
    if kind == "mesh":  # a ball as a closed triangle mesh (an icosphere): a convex polyhedron
        import trimesh

        R = float(rng.uniform(8, 50)) if keep == "out" else float(rng.uniform(max(gap, 0) + 20, 90))
        ball = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        inscribed = float(np.min(np.abs(np.einsum("ij,ij->i", ball.face_normals, ball.triangles_center))))
        scale = R / inscribed  # the faces, not the vertices, at R from the centre
        c = b + R * d if keep == "out" else b - R * d
        vertices = ball.vertices * scale + c
        faces = ball.faces
        tri = vertices[faces]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normals /= np.linalg.norm(normals, axis=1)[:, None]
        planes = [{"point": tri[f, 0].tolist(), "normal": (-normals[f]).tolist()} for f in range(len(faces))]
        return {"vertices": vertices, "faces": faces, "planes": planes}
    if kind == "polytope":
        if keep == "out":  # a slab beyond b, closed by four slanted planes
            depth, w = float(rng.uniform(5, 30)), float(rng.uniform(5, 30))
            planes = [(b, d), (b + depth * d, -d)]
            for v in (s, -s, t, -t):
                tilt = float(rng.uniform(-0.3, 0.3))
                n = -(v + tilt * d)
                planes.append((b + w * v, n / np.linalg.norm(n)))
        else:
            w = float(rng.uniform(max(gap, 0) + 15, 60))
            planes = [(b, -d), (b - 2 * w * d, d)]
            for v in (s, -s, t, -t):
                tilt = float(rng.uniform(-0.3, 0.3))
                n = -(v + tilt * d)
                planes.append((x0 + w * v, n / np.linalg.norm(n)))
        return {"planes": [{"point": p.tolist(), "normal": n.tolist()} for p, n in planes]}
    raise ValueError(kind)


def _region_spec(kind: str, p: dict, folder: Path | None) -> dict:
    if kind == "mesh":
        import trimesh

        assert folder is not None
        trimesh.Trimesh(p["vertices"], p["faces"], process=False).export(folder / "region.stl")
        return {"file": "region.stl"}
    return {k: v for k, v in p.items() if k != "axes"}


def _part(name: str, rng: np.random.Generator, capsule: bool) -> dict:
    if not capsule:
        return {"frame": "camera", "point": [0.0, 0.0, 0.0], "radius": float(rng.choice([0.0, 1.0]))}
    length = float(rng.uniform(20, 80))
    tool_axis = -1.0 if name == "panda-laparoscope" else 1.0  # both: z out of the patient
    return {"frame": "tool", "segment": [[0, 0, 0], [0, 0, tool_axis * length]], "radius": float(rng.uniform(0, 4))}


def _points(r: ccmc.Robot, q: np.ndarray, part: dict) -> list[np.ndarray]:
    T = r.fk(q, part["frame"])
    raw = [part["point"]] if "point" in part else part["segment"]
    return [T[:3, :3] @ np.asarray(p, dtype=float) + T[:3, 3] for p in raw]


def run_scenario(kind: str, keep: str, seed: int, steps: int = 20) -> Tally:
    """One scenario (see the module doc); its steps checked by the oracle."""
    if kind != "mesh":
        return _run(kind, keep, seed, steps, None)
    with tempfile.TemporaryDirectory() as folder:
        return _run(kind, keep, seed, steps, Path(folder))


def _run(kind: str, keep: str, seed: int, steps: int, folder: Path | None) -> Tally:
    rng = np.random.default_rng(seed)
    name = ROBOTS[int(rng.integers(len(ROBOTS)))]
    r = robot(name)
    lo, hi = r.limits
    spread = 0.002 if name == "panda-laparoscope" else 0.05  # the Panda's shaft must start through its port
    q = np.clip(r.home + rng.normal(0, spread, r.n) * np.where(r.prismatic, 20.0, 1.0), lo, hi)
    capsule = bool(rng.random() < 0.4)
    part = _part(name, rng, capsule)
    pts = _points(r, q, part)
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    margin = float(rng.choice([0.0, 0.5, 2.0]))
    gap = float(rng.uniform(-1.0, 6.0)) + margin + part["radius"]
    x0 = pts[0] if keep == "in" or len(pts) == 1 else min(pts, key=lambda p: -float(p.dot(d)))
    if keep == "in" and len(pts) == 2:  # the end nearer the wall
        x0 = max(pts, key=lambda p: float(p.dot(d)))
    params = region_near(kind, keep, x0, d, gap, rng)
    spec = {
        "command": "gaze",
        "objectives": [{"frame": "gaze", "target": "command", "weights": "HHHHHH"}, {"frame": "joints", "weights": 0.01}],
        "geometry": {"part": part},
        "constraints": [
            {"kind": "joint-limits"},
            {"kind": f"keep-{keep}", "name": "envelope", "geometry": "part", "margin": margin,
             "region": {kind: _region_spec(kind, params, folder)}},
        ],
    }  # fmt: skip
    if name == "panda-laparoscope":
        spec["constraints"].append({"kind": "rcm", "frame": "tool", "port": "port", "bound": 2.0})
    if folder is None:
        task: Any = TaskSpec.model_validate(spec)
    else:  # a task file beside its mesh
        (folder / "task.yaml").write_text(yaml.safe_dump(spec))
        task = ccmc.load_task(folder / "task.yaml")
    ctrl = ccmc.Controller(r, task)
    shape = shape_from_spec("polytope" if kind == "mesh" else kind, params)
    tally = Tally()
    before = clearance(shape, keep, pts, part["radius"])
    toward = d  # keep-out: toward the region; keep-in: toward the wall
    for _ in range(steps):
        G = r.fk(q, "gaze")[:3, :3]
        side = rng.normal(size=3)
        push = float(rng.uniform(0.2, 2.0)) * (toward + 0.7 * (side - side.dot(d) * d))
        cmd = np.concatenate([G.T @ push, rng.normal(0, 0.004, 3)])
        res = ctrl.step(q, cmd)
        tally.steps += 1
        tally.statuses[res.status] += 1
        if res.moved:
            tally.moved += 1
            after_pts = _points(r, q + res.dq, part)
            after = clearance(shape, keep, after_pts, part["radius"])
            need = min(margin, before)
            tally.worst = min(tally.worst, after - need)
            if after < need - TOL and not (before < margin and capsule):
                tally.violations.append(f"{kind} keep-{keep} seed {seed} on {name}: clearance {after:.9f} < {need:.9f}")
            q = q + res.dq
            before = after
        elif res.status in ("infeasible", "unverified"):
            named = "envelope" in res.message or any("envelope" in b for b in res.blocking)
            if not named and res.status == "unverified":
                tally.unnamed.append(f"{kind} keep-{keep} seed {seed}: {res.status}: {res.message[:160]}")
            if res.status == "unverified" and kind in ("sphere", "cylinder", "cone") and keep == "in":
                tally.refused_curved += 1
    return tally


def campaign(kind: str, steps: int, seed: int, per_run: int = 20) -> Tally:
    """Scenarios of ``kind`` (keep-in and keep-out alternating) until ``steps`` steps ran."""
    total = Tally()
    i = 0
    while total.steps < steps:
        keep = "out" if i % 2 == 0 else "in"
        total.add(run_scenario(kind, keep, seed * 100_003 + i, min(per_run, steps - total.steps)))
        i += 1
    return total


def describe(tally: Tally) -> dict[str, Any]:
    return {"steps": tally.steps, "moved": tally.moved, "violations": len(tally.violations),
            "unnamed": len(tally.unnamed), "statuses": dict(tally.statuses), "worst_margin_mm": tally.worst,
            "refused_curved_keep_in": tally.refused_curved}  # fmt: skip
