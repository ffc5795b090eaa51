"""A binary PLY's body: each element's records as one numpy array when each of its lists has
the length it has in the first record (always so without lists; triangles, quads), else one by
one, a step a list (at most three lists a triangle allowed, over the file)."""

from __future__ import annotations

import struct
from array import array

import numpy as np

from ccmc.envelope.mesh_formats.base import MeshData, MeshFileError
from ccmc.envelope.mesh_formats.ply_header import Element, label
from ccmc.envelope.mesh_formats.text import Faces, fans_of


def read_binary(data: bytes, body: int, order: str, elements: list[Element], vertex: Element | None,
                face: Element | None, axes: list[int], listed: int, max_faces: int) -> MeshData:  # fmt: skip
    """The vertices (the ``axes`` properties of ``vertex``) and triangles (the ``listed`` list of
    ``face``) of a binary body from byte ``body``, in byte ``order`` ('<' or '>'); each element's
    shortest records are checked against the bytes left before it is read."""
    vertices = np.zeros((0, 3))
    faces = np.zeros((0, 3), dtype=np.int64)
    at = body
    budget = 3 * max_faces  # lists read one by one, over the file (the rest is read as arrays)
    for element in elements:
        if not element.properties or element.records == 0:
            continue
        shortest = sum(np.dtype(p.list_count or p.type).itemsize for p in element.properties)  # every list empty
        left = len(data) - at
        if element.records * shortest > left:
            raise MeshFileError(f"truncated binary PLY: at most {left // shortest:,} of {element.records:,} "
                                f"{label(element.name)} records")  # fmt: skip
        table = _uniform_records(data, at, order, element)
        if table is not None:
            records, size = table
            if element is vertex:
                with np.errstate(invalid="ignore"):  # a signalling NaN: refused by the caller
                    vertices = np.column_stack([records[f"p{j}"] for j in axes]).astype(np.float64)
            elif element is face:
                polygons = records[f"p{listed}"]
                m, k = polygons.shape
                if k < 3:
                    raise MeshFileError(f"face 0: a face needs three or more vertices, got {k}")
                if m * (k - 2) > max_faces:
                    raise MeshFileError(f"{m * (k - 2):,} triangles", faces=m * (k - 2))
                faces = fans_of(polygons.astype(np.int64).ravel(), np.full(m, k))
            at += element.records * size
            continue
        lists = sum(p.list_count is not None for p in element.properties)
        budget -= element.records * lists
        if budget < 0:
            raise MeshFileError(f"the {label(element.name)} element has {element.records:,} records of different "
                                f"lengths; at most {3 * max_faces:,} lists of different lengths are read")  # fmt: skip
        at, coords, fans = _records_one_by_one(data, at, order, element, axes if element is vertex else [],
                                               listed if element is face else -1, max_faces)  # fmt: skip
        if element is vertex:
            vertices = np.frombuffer(coords, dtype=np.float64).reshape(-1, 3)
        elif element is face:
            faces = fans.triangles()
    return MeshData(vertices, faces)


def _uniform_records(data: bytes, at: int, order: str, element: Element) -> tuple[np.ndarray, int] | None:
    """The element's records as one structured array, and a record's size, when each of its
    lists has the length it has in the first record (always so without lists); else None."""
    names: list[str] = []
    formats: list[np.dtype] = []
    offsets: list[int] = []
    counts: list[tuple[str, int]] = []
    size = 0
    for j, prop in enumerate(element.properties):
        if prop.list_count is not None:
            count_type = np.dtype(order + prop.list_count)
            if at + size + count_type.itemsize > len(data):
                return None
            items = int(np.frombuffer(data, count_type, 1, at + size)[0])
            if items < 0:
                return None
            names.append(f"c{j}")
            formats.append(count_type)
            offsets.append(size)
            counts.append((f"c{j}", items))
            size += count_type.itemsize
            value = np.dtype((np.dtype(order + prop.type), (items,)))
        else:
            value = np.dtype(order + prop.type)
        names.append(f"p{j}")
        formats.append(value)
        offsets.append(size)
        size += value.itemsize
    if element.records * size > len(data) - at:
        return None
    layout = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": size})
    records = np.frombuffer(data, layout, element.records, at)
    if any((records[name] != items).any() for name, items in counts):
        return None
    return records, size


_STRUCT = {"i1": "b", "u1": "B", "i2": "h", "u2": "H", "i4": "i", "u4": "I", "f4": "f", "f8": "d"}


def _records_one_by_one(data: bytes, at: int, order: str, element: Element, axes: list[int], listed: int,
                        max_faces: int) -> tuple[int, array, Faces]:  # fmt: skip
    """Walk an element's records of different lengths: where they end, the vertices (when
    ``axes`` name the x, y, z properties) and the faces' triangles (when ``listed`` names the
    list). Consecutive values are read as one, so that a record is a step per list."""
    size = len(data)
    steps: list[tuple[struct.Struct, int, str, list[tuple[int, int]], bool]] = []
    run: list[str] = []
    picks: list[tuple[int, int]] = []  # (axis, position in the run) of the run being collected
    for j, prop in enumerate(element.properties):
        if prop.list_count is None:
            if j in axes:
                picks.append((axes.index(j), len(run)))
            run.append(_STRUCT[prop.type])
            continue
        if run:
            steps.append((struct.Struct(order + "".join(run)), 0, "", picks, False))
            run, picks = [], []
        item_bytes = np.dtype(prop.type).itemsize
        steps.append((struct.Struct(order + _STRUCT[prop.list_count]), item_bytes, prop.type, [], j == listed))
    if run:
        steps.append((struct.Struct(order + "".join(run)), 0, "", picks, False))
    coords = array("d")
    fans = Faces(max_faces, where=lambda k: f"face {k:,}")
    point = [0.0, 0.0, 0.0]
    lists: dict[tuple[str, int], struct.Struct] = {}
    for k in range(element.records):
        for head, item_size, item, chosen, wanted in steps:
            if at + head.size > size:
                raise MeshFileError(f"truncated binary PLY: it ends in {label(element.name)} record {k:,} of "
                                    f"{element.records:,}")  # fmt: skip
            values = head.unpack_from(data, at)
            at += head.size
            if not item_size:
                for axis, position in chosen:
                    point[axis] = float(values[position])
                continue
            (count,) = values
            if count < 0:
                raise MeshFileError(f"{label(element.name)} record {k:,}: a list of {count:,} items")
            if at + count * item_size > size:
                raise MeshFileError(f"truncated binary PLY: {label(element.name)} record {k:,} of "
                                    f"{element.records:,} has a list of {count:,} items past the end")  # fmt: skip
            if wanted:
                unpack = lists.get((item, count))
                if unpack is None:
                    unpack = lists[(item, count)] = struct.Struct(f"{order}{count}{_STRUCT[item]}")
                fans.add(list(unpack.unpack_from(data, at)), k)
            at += count * item_size
        if axes:
            coords.extend(point)
    return at, coords, fans
