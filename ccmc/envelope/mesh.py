"""Triangle-mesh regions (``pip install 'ccmc[mesh]'``): trimesh reads the file, coal answers
the distance queries on its bounding-volume hierarchy.

A mesh bounds a region: a closed mesh the solid inside it, an open one (an organ's surface) the
side opposite its face normals. Each step a part is kept from the surface by one row per
nearby face (the faces around the nearest one, nearest first): the plane through the face's
point nearest the part, facing the part, is a separating plane of the part and that face (a
triangle is convex). The check after the solve asks coal for the exact distance from the
part's actual pose to the whole mesh, and which side it is on (the angle-weighted
pseudo-normal of the nearest feature: face, edge or vertex).

File checks, each a located error that says how to fix it: the path must stay inside the task
file's folder, be a regular file of at most :data:`MAX_MESH_BYTES`; the mesh must have
triangles (at most :data:`MAX_MESH_FACES`), finite vertices, no edge shared by more than two
faces (non-manifold), be closed for a keep-in, and be at least :data:`MIN_MESH_EXTENT` mm
across (a mesh in meters read as mm is 1000 times too small: give ``units: m``).
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ccmc.envelope.regions import INF, Plane, Region, Vec
from ccmc.spec.files import UnreadableFileError, read_bounded

if TYPE_CHECKING:
    from ccmc.resolve import PathKey, Resolver
    from ccmc.spec.envelope import MeshSpec

MAX_MESH_BYTES = 256 * 1024 * 1024
"""The largest mesh file read (bytes)."""
MAX_MESH_FACES = 2_000_000
"""The most triangles a mesh region may have."""
MIN_MESH_EXTENT = 1.0
"""A mesh smaller than this across (mm) is refused as probably in other units."""
UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
FORMATS = {".stl": "stl", ".obj": "obj", ".ply": "ply"}


class MeshRegion(Region):
    """The region a triangle mesh bounds (see the module doc); coordinates in mm."""

    shape = "mesh"
    convex = False
    inner_count = 0

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, closed: bool, name: str = "mesh") -> None:
        import coal

        self.name = name
        self.V = np.ascontiguousarray(vertices, dtype=float)
        self.F = np.ascontiguousarray(faces, dtype=np.int64)
        self.closed = closed
        A, B, C = self.V[self.F[:, 0]], self.V[self.F[:, 1]], self.V[self.F[:, 2]]
        normals = np.cross(B - A, C - A)
        self.N = normals / np.linalg.norm(normals, axis=1)[:, None]
        self._pseudo_normals(A, B, C)
        self._rings()
        model = coal.BVHModelOBBRSS()
        model.beginModel(len(self.F), len(self.V))
        model.addVertices(self.V)
        model.addTriangles(self.F)
        model.endModel()
        self._model = model
        self._identity = coal.Transform3s()
        self._point = coal.Sphere(0.0)
        self._request = coal.DistanceRequest()
        self._result = coal.DistanceResult()
        self._coal = coal

    def _pseudo_normals(self, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> None:
        """Angle-weighted vertex normals and edge normals: the side of the nearest feature."""
        V, F, N = self.V, self.F, self.N
        vertex = np.zeros_like(V)
        for k, (P, Q, R) in enumerate(((A, B, C), (B, C, A), (C, A, B))):
            u, w = Q - P, R - P
            cos = np.einsum("ij,ij->i", u, w) / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1))
            angle = np.arccos(np.clip(cos, -1.0, 1.0))
            np.add.at(vertex, F[:, k], N * angle[:, None])
        self.vertex_normal = vertex / np.maximum(np.linalg.norm(vertex, axis=1), 1e-300)[:, None]
        edges: dict[tuple[int, int], np.ndarray] = {}
        for f, (a, b, c) in enumerate(F.tolist()):
            for e in ((a, b), (b, c), (c, a)):
                key = (min(e), max(e))
                edges[key] = edges.get(key, 0.0) + N[f]
        self.edge_normal = {k: v / max(float(np.linalg.norm(v)), 1e-300) for k, v in edges.items()}

    def _rings(self) -> None:
        """Per face, the faces that share a vertex with it (its neighbourhood on the surface)."""
        F = self.F
        by_vertex: list[list[int]] = [[] for _ in range(len(self.V))]
        for f, tri in enumerate(F.tolist()):
            for v in tri:
                by_vertex[v].append(f)
        self.ring = [sorted({g for v in tri for g in by_vertex[v]}) for tri in F.tolist()]

    # -- queries ---------------------------------------------------------------------------
    def nearest(self, x: Vec) -> tuple[float, np.ndarray, int]:
        """(distance, nearest point of the surface, its face) for the point ``x``."""
        coal = self._coal
        res = self._result
        res.clear()
        T = coal.Transform3s(np.eye(3), np.asarray(x, dtype=float))
        d = coal.distance(self._model, self._identity, self._point, T, self._request, res)
        return float(d), np.array(res.getNearestPoint1()), int(res.b1)

    def nearest_to_segment(self, a: Vec, b: Vec) -> tuple[float, np.ndarray, np.ndarray, int]:
        """(distance, nearest point of the surface, nearest point of the segment, its face)."""
        coal = self._coal
        pa, pb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        axis = pb - pa
        length = float(np.linalg.norm(axis))
        z = axis / length
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x_axis = np.cross(helper, z)
        x_axis /= np.linalg.norm(x_axis)
        R = np.column_stack([x_axis, np.cross(z, x_axis), z])
        res = self._result
        res.clear()
        capsule = coal.Capsule(0.0, length)
        T = coal.Transform3s(R, (pa + pb) / 2)
        d = coal.distance(self._model, self._identity, capsule, T, self._request, res)
        return float(d), np.array(res.getNearestPoint1()), np.array(res.getNearestPoint2()), int(res.b1)

    def _side(self, x: np.ndarray, c: np.ndarray, face: int) -> float:
        """+1 when ``x`` is on the normal side of the surface at its nearest point ``c``, else -1."""
        tri = self.F[face]
        P = self.V[tri]
        # which feature is nearest: a vertex, an edge or the face's inside
        w = _barycentric(P, c)
        zero = [abs(t) <= 1e-9 for t in w]
        if sum(zero) == 2:
            normal = self.vertex_normal[tri[zero.index(False)]]
        elif sum(zero) == 1:
            i = zero.index(True)
            e = (int(tri[(i + 1) % 3]), int(tri[(i + 2) % 3]))
            normal = self.edge_normal[(min(e), max(e))]
        else:
            normal = self.N[face]
        return 1.0 if float(normal.dot(x - c)) >= 0.0 else -1.0

    def signed_distance(self, x: Vec) -> float:
        """Distance to the surface, positive outside the region (on the normals' side)."""
        d, c, face = self.nearest(x)
        if d <= 0.0:
            return 0.0
        return d * self._side(np.asarray(x, dtype=float), c, face)

    def clearance(self, points: list[Vec], keep: str, radius: float) -> list[float]:
        """Per point of a part, its clearance from the surface on the allowed side (mm; a segment:
        the segment's, for both ends; one that crosses the surface: at most minus the radius)."""
        side = 1.0 if keep == "out" else -1.0
        if len(points) == 1:
            return [side * self.signed_distance(points[0]) - radius]
        a, b = points
        d, c, s, face = self.nearest_to_segment(a, b)
        if d > 0.0:
            value = side * d * self._side(s, c, face) - radius
        else:
            value = min(side * self.signed_distance(a), side * self.signed_distance(b), 0.0) - radius
        return [value, value]

    def closest(self, x: Vec) -> tuple[Vec, Vec]:
        d, c, face = self.nearest(x)
        n = (np.asarray(x) - c) / d if d > 0 else self.N[face]
        return _v(c), _v(n)

    def inner_planes(self, x: Vec) -> list[Plane]:
        raise NotImplementedError("a mesh region gives its rows with planes_for")

    def planes_for(self, points: list[Vec], keep: str, faces: int, radius: float) -> list[list[Plane]]:
        """Per point of a part, ``faces`` planes (normal into the allowed side, a point, inf):
        the separating plane of the part and each face around the nearest one, nearest first;
        a face the part is on the wrong side of gives its own normal (no deeper)."""
        allowed = 1.0 if keep == "out" else -1.0  # the side of the normals the part belongs on
        if len(points) == 2:
            _, _, s, face = self.nearest_to_segment(points[0], points[1])
            anchor = s
        else:
            _, _, face = self.nearest(points[0])
            anchor = np.asarray(points[0], dtype=float)
        ring = self.ring[face]
        P = self.V[self.F[ring]]
        nearest = _closest_on_triangles(P, anchor)
        # nearest first; faces at the same distance (to 1e-6 mm: a shared edge or vertex) in the
        # order of their index, so that the rows do not depend on the last bits of the pose
        dist = np.round(np.linalg.norm(nearest - anchor, axis=1), 6)
        order = np.lexsort((ring, dist))[:faces]
        planes: list[Plane] = []
        for j in order.tolist():
            c, f = nearest[j], ring[j]
            gap = anchor - c
            d = float(np.linalg.norm(gap))
            facing = allowed * self.N[f]
            # on the wrong side of this face, or on it: its normal toward the allowed side
            n = gap / d if d > 1e-12 and float(gap.dot(facing)) >= 0.0 else facing
            planes.append((_v(n), _v(c), INF))
        while len(planes) < faces:  # fewer faces around: repeat the nearest (the same row twice)
            planes.append(planes[0])
        return [planes for _ in points]


def _v(a: Any) -> Vec:
    return (float(a[0]), float(a[1]), float(a[2]))


def _barycentric(P: np.ndarray, c: np.ndarray) -> list[float]:
    a, b, cc = P
    v0, v1, v2 = b - a, cc - a, c - a
    d00, d01, d11 = v0.dot(v0), v0.dot(v1), v1.dot(v1)
    d20, d21 = v2.dot(v0), v2.dot(v1)
    den = d00 * d11 - d01 * d01
    if den == 0.0:
        return [1.0, 0.0, 0.0]
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    return [1.0 - v - w, v, w]


def _closest_on_triangles(P: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The nearest point of each triangle ``P`` (k, 3, 3) to the point ``x``: its projection
    on the plane when inside, else the nearest point of the nearest edge."""
    a, b, c = P[:, 0], P[:, 1], P[:, 2]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1)[:, None]
    proj = x - np.einsum("ij,ij->i", x - a, n)[:, None] * n
    inside = np.ones(len(P), dtype=bool)
    for p, q in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(q - p, proj - p), n) >= 0.0
    best = np.where(inside[:, None], proj, np.nan)
    best_d = np.where(inside, np.linalg.norm(best - x, axis=1), np.inf)
    for p, q in ((a, b), (b, c), (c, a)):
        e = q - p
        t = np.clip(np.einsum("ij,ij->i", x - p, e) / np.einsum("ij,ij->i", e, e), 0.0, 1.0)
        on = p + t[:, None] * e
        d = np.linalg.norm(on - x, axis=1)
        closer = d < best_d
        best = np.where(closer[:, None], on, best)
        best_d = np.where(closer, d, best_d)
    return best


def load_mesh_region(res: Resolver, spec: MeshSpec, path: PathKey) -> MeshRegion | None:
    """The mesh region of a task entry, loaded once per file and units (errors located)."""
    where = (*path, "file")
    try:
        import coal  # noqa: F401
        import trimesh
    except ImportError:
        res.error(path, "mesh regions need trimesh and coal: pip install 'ccmc[mesh]'")
        return None
    folder = res.folder or Path.cwd()
    file = _inside(res, folder, spec.file, where)
    if file is None:
        return None
    key = f"mesh:{file}:{spec.units}"
    if key in res.shared:
        made: MeshRegion | None = res.shared[key]
        return made
    region = _read(res, trimesh, file, spec, where)
    res.shared[key] = region
    return region


def _inside(res: Resolver, folder: Path, name: str, where: PathKey) -> Path | None:
    if "\x00" in name or not name.strip():
        res.error(where, "a mesh file name must not be empty or contain NUL")
        return None
    given = Path(name)
    if given.is_absolute():
        res.error(where, f"give the mesh file relative to the task file's folder, not absolute ({name[:80]})")
        return None
    try:
        base = folder.resolve()
        file = (base / given).resolve()
    except (OSError, RuntimeError, ValueError) as exc:
        res.error(where, f"cannot use this mesh path: {type(exc).__name__}")
        return None
    if not file.is_relative_to(base):
        res.error(where, f"the mesh file must be inside the task file's folder {base}; '{name[:80]}' leads out of it")
        return None
    if file.suffix.lower() not in FORMATS:
        res.error(where, f"a mesh file is .stl, .obj or .ply, got '{file.suffix[:20] or file.name[:40]}'")
        return None
    return file


def _read(res: Resolver, trimesh: Any, file: Path, spec: MeshSpec, where: PathKey) -> MeshRegion | None:
    try:
        data = read_bounded(file, MAX_MESH_BYTES)
    except UnreadableFileError as exc:
        res.error(where, f"{file.name[:80]}: {exc.message}")
        return None
    if not data:
        res.error(where, f"{file.name[:80]} is empty: export the mesh again")
        return None
    try:
        mesh = trimesh.load(io.BytesIO(data), file_type=FORMATS[file.suffix.lower()], force="mesh", process=True)
    except Exception as exc:  # the readers raise many kinds of errors on a broken file
        res.error(where, f"{file.name[:80]}: not a readable {file.suffix[1:].upper()} mesh ({type(exc).__name__})")
        return None
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    vertices = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=float).reshape(-1, 3)
    if len(faces) == 0:
        res.error(where, f"{file.name[:80]} has no triangles")
        return None
    if len(faces) > MAX_MESH_FACES:
        res.error(where, f"{file.name[:80]} has {len(faces)} triangles; at most {MAX_MESH_FACES} "
                         "(ccmc.envelope.mesh.MAX_MESH_FACES): simplify it")  # fmt: skip
        return None
    if not np.isfinite(vertices).all():
        res.error(where, f"{file.name[:80]} has vertices that are not finite numbers")
        return None
    vertices = vertices * UNITS[spec.units]
    A, B, C = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    keep = np.linalg.norm(np.cross(B - A, C - A), axis=1) > 1e-12
    faces = faces[keep]
    if len(faces) == 0:
        res.error(where, f"{file.name[:80]}: every triangle has zero area")
        return None
    extent = float(np.ptp(vertices[np.unique(faces)], axis=0).max())
    if extent < MIN_MESH_EXTENT:
        res.error(where, f"{file.name[:80]} is {extent:.3g} mm across; if the file is in meters or "
                         "centimeters, say so: units: m (or cm)")  # fmt: skip
        return None
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    if (counts > 2).any():
        res.error(where, f"{file.name[:80]} is not manifold: {int((counts > 2).sum())} edges are shared by "
                         "more than two triangles; repair the mesh (e.g. in MeshLab or Blender)")  # fmt: skip
        return None
    closed = bool((counts == 2).all())
    if not math.isfinite(extent):
        return None
    return MeshRegion(vertices, faces, closed, file.name)
