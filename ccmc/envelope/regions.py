"""Regions of space, in their own coordinates: exact signed distances and supporting planes.

Each region answers, for a point ``x`` (3 floats, mm):

* :meth:`Region.signed_distance`: the Euclidean distance to the region's boundary, positive
  outside and negative inside (for a polytope outside its faces: the largest distance past one
  face plane, a lower bound that keeps the polytope's corners; see docs/envelopes.md);
* :meth:`Region.closest`: a point ``c`` of the boundary and a unit normal ``n`` out of the region
  there such that the region lies in ``n . (y - c) <= 0``: a plane that separates the region from
  ``x`` (outside) or the nearest face (inside);
* :meth:`Region.inner_planes`: the planes whose inner sides bound the region near ``x`` (all of
  a polytope's faces; the tangent plane of a curved wall, with its radius of curvature), each
  ``(n_in, c, rho)`` with the region in ``n_in . (y - c) >= 0`` where flat (rho = inf).

A segment (an instrument shaft) is kept out of a convex region by one separating plane: the one
at the segment's point of smallest signed distance (:func:`separating_plane`); kept in by every
inner plane at each end (convexity: a segment whose ends are inside is inside).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

Vec = tuple[float, float, float]
INF = math.inf


def _dot(a: Vec, b: Vec) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _add(a: Vec, b: Vec, s: float = 1.0) -> Vec:
    return (a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2])


def _scale(a: Vec, s: float) -> Vec:
    return (a[0] * s, a[1] * s, a[2] * s)


def _norm(a: Vec) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def _unit(a: Vec) -> Vec:
    n = _norm(a)
    return (a[0] / n, a[1] / n, a[2] / n)


def _perpendicular(u: Vec) -> Vec:
    """A unit vector perpendicular to the unit vector ``u``."""
    other = (1.0, 0.0, 0.0) if abs(u[0]) < 0.9 else (0.0, 1.0, 0.0)
    w = _sub(other, _scale(u, _dot(other, u)))
    return _unit(w)


Plane = tuple[Vec, Vec, float]
"""(unit normal into the allowed side, a point of the plane, radius of curvature of the wall)."""

RING = 8
"""A round wall's inscribed polygon (cylinder) or pyramid (cone) has this many sides; with a
vertex where the point is nearest the wall, its sides but the two next to that vertex are rows
(the tangent plane is the row there): exact on every side, so that a narrow region is not left
across its axis in one step."""


def _ring(u: Vec, w: Vec) -> list[tuple[Vec, Vec]]:
    """Per side of the ring polygon not next to the direction ``w`` (perpendicular to the unit
    axis ``u``): the unit directions of its two vertices, in the plane of ``w`` and ``u x w``."""
    v = (u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0])
    corners = []
    for j in range(RING):
        a = 2.0 * math.pi * j / RING
        corners.append(_add(_scale(w, math.cos(a)), v, math.sin(a)))
    return [(corners[j], corners[j + 1]) for j in range(1, RING - 1)]


class Region(ABC):
    """A closed region of space (see the module doc)."""

    shape: str
    inner_count: int
    """Planes :meth:`inner_planes` returns (a keep-in's rows per point)."""
    curved = False
    """True when a keep-in's tangent planes are not conservative (a curved wall)."""
    convex = True

    def prepare(self) -> None:
        """Build what the queries need, before the first step (a mesh: its hierarchy)."""
        return None  # a region given by numbers needs nothing

    @abstractmethod
    def signed_distance(self, x: Vec) -> float: ...

    @abstractmethod
    def closest(self, x: Vec) -> tuple[Vec, Vec]: ...

    @abstractmethod
    def inner_planes(self, x: Vec) -> list[Plane]: ...

    def segment_minimum(self, a: Vec, b: Vec) -> float:
        """The parameter t in [0, 1] of the point of ``a + t (b - a)`` with the smallest signed
        distance (the signed distance of a convex region is convex: golden-section search)."""
        d = _sub(b, a)
        lo, hi = 0.0, 1.0
        g = 0.6180339887498949
        x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
        f1, f2 = self.signed_distance(_add(a, d, x1)), self.signed_distance(_add(a, d, x2))
        for _ in range(30):  # 0.618^30 = 5e-7 of the segment: the plane is valid whatever t is
            if f1 <= f2:
                hi, x2, f2 = x2, x1, f1
                x1 = hi - g * (hi - lo)
                f1 = self.signed_distance(_add(a, d, x1))
            else:
                lo, x1, f1 = x1, x2, f2
                x2 = lo + g * (hi - lo)
                f2 = self.signed_distance(_add(a, d, x2))
        t = x1 if f1 <= f2 else x2
        fa, fb, ft = self.signed_distance(a), self.signed_distance(b), min(f1, f2)
        if fa <= ft and fa <= fb:
            return 0.0
        return 1.0 if fb <= ft else t

    def segment_plane(self, a: Vec, b: Vec) -> tuple[Vec, Vec]:
        """(c, n) of :meth:`closest` at the segment's point of smallest signed distance: a plane
        with the region on its side ``<= 0`` and the segment, when outside, on the other."""
        return self.closest(_add(a, _sub(b, a), self.segment_minimum(a, b)))


def separating_plane(region: Region, a: Vec, b: Vec | None) -> tuple[Vec, Vec]:
    """(c, n): a plane ``n . (y - c) = 0`` with the region on its side ``<= 0``, through the
    point of the region nearest to the point ``a`` or the segment ``a b``."""
    return region.closest(a) if b is None else region.segment_plane(a, b)


class HalfSpace(Region):
    """``{y : n . (y - p) >= 0}`` (n unit)."""

    shape = "half-space"
    inner_count = 1

    def __init__(self, point: Vec, normal: Vec) -> None:
        self.p, self.n = point, _unit(normal)

    def signed_distance(self, x: Vec) -> float:
        return -_dot(self.n, _sub(x, self.p))

    def closest(self, x: Vec) -> tuple[Vec, Vec]:
        out = _scale(self.n, -1.0)
        return _add(x, self.n, self.signed_distance(x)), out

    def inner_planes(self, x: Vec) -> list[Plane]:
        return [(self.n, self.p, INF)]

    def segment_minimum(self, a: Vec, b: Vec) -> float:
        return 0.0 if self.signed_distance(a) <= self.signed_distance(b) else 1.0


class Polytope(Region):
    """The intersection of half-spaces ``n_i . (y - p_i) >= 0``. Outside, the signed distance
    is the largest distance past one face plane (a lower bound of the Euclidean distance: the
    polytope grown by a margin keeps its corners)."""

    shape = "polytope"

    def __init__(self, planes: list[tuple[Vec, Vec]]) -> None:
        self.planes = [(p, _unit(n)) for p, n in planes]
        self.inner_count = len(self.planes)

    def _faces(self, x: Vec) -> tuple[float, int]:
        best, at = -INF, 0
        for i, (p, n) in enumerate(self.planes):
            g = -_dot(n, _sub(x, p))
            if g > best:
                best, at = g, i
        return best, at

    def signed_distance(self, x: Vec) -> float:
        return self._faces(x)[0]

    def closest(self, x: Vec) -> tuple[Vec, Vec]:
        g, i = self._faces(x)
        n = self.planes[i][1]
        return _add(x, n, g), _scale(n, -1.0)

    def inner_planes(self, x: Vec) -> list[Plane]:
        return [(n, p, INF) for p, n in self.planes]

    def segment_plane(self, a: Vec, b: Vec) -> tuple[Vec, Vec]:
        # the face whose plane both ends are farthest past: the max over faces of the min over ends
        best, at = -INF, 0
        for i, (p, n) in enumerate(self.planes):
            low = min(-_dot(n, _sub(a, p)), -_dot(n, _sub(b, p)))
            if low > best:
                best, at = low, i
        p, n = self.planes[at]
        return p, _scale(n, -1.0)


class Box(Polytope):
    """A box: centre, half edge lengths and axes (rows of ``axes``: its x, y, z in the parent
    frame). Outside, the exact Euclidean distance (rounded corners)."""

    shape = "box"
    inner_count = 6

    def __init__(self, center: Vec, half: Vec, axes: tuple[Vec, Vec, Vec]) -> None:
        self.c, self.h, self.axes = center, half, axes
        planes = []
        for k in range(3):
            e = axes[k]
            planes.append((_add(center, e, half[k]), _scale(e, -1.0)))
            planes.append((_add(center, e, -half[k]), e))
        super().__init__(planes)

    def _local(self, x: Vec) -> Vec:
        d = _sub(x, self.c)
        return (_dot(d, self.axes[0]), _dot(d, self.axes[1]), _dot(d, self.axes[2]))

    def _world(self, v: Vec) -> Vec:
        e = self.axes
        return _add(_add(_add(self.c, e[0], v[0]), e[1], v[1]), e[2], v[2])

    def _dir(self, v: Vec) -> Vec:
        e = self.axes
        return _add(_add(_scale(e[0], v[0]), e[1], v[1]), e[2], v[2])

    def signed_distance(self, x: Vec) -> float:
        xl, h = self._local(x), self.h
        q = [abs(xl[k]) - h[k] for k in range(3)]
        outside = math.sqrt(sum(max(v, 0.0) ** 2 for v in q))
        return outside if outside > 0.0 else max(q)

    def closest(self, x: Vec) -> tuple[Vec, Vec]:
        xl, h = self._local(x), self.h
        clamped = (min(max(xl[0], -h[0]), h[0]), min(max(xl[1], -h[1]), h[1]), min(max(xl[2], -h[2]), h[2]))
        gap = _sub(xl, clamped)
        d = _norm(gap)
        if d > 0.0:
            return self._world(clamped), self._dir(_scale(gap, 1.0 / d))
        depth = [h[k] - abs(xl[k]) for k in range(3)]
        k = depth.index(min(depth))
        sign = 1.0 if xl[k] >= 0.0 else -1.0
        on = list(xl)
        on[k] = sign * h[k]
        n = [0.0, 0.0, 0.0]
        n[k] = sign
        return self._world((on[0], on[1], on[2])), self._dir((n[0], n[1], n[2]))

    def segment_plane(self, a: Vec, b: Vec) -> tuple[Vec, Vec]:
        return Region.segment_plane(self, a, b)


class Sphere(Region):
    """A ball: centre and radius."""

    shape = "sphere"
    inner_count = 1
    curved = True

    def __init__(self, center: Vec, radius: float) -> None:
        self.c, self.r = center, radius

    def _dir(self, x: Vec) -> tuple[Vec, float]:
        v = _sub(x, self.c)
        d = _norm(v)
        return ((0.0, 0.0, 1.0), 0.0) if d == 0.0 else (_scale(v, 1.0 / d), d)

    def signed_distance(self, x: Vec) -> float:
        return _norm(_sub(x, self.c)) - self.r

    def closest(self, x: Vec) -> tuple[Vec, Vec]:
        n, _ = self._dir(x)
        return _add(self.c, n, self.r), n

    def inner_planes(self, x: Vec) -> list[Plane]:
        n, _ = self._dir(x)
        return [(_scale(n, -1.0), _add(self.c, n, self.r), self.r)]

    def segment_minimum(self, a: Vec, b: Vec) -> float:
        d = _sub(b, a)
        dd = _dot(d, d)
        return 0.0 if dd == 0.0 else min(1.0, max(0.0, _dot(_sub(self.c, a), d) / dd))


class Cylinder(Region):
    """A finite cylinder between the centres ``s`` and ``e`` of its end discs, radius ``r``."""

    shape = "cylinder"
    inner_count = 3 + RING - 2
    curved = True

    def __init__(self, start: Vec, end: Vec, radius: float) -> None:
        axis = _sub(end, start)
        self.s, self.length, self.r = start, _norm(axis), radius
        self.u = _scale(axis, 1.0 / self.length)
        self.spare = _perpendicular(self.u)

    def _coords(self, x: Vec) -> tuple[float, float, Vec]:
        v = _sub(x, self.s)
        z = _dot(v, self.u)
        w = _sub(v, _scale(self.u, z))
        r = _norm(w)
        return z, r, (self.spare if r == 0.0 else _scale(w, 1.0 / r))

    def signed_distance(self, x: Vec) -> float:
        z, r, _ = self._coords(x)
        qr, qz = r - self.r, max(-z, z - self.length)
        if qr <= 0.0 and qz <= 0.0:
            return max(qr, qz)
        return math.hypot(max(qr, 0.0), max(qz, 0.0))

    def closest(self, x: Vec) -> tuple[Vec, Vec]:
        z, r, w = self._coords(x)
        L, R = self.length, self.r
        if r <= R and 0.0 <= z <= L:  # inside: the nearest of the wall and the two discs
            options = [(R - r, "wall"), (z, "start"), (L - z, "end")]
            _, face = min(options)
            if face == "wall":
                return _add(_add(self.s, self.u, z), w, R), w
            if face == "start":
                return _add(_add(self.s, w, r), self.u, 0.0), _scale(self.u, -1.0)
            return _add(_add(self.s, w, r), self.u, L), self.u
        zc, rc = min(max(z, 0.0), L), min(r, R)
        c = _add(_add(self.s, self.u, zc), w, rc)
        return c, _unit(_sub(x, c))

    def inner_planes(self, x: Vec) -> list[Plane]:
        z, _, w = self._coords(x)
        zc = min(max(z, 0.0), self.length)
        wall = (_scale(w, -1.0), _add(_add(self.s, self.u, zc), w, self.r), self.r)
        out = [wall, (self.u, self.s, INF), (_scale(self.u, -1.0), _add(self.s, self.u, self.length), INF)]
        depth = self.r * math.cos(math.pi / RING)  # a side's distance from the axis
        for a, b in _ring(self.u, w):
            mid = _unit(_add(a, b))
            out.append((_scale(mid, -1.0), _add(self.s, mid, depth), INF))
        return out


class Cone(Region):
    """A finite circular cone: apex, unit axis into it, half-angle and length (height)."""

    shape = "cone"
    inner_count = 3 + RING - 2
    curved = True

    def __init__(self, apex: Vec, axis: Vec, angle: float, length: float) -> None:
        self.a, self.u, self.alpha, self.length = apex, _unit(axis), angle, length
        self.tan, self.cos, self.sin = math.tan(angle), math.cos(angle), math.sin(angle)
        self.spare = _perpendicular(self.u)

    def _coords(self, x: Vec) -> tuple[float, float, Vec]:
        v = _sub(x, self.a)
        z = _dot(v, self.u)
        w = _sub(v, _scale(self.u, z))
        r = _norm(w)
        return z, r, (self.spare if r == 0.0 else _scale(w, 1.0 / r))

    def _nearest(self, z: float, r: float) -> tuple[float, float, float, str]:
        """(distance, r, z) of the nearest boundary point in the half-plane, and which edge."""
        L, t = self.length, self.tan
        # the wall: from (0, 0) to (L tan, L), direction (sin, cos)
        s = min(max(r * self.sin + z * self.cos, 0.0), L / self.cos)
        wr, wz = s * self.sin, s * self.cos
        dw = math.hypot(r - wr, z - wz)
        # the end disc: from (0, L) to (L tan, L)
        er = min(max(r, 0.0), L * t)
        de = math.hypot(r - er, z - L)
        return (dw, wr, wz, "wall") if dw <= de else (de, er, L, "end")

    def _inside(self, z: float, r: float) -> bool:
        return 0.0 <= z <= self.length and r <= z * self.tan

    def signed_distance(self, x: Vec) -> float:
        z, r, _ = self._coords(x)
        d = self._nearest(z, r)[0]
        return -d if self._inside(z, r) else d

    def closest(self, x: Vec) -> tuple[Vec, Vec]:
        z, r, w = self._coords(x)
        _, cr, cz, edge = self._nearest(z, r)
        c = _add(_add(self.a, self.u, cz), w, cr)
        if not self._inside(z, r) and (z != cz or r != cr):
            return c, _unit(_sub(x, c))
        if edge == "end":
            return c, self.u
        return c, _add(_scale(w, self.cos), self.u, -self.sin)

    def inner_planes(self, x: Vec) -> list[Plane]:
        z, _, w = self._coords(x)
        height = min(max(z, 0.0), self.length)
        rho = max(height * self.tan, 1e-9) / self.cos  # the wall's radius of curvature around the axis
        wall_in = _add(_scale(w, -self.cos), self.u, self.sin)
        out = [
            (wall_in, self.a, rho),
            (_scale(self.u, -1.0), _add(self.a, self.u, self.length), INF),
            (self.u, self.a, INF),
        ]
        for a, b in _ring(self.u, w):  # the inscribed pyramid's faces: through the apex and two rulings
            ra = _add(_scale(self.u, self.cos), a, self.sin)
            rb = _add(_scale(self.u, self.cos), b, self.sin)
            n = _unit((ra[1] * rb[2] - ra[2] * rb[1], ra[2] * rb[0] - ra[0] * rb[2], ra[0] * rb[1] - ra[1] * rb[0]))
            if _dot(n, self.u) < 0.0:
                n = _scale(n, -1.0)
            out.append((n, self.a, INF))
        return out
