"""PLY files: the ``x``, ``y``, ``z`` of the ``vertex`` element and the ``vertex_indices``
(or ``vertex_index``) list of the ``face`` element; every other element and property is
skipped, by its size in a binary file (:mod:`.ply_binary`), by its line in an ASCII one.

An ASCII body has one record a line; a window of lines whose records all have one shape is read
with numpy, any other line by line (which says where an error is).
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from ccmc.envelope.mesh_formats.base import MeshData, MeshFileError
from ccmc.envelope.mesh_formats.ply_binary import read_binary
from ccmc.envelope.mesh_formats.ply_header import INDEX_NAMES, Element, find, label, read_header
from ccmc.envelope.mesh_formats.text import (
    BLANK,
    Faces,
    Points,
    fans_of,
    integer_of,
    lines_of,
    shown,
    too_many_vertices,
    whole,
)


def read_ply(data: bytes, max_faces: int) -> MeshData:
    """The vertices and triangles of a PLY file (see the module doc): the header's counts are
    checked against the limits before the body is read."""
    order, elements, body, header_lines = read_header(data)
    limit = 3 * max_faces
    vertex = next((e for e in elements if e.name == "vertex"), None)
    face = next((e for e in elements if e.name == "face"), None)
    if any(e.name == "tristrips" for e in elements):
        raise MeshFileError("a 'tristrips' element is not read; export the mesh with a face element")
    axes: list[int] = []
    if vertex is not None:
        if vertex.records > limit:
            raise too_many_vertices(max_faces)
        for axis in "xyz":
            j = find(vertex, axis)
            if j < 0 or vertex.properties[j].list_count is not None:
                raise MeshFileError(f"the vertex element has no {axis!r} value (property float {axis})")
            axes.append(j)
    listed = -1
    if face is not None:
        listed = next((j for j, p in enumerate(face.properties) if p.name in INDEX_NAMES and p.list_count), -1)
        if listed < 0:
            raise MeshFileError("the face element has no vertex_indices list (property list uchar int vertex_indices)")
        if face.properties[listed].type[0] == "f":
            raise MeshFileError("the face element's vertex indices are floating-point numbers; they are integers")
        if face.records > max_faces:
            raise MeshFileError(f"{face.records:,} faces", faces=face.records, exact=False)
    if order:
        vertices, faces = read_binary(data, body, order, elements, vertex, face, axes, listed, max_faces)
    else:
        vertices, faces = _ascii_body(data, body, header_lines, elements, vertex, face, axes, listed, max_faces)
    count = 0 if vertex is None else vertex.records
    if len(faces):
        bad = np.flatnonzero((faces < 0) | (faces >= count))
        if len(bad):
            named = int(faces.flat[int(bad[0])])
            raise MeshFileError(f"a face names vertex {named:,}, the file has {count:,} (numbered from 0)")
    return MeshData(vertices, faces)


def _ascii_body(data: bytes, body: int, header_lines: int, elements: list[Element], vertex: Element | None,
               face: Element | None, axes: list[int], listed: int, max_faces: int) -> MeshData:  # fmt: skip
    """An ASCII PLY's body: one record a line, a window of lines at a time (read with numpy
    when its records all have one shape, else line by line)."""
    points = Points()
    faces = Faces(max_faces)
    count = 0 if vertex is None else vertex.records
    at, number = body, header_lines + 1
    for element in elements:
        if not element.properties:
            continue  # its records have no values
        wanted = element is vertex or element is face
        if not wanted and element.records > 3 * max_faces:
            raise MeshFileError(f"the {label(element.name)} element has {element.records:,} records; at most "
                                f"{3 * max_faces:,} are read")  # fmt: skip
        left = element.records
        while left:
            window, lines = lines_of(data, at, left)
            if not lines:
                raise MeshFileError(f"the file ends after {element.records - left:,} of its {element.records:,} "
                                    f"{label(element.name)} records")  # fmt: skip
            blank = BLANK.search(window[:-1] if window.endswith(b"\n") else window)
            if blank is not None:
                where = number + window.count(b"\n", 0, blank.start())
                raise MeshFileError(f"line {where}: a blank line; an ASCII PLY has one record a line")
            if element is vertex:
                read = _points_at_once(window, lines, element, axes, points)
            else:
                read = element is not face or _faces_at_once(window, lines, number, element, faces, count)
            if not read:
                _by_line(window, number, element, axes, listed, points, faces, count)
            at, number, left = at + len(window), number + lines, left - lines
    vertices = points.vertices()
    single = [k for k, j in enumerate(axes) if vertex is not None and vertex.properties[j].type == "f4"]
    if single:  # the values a binary file of these types would hold
        with np.errstate(over="ignore", invalid="ignore"):  # beyond float32: inf, refused by the caller
            vertices[:, single] = vertices[:, single].astype(np.float32)
    triangles = faces.triangles()
    if faces.lowest[0] < 0 or faces.highest[0] >= count:
        named, named_at = faces.lowest if faces.lowest[0] < 0 else faces.highest
        raise MeshFileError(f"line {named_at}: a face names vertex {whole(named)}, the file has {count:,} (numbered "
                            "from 0)")  # fmt: skip
    return MeshData(vertices, triangles)


_ROWS: dict[tuple[bytes, int], re.Pattern[bytes]] = {}


def _rows(lead: bytes, values: int) -> re.Pattern[bytes]:
    """A line of ``values`` short tokens (after the token ``lead``, when given)."""
    key = (lead, values)
    if key not in _ROWS:
        first = re.escape(lead) if lead else rb"\S{1,40}"
        rest = values - (0 if lead else 1)
        _ROWS[key] = re.compile(rb"^[^\S\n]*" + first + rb"(?:[^\S\n]+\S{1,40}){%d}[^\S\n]*$" % rest, re.M)
    return _ROWS[key]


def _points_at_once(window: bytes, lines: int, element: Element, axes: list[int], points: Points) -> bool:
    """Read a window of vertex records of values alone with numpy; False when it is not that."""
    size = len(element.properties)
    if any(p.list_count is not None for p in element.properties) or size > 64:
        return False
    if len(_rows(b"", size).findall(window)) != lines:
        return False
    tokens = window.split()
    try:
        values = np.column_stack([np.array(tokens[j::size], dtype=np.float64) for j in axes])
    except ValueError:
        return False
    points.add_array(values)
    return True


def _faces_at_once(window: bytes, lines: int, first: int, element: Element, faces: Faces, count: int) -> bool:
    """Read a window of face records that are one list of k vertices each with numpy; False
    when it is not that (a face with other values, or of another length)."""
    if len(element.properties) != 1:
        return False
    lead = window.split(None, 1)[0]
    if not lead.isdigit() or not 3 <= int(lead) <= 64:
        return False
    corners = int(lead)
    if len(_rows(lead, corners).findall(window)) != lines:
        return False
    try:
        numbers = np.array(window.split(), dtype=np.int64).reshape(lines, corners + 1)[:, 1:]
    except (ValueError, OverflowError):
        return False
    bad = np.flatnonzero(((numbers < 0) | (numbers >= count)).any(axis=1))
    if len(bad):
        row = int(bad[0])
        named = int(numbers[row][(numbers[row] < 0) | (numbers[row] >= count)][0])
        raise MeshFileError(f"line {first + row}: a face names vertex {whole(named)}, the file has {count:,} "
                            "(numbered from 0)")  # fmt: skip
    faces.add_triangles(fans_of(numbers.ravel(), np.full(lines, corners)))
    return True


def _by_line(window: bytes, first: int, element: Element, axes: list[int], listed: int, points: Points,
               faces: Faces, count: int) -> None:  # fmt: skip
    """Read a window of records line by line (a vertex's values, a face's vertex numbers)."""
    scalars = all(p.list_count is None for p in element.properties)
    only_list = len(element.properties) == 1 and not scalars
    for k, line in enumerate(window.splitlines()):
        number = first + k
        parts = line.split()
        where = f"line {number}"
        if only_list:  # "3 a b c": the common face
            starts: Sequence[int] = (0,)
            if integer_of(parts[0], where) != len(parts) - 1:
                _ascii_record(parts, element, where)  # says what is wrong with it
        elif scalars:
            if len(parts) != len(element.properties):
                raise MeshFileError(f"{where}: a {label(element.name)} record has {len(element.properties)} "
                                    f"values, got {len(parts)}")  # fmt: skip
            starts = range(len(parts))
        else:
            starts = _ascii_record(parts, element, where)
        if element.name == "vertex":
            points.add([parts[starts[j]] for j in axes], number)
        else:
            at = starts[listed]
            faces.add_tokens(parts[at + 1 : at + 1 + int(parts[at])], number)


def _ascii_record(parts: list[bytes], element: Element, where: str) -> list[int]:
    """Where each property of an ASCII record with lists begins (a list: at its count)."""
    starts = []
    at = 0
    for prop in element.properties:
        if at >= len(parts):
            raise MeshFileError(f"{where}: the {label(element.name)} record ends before its {prop.name!r}")
        starts.append(at)
        if prop.list_count is None:
            at += 1
            continue
        items = integer_of(parts[at], where)
        if items < 0 or at + 1 + items > len(parts):
            raise MeshFileError(f"{where}: a list of {shown(parts[at])} items with {len(parts) - at - 1} values "
                                "after its count")  # fmt: skip
        at += 1 + items
    if at != len(parts):
        raise MeshFileError(f"{where}: {len(parts) - at} values more than a {label(element.name)} record has")
    return starts
