"""A PLY file's header: its format, and its elements with their properties and counts."""

from __future__ import annotations

from typing import NamedTuple

from ccmc.envelope.mesh_formats.base import MeshFileError
from ccmc.envelope.mesh_formats.text import integer_of, shown

TYPES = {
    b"char": "i1", b"int8": "i1", b"uchar": "u1", b"uint8": "u1",
    b"short": "i2", b"int16": "i2", b"ushort": "u2", b"uint16": "u2",
    b"int": "i4", b"int32": "i4", b"uint": "u4", b"uint32": "u4",
    b"float": "f4", b"float32": "f4", b"double": "f8", b"float64": "f8",
}  # fmt: skip
FORMATS = {b"ascii": "", b"binary_little_endian": "<", b"binary_big_endian": ">"}
INDEX_NAMES = ("vertex_indices", "vertex_index")


class Property(NamedTuple):
    name: str
    type: str
    """numpy type code of the value (of each item of a list): 'u1', 'f4', ..."""
    list_count: str | None
    """A list's count type, None for one value."""


class Element(NamedTuple):
    name: str
    records: int
    properties: list[Property]


def find(element: Element, name: str) -> int:
    """The position of the property ``name`` in ``element`` (-1: it has none)."""
    return next((j for j, p in enumerate(element.properties) if p.name == name), -1)


def label(name: str) -> str:
    """An element's name for a message (quoted, short, control characters escaped)."""
    return repr(name[:24])


def read_header(data: bytes) -> tuple[str, list[Element], int, int]:
    """(byte order: '<', '>', or '' for ascii; the elements; where the body starts; the
    header's lines)."""
    if not data.startswith(b"ply") or data[3:4] not in (b"\n", b"\r"):
        raise MeshFileError("not a PLY file: it begins with 'ply' on a line of its own")
    order: str | None = None
    elements: list[Element] = []
    start = 0
    number = 0
    while True:
        stop = data.find(b"\n", start)
        if stop < 0:
            raise MeshFileError("the PLY header has no end_header line")
        number += 1
        parts = data[start:stop].split()
        start = stop + 1
        where = f"header line {number}"
        if not parts or number == 1:
            continue
        word = parts[0]
        if word == b"end_header":
            break
        if word in (b"comment", b"obj_info"):
            continue
        if word == b"format":
            if len(parts) != 3 or parts[1] not in FORMATS or parts[2] not in (b"1.0", b"1"):
                raise MeshFileError(f"{where}: the format is ascii, binary_little_endian or binary_big_endian, "
                                    "version 1.0")  # fmt: skip
            order = FORMATS[parts[1]]
        elif word == b"element":
            if len(parts) != 3:
                raise MeshFileError(f"{where}: an element line is 'element NAME COUNT'")
            records = integer_of(parts[2], where)
            name = parts[1].decode("latin-1")
            if records < 0:
                raise MeshFileError(f"{where}: the {label(name)} element has {records} records")
            if any(e.name == name for e in elements):
                raise MeshFileError(f"{where}: a second {label(name)} element")
            elements.append(Element(name, records, []))
        elif word == b"property":
            if not elements:
                raise MeshFileError(f"{where}: a property before any element")
            elements[-1].properties.append(_property(parts, where))
        else:
            raise MeshFileError(f"{where}: {shown(word)} is not a PLY header line (format, element, property, "
                                "comment, obj_info, end_header)")  # fmt: skip
    if order is None:
        raise MeshFileError("the PLY header has no format line")
    return order, elements, start, number


def _property(parts: list[bytes], where: str) -> Property:
    """A ``property TYPE NAME`` or ``property list COUNT TYPE NAME`` line."""
    names = ", ".join(t.decode() for t in TYPES)
    if len(parts) == 5 and parts[1] == b"list":
        count, item = TYPES.get(parts[2]), TYPES.get(parts[3])
        if count is None or item is None or count[0] == "f":
            raise MeshFileError(f"{where}: a list property is 'property list COUNT TYPE NAME', COUNT an integer "
                                f"type (types: {names})")  # fmt: skip
        return Property(parts[4].decode("latin-1"), item, count)
    if len(parts) == 3 and parts[1] in TYPES:
        return Property(parts[2].decode("latin-1"), TYPES[parts[1]], None)
    raise MeshFileError(f"{where}: a property is 'property TYPE NAME' or 'property list COUNT TYPE NAME' "
                        f"(types: {names})")  # fmt: skip
