"""OBJ files: ``v x y z`` lines (a weight or a colour after them is ignored) and ``f`` lines,
each of whose vertices is ``i``, ``i/t``, ``i//n`` or ``i/t/n`` (a negative ``i`` counts back
from the last vertex before the face); a polygon is a fan of triangles.

``vn``, ``vt``, ``vp``, ``o``, ``g``, ``s``, ``usemtl`` and ``mtllib`` lines and comments are
skipped (a material library is never opened); any other line is an error, never geometry
dropped unsaid. A chunk of plain vertex and face lines is read as numpy arrays; any other chunk
line by line, which is what says where an error is.
"""

from __future__ import annotations

import re

import numpy as np

from ccmc.envelope.mesh_formats.base import MeshData, MeshFileError
from ccmc.envelope.mesh_formats.text import (
    Faces,
    Points,
    chunks,
    content_lines,
    fans_of,
    line_counter,
    shown,
    too_many_vertices,
    whole,
)

_CONTENT = re.compile(rb"^[^\S\n]*(?!#|(?:vn|vt|vp|o|g|s|usemtl|mtllib)(?:[^\S\n]|$))(\S[^\n]*)", re.M)
"""The lines of an OBJ that are read: not blank, not a comment, not one of the skipped kinds
(vn, vt, vp, o, g, s, usemtl, mtllib)."""
_FORMS = rb"(?:/\d{1,18}(?:/\d{1,18})?|//\d{1,18})?"
"""What may follow a face's vertex number: /t, /t/n or //n."""
_PLAIN_FACE = re.compile(rb"f(?:[ \t]+\d{1,18}" + _FORMS + rb")+[ \t\r]*")
"""A face line of positive vertex numbers: read as tokens, converted together."""
_AFTER_SLASH = re.compile(rb"/\S*")
_BAD_SLASH = re.compile(rb"(?<![^\s])/|/(?!(?:\d{1,18}(?:/\d{1,18})?|/\d{1,18})(?:\s|$))")
"""A slash that does not follow a vertex number or is not followed by /t, /t/n or //n."""


def read_obj(data: bytes, max_faces: int) -> MeshData:
    """The vertices and triangles of an OBJ file (see the module doc)."""
    line = line_counter(data)
    points = Points(line)
    faces = Faces(max_faces, stop=True, first=1, where=line)
    limit = 3 * max_faces
    highest = (0, 0)  # the largest vertex number of a face, and its place (-1: a chunk read at once)
    for chunk, base in chunks(data):
        top = _at_once(chunk, points, faces, limit)
        if top is not None:
            if top > highest[0]:
                highest = (top, -1)
            continue
        for at, raw in content_lines(chunk, base, _CONTENT):
            text = raw.split(b"#", 1)[0] if b"#" in raw else raw
            if text.startswith(b"f") and _PLAIN_FACE.fullmatch(text):
                faces.add_tokens((_AFTER_SLASH.sub(b"", text) if b"/" in text else text).split()[1:], at)
                continue
            parts = text.split()
            if parts[0] == b"v":
                if len(parts) not in (4, 5, 7, 8):
                    raise MeshFileError(f"{line(at)}: a vertex is 'v x y z' (and a weight or a colour), got "
                                        f"{len(parts) - 1} numbers")  # fmt: skip
                if points.count >= limit:
                    raise too_many_vertices(max_faces)
                for extra in parts[4:]:
                    try:
                        float(extra)
                    except ValueError:
                        raise MeshFileError(f"{line(at)}: {shown(extra)} is not a number") from None
                points.add(parts[1:4], at)
            elif parts[0] == b"f":
                try:
                    polygon, top = _polygon(parts, points.count, limit)
                except ValueError as exc:
                    raise MeshFileError(f"{line(at)}: {exc}") from None
                if top > highest[0]:
                    highest = (top, at)
                faces.add(polygon, at)
            else:
                raise MeshFileError(f"{line(at)}: cannot read {shown(parts[0])} lines; a mesh is read from an "
                                    "OBJ's v and f lines (vn, vt, vp, o, g, s, usemtl, mtllib and comments are "
                                    "skipped)")  # fmt: skip
    triangles = faces.triangles()
    if faces.lowest[0] == 0:
        raise MeshFileError(f"{line(faces.lowest[1])}: a face names vertex 0; an OBJ counts vertices from 1")
    if faces.highest[0] > highest[0]:
        highest = faces.highest
    if highest[0] > points.count:
        where = line(highest[1]) if highest[1] >= 0 else _line_naming(data, highest[0])
        raise MeshFileError(f"{where}: a face names vertex {whole(highest[0])}, the file has {points.count:,}")
    return MeshData(points.vertices(), triangles)


def _at_once(chunk: bytes, points: Points, faces: Faces, limit: int) -> int | None:
    """Read a chunk whose lines are all plain vertices and faces (one shape each: ``v x y z``,
    ``f`` and k vertices in one of the four forms) as two numpy arrays: the largest vertex
    number it names; None, having read nothing, when it is not that (then it is read line by
    line, which says what is wrong)."""
    content = _CONTENT.findall(chunk)
    lines_v = [text for text in content if text[:1] == b"v"]
    lines_f = [text for text in content if text[:1] == b"f"]
    if len(lines_v) + len(lines_f) != len(content):
        return None
    values = _rows_of(lines_v, b"v", (4, 5, 7, 8), np.float64)
    if values is None:
        return None
    numbers = _rows_of(lines_f, b"f", range(4, 66), np.int64)
    if numbers is None:
        return None
    top = int(numbers.max()) if numbers.size else 0
    if numbers.size and (int(numbers.min()) < 1 or top > limit):
        return None
    if points.count + len(values) > limit:
        raise too_many_vertices(limit // 3)
    points.add_array(np.ascontiguousarray(values[:, :3]))
    if len(numbers):
        faces.add_triangles(fans_of((numbers - 1).ravel(), np.full(len(numbers), numbers.shape[1])))
    return top


def _rows_of(lines: list[bytes], word: bytes, sizes: range | tuple[int, ...], kind: type) -> np.ndarray | None:
    """Lines that are ``word`` and the same number of values each, as an array (a face's
    vertex numbers without /t or /n); None when they are not that."""
    if not lines:
        return np.zeros((0, 3), dtype=kind)
    text = b" ".join(lines)
    if b"#" in text or (word == b"f" and (b"-" in text or (b"/" in text and _BAD_SLASH.search(text)))):
        return None
    if b"/" in text:
        text = _AFTER_SLASH.sub(b"", text)
    tokens = text.split()
    size = len(tokens) // len(lines)
    if size * len(lines) != len(tokens) or size not in sizes:
        return None
    if tokens.count(word) != len(lines) or tokens[0::size].count(word) != len(lines):
        return None  # each line is word and size - 1 values
    del tokens[0::size]
    try:
        return np.array(tokens, dtype=kind).reshape(len(lines), size - 1)
    except (ValueError, OverflowError):
        return None


def _line_naming(data: bytes, number: int) -> str:
    """The words "line N" for the first face that names vertex ``number`` (for a message)."""
    line = line_counter(data)
    for chunk, base in chunks(data):
        for at, raw in content_lines(chunk, base, _CONTENT):
            if raw.startswith(b"f"):
                names = [piece.split(b"/", 1)[0] for piece in raw.split(b"#", 1)[0].split()[1:]]
                if str(number).encode() in names:
                    return line(at)
    return "a face"


def _polygon(parts: list[bytes], vertices: int, limit: int) -> tuple[list[int], int]:
    """A face line that is not plain (negative numbers, or an error): its vertex indices from 0
    and the largest positive number it names. A ValueError says what is wrong (the caller says
    where: the line is counted only then)."""
    polygon = []
    top = 0
    for token in parts[1:]:
        i = _face_vertex(token)
        if i > limit:
            raise ValueError(f"a face names vertex {whole(i)}; a mesh has at most {limit:,} vertices")
        if i > 0:
            top = max(top, i)
            polygon.append(i - 1)
        elif i == 0:
            raise ValueError("a face names vertex 0; an OBJ counts vertices from 1")
        elif -i <= vertices:
            polygon.append(vertices + i)
        else:
            raise ValueError(f"a face names vertex {whole(i)}, counted back from the {vertices:,} vertices before it")
    return polygon, top


def _face_vertex(token: bytes) -> int:
    """The vertex number of a face's ``i``, ``i/t``, ``i//n`` or ``i/t/n`` (from 1, or negative;
    a ValueError says what is wrong)."""
    pieces = token.split(b"/")
    ok = len(pieces) <= 3 and pieces[0] != b""
    if ok and len(pieces) >= 2:
        ok = (pieces[1] != b"" or len(pieces) == 3) and (len(pieces) == 2 or pieces[2] != b"")
    if not ok:
        raise ValueError(f"{shown(token)} is not a face's vertex (i, i/t, i//n or i/t/n)")
    numbers = []
    for piece in pieces:
        try:
            numbers.append(int(piece) if piece else 0)
        except ValueError:
            raise ValueError(f"{shown(piece)} is not a whole number") from None
    return numbers[0]
