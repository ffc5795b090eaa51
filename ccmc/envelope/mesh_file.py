"""Triangle meshes from STL, OBJ and PLY files, read with numpy alone (what a mesh region's
file is read with: :mod:`ccmc.envelope.mesh`).

:func:`read_mesh` turns a file's bytes into its vertices and triangles as the file has them
(in the file's units; an STL repeats each vertex for each of its triangles), and
:func:`merge_vertices` merges the vertices that are the same point. What cannot be read is a
:class:`MeshFileError` whose message says where and what ("line 12: a face names vertex 40,
the file has 30"). No count a file declares is trusted: it is checked against the file's size
and against the caller's limit on triangles before anything of that size is allocated, and a
reader never opens another file (an OBJ's ``mtllib``). The readers, a module a format, are in
:mod:`ccmc.envelope.mesh_formats`:

- **STL** (:mod:`~ccmc.envelope.mesh_formats.stl`): binary when the file is exactly
  ``84 + 50 n`` bytes for the count ``n`` at byte 80 (a binary file may begin with "solid"
  too); else ASCII: three ``vertex x y z`` lines a facet, one or more solids.
- **OBJ** (:mod:`~ccmc.envelope.mesh_formats.obj`): ``v x y z`` and ``f`` lines, each of whose
  vertices is ``i``, ``i/t``, ``i//n`` or ``i/t/n`` (negative ``i``: counted back from the
  last vertex before the face); a polygon is split into a fan of triangles. ``vn``, ``vt``,
  ``vp``, ``o``, ``g``, ``s``, ``usemtl``, ``mtllib`` and comments are skipped; any other line
  is an error, never geometry dropped unsaid.
- **PLY** (:mod:`~ccmc.envelope.mesh_formats.ply`): ``ascii``, ``binary_little_endian`` or
  ``binary_big_endian``, every standard type; the ``x``, ``y``, ``z`` of the ``vertex``
  element and the ``vertex_indices`` (or ``vertex_index``) list of the ``face`` element,
  polygons split as in an OBJ; every other element and property is skipped by its size.

Text is read a chunk of whole lines at a time; where its lines have one shape (the common
case), a chunk is converted by numpy at once, else line by line. A binary file is read as numpy
arrays of its records.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ccmc.envelope.mesh_formats.base import MeshData, MeshFileError
from ccmc.envelope.mesh_formats.obj import read_obj
from ccmc.envelope.mesh_formats.ply import read_ply
from ccmc.envelope.mesh_formats.stl import read_stl

__all__ = ["MeshData", "MeshFileError", "merge_vertices", "read_mesh"]

MERGE_DIGITS = 8
"""Vertices that are equal after rounding to ``10**-MERGE_DIGITS`` of the file's units are one
(what trimesh's processing merges too)."""


def read_mesh(data: bytes, kind: str, max_faces: int) -> MeshData:
    """The vertices and triangles of a mesh file's bytes; ``kind``: 'stl', 'obj' or 'ply'.

    Raises :class:`MeshFileError` (``faces`` set when the file has more than ``max_faces``
    triangles; a file may have at most three vertices per allowed triangle)."""
    readers: dict[str, Callable[[bytes, int], MeshData]] = {"stl": read_stl, "obj": read_obj, "ply": read_ply}
    if kind not in readers:
        raise MeshFileError(f"a mesh file is STL, OBJ or PLY, not {kind!r}")
    vertices, faces = readers[kind](data, max_faces)
    return MeshData(np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 3),
                    np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3))  # fmt: skip


def merge_vertices(vertices: np.ndarray, faces: np.ndarray) -> MeshData:
    """The mesh with the vertices its triangles use, each point once: vertices equal after
    rounding to :data:`MERGE_DIGITS` digits are one (kept where the file first has it, in the
    order of first appearance). ``vertices`` finite, ``faces`` valid indices."""
    if len(faces) == 0:
        return MeshData(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.ravel()] = True
    index = np.flatnonzero(used)
    with np.errstate(over="ignore", invalid="ignore"):  # coordinates beyond 1e300: refused by the caller
        key = np.round(vertices[index] * 10.0**MERGE_DIGITS)
    order = np.lexsort((key[:, 2], key[:, 1], key[:, 0]))  # stable: a group's first is its first in the file
    ranked = key[order]
    starts = np.ones(len(ranked), dtype=bool)
    starts[1:] = (ranked[1:] != ranked[:-1]).any(axis=1)
    group = np.empty(len(ranked), dtype=np.int64)
    group[order] = np.cumsum(starts) - 1
    first = order[starts]  # each group's first vertex (position in ``index``), by group
    by_appearance = np.argsort(first, kind="stable")
    renumber = np.empty(len(first), dtype=np.int64)
    renumber[by_appearance] = np.arange(len(first))
    remap = np.full(len(vertices), -1, dtype=np.int64)
    remap[index] = renumber[group]
    merged = np.ascontiguousarray(vertices[index[first[by_appearance]]], dtype=np.float64)
    return MeshData(merged, remap[faces])
