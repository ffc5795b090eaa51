"""Triangle-mesh regions (``pip install 'ccmc[mesh]'``): ccmc reads the file
(:mod:`ccmc.envelope.mesh_file`, numpy alone), coal answers the distance queries on its
bounding-volume hierarchy.

A mesh bounds a region: a closed mesh the solid inside it, an open one (an organ's surface) the
side opposite its face normals. Each step a part is kept from the surface by one row per
nearby face (the faces around the nearest one, nearest first): the plane through the face's
point nearest the part, facing the part, is a separating plane of the part and that face (a
triangle is convex). The check after the solve asks coal for the exact distance from the
part's actual pose to the whole mesh, and which side it is on (the angle-weighted
pseudo-normal of the nearest feature: face, edge or vertex).

Reading a task's mesh only reads and checks the file (what ``ccmc validate`` does: no coal
import, a few ms for the shipped meshes). What the queries need, coal's hierarchy and each
face's neighbourhood and pseudo-normals, is built by :meth:`MeshRegion.prepare`, which
:func:`ccmc.compiler.compile_task` calls for every term before the first step (a controller's
first step does not build it).

File checks, each a located error that says how to fix it: the path must stay inside the task
file's folder, be a regular file of at most :data:`MAX_MESH_BYTES`, be readable as its format
(:class:`~ccmc.envelope.mesh_file.MeshFileError`: what and where in the file); the mesh must
have triangles (at most :data:`MAX_MESH_FACES`, checked against the counts a file declares
before they are read), finite vertices within :data:`~ccmc.limits.MAX_VALUE` mm of the origin,
no edge shared by more than two faces (non-manifold), be closed for a keep-in, and be at least
:data:`MIN_MESH_EXTENT` mm across (a mesh in meters read as mm is 1000 times too small: give
``units: m``).
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ccmc.envelope.mesh_file import MeshFileError, merge_vertices, read_mesh
from ccmc.envelope.regions import INF, Plane, Region, Vec
from ccmc.errors import CompileError
from ccmc.jit import njit
from ccmc.limits import MAX_VALUE
from ccmc.spec.files import UnreadableFileError, read_bounded, resolve_path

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
        self.name = name
        self.V = np.ascontiguousarray(vertices, dtype=float)
        self.F = np.ascontiguousarray(faces, dtype=np.int64)
        self.closed = closed
        self._model: Any = None  # coal's hierarchy: None until prepare()
        self._last: tuple[Vec, float, np.ndarray, int] | None = None  # the last point query

    @property
    def prepared(self) -> bool:
        """Whether what the queries need is built (:meth:`prepare`)."""
        return self._model is not None

    def prepare(self) -> None:
        """Build, once, what the queries need: the face normals, the pseudo-normals, each
        face's ring and coal's bounding-volume hierarchy (milliseconds to a second, with the
        mesh's size). ``compile_task`` calls it; a query before it builds it then."""
        if self._model is not None:
            return
        try:
            import coal
        except ImportError as exc:
            raise CompileError(f"mesh regions need coal: pip install 'ccmc[mesh]' ({exc})") from None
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
        self._identity = coal.Transform3s()
        self._point = coal.Sphere(0.0)
        self._request = coal.DistanceRequest()
        self._result = coal.DistanceResult()
        self._coal = coal
        self._eye = np.eye(3)
        self._model = model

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
        self._ring_arrays = [np.array(r, dtype=np.int64) for r in self.ring]
        most = max((len(r) for r in self.ring), default=1)
        self._near = np.zeros((most, 3))
        self._dist = np.zeros(most)

    # -- queries ---------------------------------------------------------------------------
    def nearest(self, x: Vec) -> tuple[float, np.ndarray, int]:
        """(distance, nearest point of the surface, its face) for the point ``x``."""
        key = (float(x[0]), float(x[1]), float(x[2]))
        last = self._last
        if last is not None and last[0] == key:  # a step asks twice at one point: rows, clearance
            return last[1], last[2].copy(), last[3]
        if self._model is None:
            self.prepare()
        coal = self._coal
        res = self._result
        res.clear()
        T = coal.Transform3s(self._eye, np.array(key))
        d = float(coal.distance(self._model, self._identity, self._point, T, self._request, res))
        c = np.array(res.getNearestPoint1())
        face = int(res.b1)
        self._last = (key, d, c.copy(), face)
        return d, c, face

    def nearest_to_segment(self, a: Vec, b: Vec) -> tuple[float, np.ndarray, np.ndarray, int]:
        """(distance, nearest point of the surface, nearest point of the segment, its face)."""
        if self._model is None:
            self.prepare()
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
        # which feature is nearest: a vertex, an edge or the face's inside
        w = _barycentric(self.V[tri], c)
        zero = [abs(t) <= 1e-9 for t in w]
        count = zero[0] + zero[1] + zero[2]
        if count == 2:
            normal = self.vertex_normal[tri[zero.index(False)]]
        elif count == 1:
            i = zero.index(True)
            a, b = int(tri[(i + 1) % 3]), int(tri[(i + 2) % 3])
            normal = self.edge_normal[(a, b) if a < b else (b, a)]
        else:
            normal = self.N[face]
        g = (float(x[0]) - float(c[0])) * float(normal[0]) + (float(x[1]) - float(c[1])) * float(normal[1])
        g += (float(x[2]) - float(c[2])) * float(normal[2])
        return 1.0 if g >= 0.0 else -1.0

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
        ring = self._ring_arrays[face]
        nearest, dist = self._near[: len(ring)], self._dist[: len(ring)]
        closest_on_faces(self.V, self.F, ring, anchor, nearest, dist)
        # nearest first; faces at the same distance (to 1e-6 mm: a shared edge or vertex) in the
        # order of their index, so that the rows do not depend on the last bits of the pose
        order = np.lexsort((ring, np.round(dist, 6)))[:faces]
        planes: list[Plane] = []
        ax, ay, az = float(anchor[0]), float(anchor[1]), float(anchor[2])
        for j in order.tolist():
            c = nearest[j]
            cx, cy, cz = float(c[0]), float(c[1]), float(c[2])
            gx, gy, gz = ax - cx, ay - cy, az - cz
            d = float(dist[j])
            nf = self.N[ring[j]]
            fx, fy, fz = allowed * float(nf[0]), allowed * float(nf[1]), allowed * float(nf[2])
            # on the wrong side of this face, or on it: its normal toward the allowed side
            if d > 1e-12 and gx * fx + gy * fy + gz * fz >= 0.0:
                planes.append(((gx / d, gy / d, gz / d), (cx, cy, cz), INF))
            else:
                planes.append(((fx, fy, fz), (cx, cy, cz), INF))
        while len(planes) < faces:  # fewer faces around: repeat the nearest (the same row twice)
            planes.append(planes[0])
        return [planes for _ in points]


def _v(a: Any) -> Vec:
    return (float(a[0]), float(a[1]), float(a[2]))


def _barycentric(P: np.ndarray, c: np.ndarray) -> list[float]:
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = P.tolist()
    x0, x1, x2 = float(c[0]), float(c[1]), float(c[2])
    v0 = (b0 - a0, b1 - a1, b2 - a2)
    v1 = (c0 - a0, c1 - a1, c2 - a2)
    v2 = (x0 - a0, x1 - a1, x2 - a2)
    d00 = v0[0] * v0[0] + v0[1] * v0[1] + v0[2] * v0[2]
    d01 = v0[0] * v1[0] + v0[1] * v1[1] + v0[2] * v1[2]
    d11 = v1[0] * v1[0] + v1[1] * v1[1] + v1[2] * v1[2]
    d20 = v2[0] * v0[0] + v2[1] * v0[1] + v2[2] * v0[2]
    d21 = v2[0] * v1[0] + v2[1] * v1[1] + v2[2] * v1[2]
    den = d00 * d11 - d01 * d01
    if den == 0.0:
        return [1.0, 0.0, 0.0]
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    return [1.0 - v - w, v, w]


@njit(cache=True)
def closest_on_faces(V: np.ndarray, F: np.ndarray, faces: np.ndarray, x: np.ndarray, out: np.ndarray,
                     dist: np.ndarray) -> None:  # fmt: skip
    """The nearest point of each triangle ``F[faces[k]]`` of ``V`` to the point ``x``, into
    ``out[k]``, and its distance into ``dist[k]``: by the Voronoi region of ``x`` over the
    triangle's vertices, edges and face (a compiled loop with ``ccmc[fast]``)."""
    for k in range(faces.shape[0]):
        f = faces[k]
        a0, a1, a2 = V[F[f, 0], 0], V[F[f, 0], 1], V[F[f, 0], 2]
        b0, b1, b2 = V[F[f, 1], 0], V[F[f, 1], 1], V[F[f, 1], 2]
        c0, c1, c2 = V[F[f, 2], 0], V[F[f, 2], 1], V[F[f, 2], 2]
        ab0, ab1, ab2 = b0 - a0, b1 - a1, b2 - a2
        ac0, ac1, ac2 = c0 - a0, c1 - a1, c2 - a2
        ap0, ap1, ap2 = x[0] - a0, x[1] - a1, x[2] - a2
        d1 = ab0 * ap0 + ab1 * ap1 + ab2 * ap2
        d2 = ac0 * ap0 + ac1 * ap1 + ac2 * ap2
        bp0, bp1, bp2 = x[0] - b0, x[1] - b1, x[2] - b2
        d3 = ab0 * bp0 + ab1 * bp1 + ab2 * bp2
        d4 = ac0 * bp0 + ac1 * bp1 + ac2 * bp2
        cp0, cp1, cp2 = x[0] - c0, x[1] - c1, x[2] - c2
        d5 = ab0 * cp0 + ab1 * cp1 + ab2 * cp2
        d6 = ac0 * cp0 + ac1 * cp1 + ac2 * cp2
        vc = d1 * d4 - d3 * d2
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d1 <= 0.0 and d2 <= 0.0:  # vertex a
            p0, p1, p2 = a0, a1, a2
        elif d3 >= 0.0 and d4 <= d3:  # vertex b
            p0, p1, p2 = b0, b1, b2
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:  # edge ab
            t = d1 / (d1 - d3)
            p0, p1, p2 = a0 + t * ab0, a1 + t * ab1, a2 + t * ab2
        elif d6 >= 0.0 and d5 <= d6:  # vertex c
            p0, p1, p2 = c0, c1, c2
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:  # edge ac
            t = d2 / (d2 - d6)
            p0, p1, p2 = a0 + t * ac0, a1 + t * ac1, a2 + t * ac2
        elif va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:  # edge bc
            t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            p0, p1, p2 = b0 + t * (c0 - b0), b1 + t * (c1 - b1), b2 + t * (c2 - b2)
        else:  # the face's inside
            s = 1.0 / (va + vb + vc)
            v, w = vb * s, vc * s
            p0, p1, p2 = a0 + ab0 * v + ac0 * w, a1 + ab1 * v + ac1 * w, a2 + ab2 * v + ac2 * w
        out[k, 0], out[k, 1], out[k, 2] = p0, p1, p2
        g0, g1, g2 = x[0] - p0, x[1] - p1, x[2] - p2
        dist[k] = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)


def load_mesh_region(res: Resolver, spec: MeshSpec, path: PathKey) -> MeshRegion | None:
    """The mesh region of a task entry, read and checked once per file and units (errors
    located); its queries' structures are built later (:meth:`MeshRegion.prepare`)."""
    where = (*path, "file")
    if not _coal_installed():
        res.error(path, "mesh regions need coal: pip install 'ccmc[mesh]'")
        return None
    folder = res.folder or Path.cwd()
    file = _inside(res, folder, spec.file, where)
    if file is None:
        return None
    key = f"mesh:{file}:{spec.units}"
    if key in res.shared:
        made: MeshRegion | None = res.shared[key]
        return made
    region = _read(res, file, spec, where)
    res.shared[key] = region
    return region


def _coal_installed() -> bool:
    """Whether coal can be imported, without importing it (~45 ms)."""
    try:
        return importlib.util.find_spec("coal") is not None
    except (ImportError, ValueError):  # a broken entry in sys.modules
        return False


def _inside(res: Resolver, folder: Path, name: str, where: PathKey) -> Path | None:
    if "\x00" in name or not name.strip():
        res.error(where, "a mesh file name must not be empty or contain NUL")
        return None
    given = Path(name)
    if given.is_absolute():
        res.error(where, f"give the mesh file relative to the task file's folder, not absolute ({name[:80]})")
        return None
    try:
        base = resolve_path(folder)
        file = resolve_path(base / given)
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


def _read(res: Resolver, file: Path, spec: MeshSpec, where: PathKey) -> MeshRegion | None:
    name = file.name[:80]
    try:
        data = read_bounded(file, MAX_MESH_BYTES)
    except UnreadableFileError as exc:
        res.error(where, f"{name}: {exc.message}")
        return None
    if not data:
        res.error(where, f"{name} is empty: export the mesh again")
        return None
    try:  # as the file has them: its vertices are checked before they are merged
        vertices, faces = read_mesh(data, FORMATS[file.suffix.lower()], MAX_MESH_FACES)
    except MeshFileError as exc:
        if exc.faces is not None:
            count = f"{exc.faces}" if exc.exact else f"more than {MAX_MESH_FACES}"
            res.error(where, f"{name} has {count} triangles; at most {MAX_MESH_FACES} "
                             "(ccmc.envelope.mesh.MAX_MESH_FACES): simplify it")  # fmt: skip
        else:
            res.error(where, f"{name}: {exc.message}")
        return None
    if len(faces) == 0:
        res.error(where, f"{name} has no triangles")
        return None
    if len(faces) > MAX_MESH_FACES:
        res.error(where, f"{name} has {len(faces)} triangles; at most {MAX_MESH_FACES} "
                         "(ccmc.envelope.mesh.MAX_MESH_FACES): simplify it")  # fmt: skip
        return None
    if not np.isfinite(vertices).all():
        res.error(where, f"{name} has vertices that are not finite numbers")
        return None
    scale = UNITS[spec.units]
    if len(vertices) and float(np.abs(vertices).max()) * scale > MAX_VALUE:
        res.error(where, f"{name} has vertices more than {MAX_VALUE:g} mm from the origin (ccmc.limits.MAX_VALUE); "
                         "check its units")  # fmt: skip
        return None
    if faces.min() < 0 or faces.max() >= len(vertices):
        res.error(where, f"{name} has triangles that name vertices it does not have")
        return None
    vertices, faces = merge_vertices(vertices, faces)  # an STL's triangles each have their own
    vertices = vertices * scale
    A, B, C = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    keep = np.linalg.norm(np.cross(B - A, C - A), axis=1) > 1e-12
    faces = faces[keep]
    if len(faces) == 0:
        res.error(where, f"{name}: every triangle has zero area")
        return None
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.ravel()] = True
    extent = float(np.ptp(vertices[used], axis=0).max())
    if extent < MIN_MESH_EXTENT:
        res.error(where, f"{name} is {extent:.3g} mm across; if the file is in meters or "
                         "centimeters, say so: units: m (or cm)")  # fmt: skip
        return None
    # each edge once, as one number: lower vertex * count + higher
    ends = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(ends[:, 0] * len(vertices) + ends[:, 1], return_counts=True)
    if (counts > 2).any():
        res.error(where, f"{name} is not manifold: {int((counts > 2).sum())} edges are shared by "
                         "more than two triangles; repair the mesh (e.g. in MeshLab or Blender)")  # fmt: skip
        return None
    closed = bool((counts == 2).all())
    return MeshRegion(vertices, faces, closed, file.name)
