"""STL files: binary (a header, a count, 50 bytes a triangle) or ASCII (facets of three
``vertex x y z`` lines, in one or more solids).

A file is binary when it is exactly ``84 + 50 n`` bytes for the count ``n`` at byte 80, whatever
its first bytes (a binary header may begin with "solid" too); else ASCII when it begins with
"solid" and has no NUL byte; else a binary file whose size does not match its count (truncated,
or with bytes after its triangles).
"""

from __future__ import annotations

import re

import numpy as np

from ccmc.envelope.mesh_formats.base import MeshData, MeshFileError
from ccmc.envelope.mesh_formats.text import Points, chunks, content_lines, line_counter, shown

_RECORD = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attribute", "<u2")])
_KEYWORDS = frozenset({b"solid", b"endsolid", b"facet", b"endfacet", b"outer", b"endloop"})


def read_stl(data: bytes, max_faces: int) -> MeshData:
    """The triangles of an STL file (see the module doc), each with its own three vertices."""
    size = len(data)
    count = int.from_bytes(data[80:84], "little") if size >= 84 else -1
    if size >= 84 and size == 84 + 50 * count:
        if count > max_faces:
            raise MeshFileError(f"{count:,} triangles", faces=count)
        records = np.frombuffer(data, dtype=_RECORD, count=count, offset=84)
        with np.errstate(invalid="ignore"):  # a signalling NaN: refused by the caller
            vertices = records["vertices"].reshape(-1, 3).astype(np.float64)
        return MeshData(vertices, np.arange(3 * count, dtype=np.int64).reshape(-1, 3))
    if data[:1024].lstrip(b"\xef\xbb\xbf \t\r\n")[:5].lower() == b"solid" and b"\0" not in data:
        return _ascii(data, max_faces)
    if size < 84:
        raise MeshFileError(f"not an STL file: {size} bytes, shorter than a binary STL's 84-byte header, and "
                            "not an ASCII STL (which begins with 'solid')")  # fmt: skip
    if size < 84 + 50 * count:
        raise MeshFileError(f"truncated binary STL: {(size - 84) // 50:,} of {count:,} triangles")
    extra = size - 84 - 50 * count
    raise MeshFileError(f"binary STL of {count:,} triangles ({84 + 50 * count:,} bytes) with {extra:,} bytes more "
                        "after them")  # fmt: skip


_ENDLOOP = re.compile(rb"^[^\S\n]*endloop[^\S\n]*$", re.M | re.I)


def _ascii(data: bytes, max_faces: int) -> MeshData:
    """An ASCII STL, line by line (chunks end after an ``endloop`` line)."""
    line = line_counter(data)
    points = Points(line)
    in_loop = -1  # vertices since 'outer loop' (-1: not in a loop)
    limit = 3 * max_faces
    for chunk, base in chunks(data, end=_ENDLOOP):
        for at, text in content_lines(chunk, base):
            parts = text.split()
            word = parts[0].lower()
            if word == b"vertex":
                if len(parts) != 4:
                    raise MeshFileError(f"{line(at)}: a vertex line has three numbers (vertex x y z), got "
                                        f"{len(parts) - 1}")  # fmt: skip
                if points.count >= limit:
                    raise MeshFileError(f"more than {max_faces:,} triangles", faces=max_faces + 1, exact=False)
                points.add(parts[1:], at)
                if in_loop >= 0:
                    in_loop += 1
            elif word == b"outer":
                if in_loop >= 0:
                    raise MeshFileError(f"{line(at)}: 'outer loop' before the 'endloop' of the facet before it")
                in_loop = 0
            elif word == b"endloop":
                if in_loop != 3:
                    raise MeshFileError(f"{line(at)}: a facet with {max(in_loop, 0)} vertices; an STL facet is "
                                        "a triangle (3)")  # fmt: skip
                in_loop = -1
            elif word not in _KEYWORDS:
                raise MeshFileError(f"{line(at)}: {shown(parts[0])} is not a line of an ASCII STL (solid, "
                                    "facet, outer loop, vertex, endloop, endfacet, endsolid)")  # fmt: skip
    vertices = points.vertices()
    if points.count % 3:
        raise MeshFileError(f"an ASCII STL has three vertices a triangle; this one has {points.count:,}")
    return MeshData(vertices, np.arange(points.count, dtype=np.int64))
