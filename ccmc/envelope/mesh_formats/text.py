"""What the text formats share: a file split into chunks of whole lines, the lines worth
reading found by a regular expression, number tokens converted by numpy together (the line of
each kept for a message), and the triangles of polygons (fans).

A text file is never all lines at once: a chunk is about :data:`LINES_CHUNK` bytes, and a
batch of tokens :data:`BATCH` numbers.
"""

from __future__ import annotations

import re
from array import array
from collections.abc import Callable, Iterator

import numpy as np

from ccmc.envelope.mesh_formats.base import MeshFileError

LINES_CHUNK = 1 << 20
"""A text file is split into lines about this many bytes at a time (bytes)."""
CONTENT = re.compile(rb"^[^\S\n]*(\S[^\n]*)", re.M)
"""A line with something on it: from its first non-blank character."""
BLANK = re.compile(rb"^[^\S\n]*$", re.M)
"""A line with nothing on it."""


def chunks(data: bytes, start: int = 0, end: re.Pattern[bytes] | None = None) -> Iterator[tuple[bytes, int]]:
    """(chunk, where it begins in ``data``) of ``data[start:]``, about :data:`LINES_CHUNK`
    bytes of whole lines each (ending after a line that ``end`` matches, when one follows soon)."""
    size = len(data)
    while start < size:
        cut = min(start + LINES_CHUNK, size)
        if end is not None and cut < size:
            found = end.search(data, cut, min(cut + LINES_CHUNK, size))
            if found is not None:
                cut = found.end()
        stop = data.find(b"\n", cut) if cut < size else -1
        stop = size if stop < 0 else stop + 1
        yield data[start:stop], start
        start = stop


def content_lines(chunk: bytes, base: int, content: re.Pattern[bytes] = CONTENT) -> Iterator[tuple[int, bytes]]:
    """(place: the byte where it begins, ``base`` + its offset in the chunk; the line from its
    first non-blank character) of each line of ``chunk`` that ``content`` matches; the others are
    skipped by the regular expression, not one by one."""
    for match in content.finditer(chunk):
        yield base + match.start(), match.group(1)


def lines_of(data: bytes, at: int, most: int) -> tuple[bytes, int]:
    """Up to ``most`` whole lines of ``data[at:]``, about :data:`LINES_CHUNK` bytes: the bytes
    and how many lines (0 at the end of the data)."""
    size = len(data)
    if at >= size:
        return b"", 0
    cut = min(at + LINES_CHUNK, size)
    stop = data.find(b"\n", cut) if cut < size else -1
    stop = size if stop < 0 else stop + 1
    window = data[at:stop]
    lines = window.count(b"\n") + (not window.endswith(b"\n"))
    if lines > most:
        rest = window.split(b"\n", most)[-1]
        window, lines = window[: len(window) - len(rest)], most
    return window, lines


def shown(token: bytes) -> str:
    """A token of a file for a message: short, quoted, control characters escaped."""
    text = token[:24].decode("utf-8", "replace")
    return repr(text + "..." if len(token) > 24 else text)


def integer_of(token: bytes, where: str) -> int:
    """A whole number of a file, or a :class:`MeshFileError` at ``where``."""
    try:
        return int(token)
    except ValueError:
        raise MeshFileError(f"{where}: {shown(token)} is not a whole number") from None


def whole(i: int) -> str:
    """A whole number of a file for a message (a long one cut short)."""
    return f"{i:,}" if abs(i) < 10**15 else shown(str(i).encode())


def too_many_vertices(max_faces: int) -> MeshFileError:
    """A file of more vertices than three for each triangle allowed."""
    return MeshFileError(f"more than {3 * max_faces:,} vertices (three for each triangle allowed): simplify the mesh")


BATCH = 1 << 17
"""Number tokens of a text file are converted by numpy this many at a time."""


def to_numbers(tokens: list[bytes], where: Callable[[int], str], integer: bool) -> np.ndarray:
    """The numbers of a text file's tokens, converted together; a token that is not one is a
    :class:`MeshFileError` at its place (``where``: a token's position to "line N")."""
    kind = np.int64 if integer else np.float64
    try:
        return np.array(tokens, dtype=kind)
    except (ValueError, OverflowError):
        pass  # found below, with its line
    for k, token in enumerate(tokens):
        try:
            np.array(token, dtype=kind)
        except ValueError:
            what = "a whole number" if integer else "a number"
            raise MeshFileError(f"{where(k)}: {shown(token)} is not {what}") from None
        except OverflowError:
            raise MeshFileError(f"{where(k)}: {shown(token)} is beyond any vertex number") from None
    raise MeshFileError(f"{where(0)}: numbers that cannot be read")  # numpy refused them all, but none alone


def line_text(number: int) -> str:
    """The place of a token given as its line's number, for a message."""
    return f"line {number}"


class Points:
    """A text file's vertices: three number tokens a line, converted together, or arrays.

    A token's place is what a message names: ``where(place)``, e.g. "line 12"."""

    def __init__(self, where: Callable[[int], str] = line_text) -> None:
        self.where = where
        self.tokens: list[bytes] = []
        self.places = array("q")
        self.parts: list[np.ndarray] = []
        self.count = 0

    def add(self, tokens: list[bytes], place: int) -> None:
        self.tokens += tokens
        self.places.append(place)
        self.count += 1
        if len(self.tokens) >= BATCH:
            self._convert()

    def add_array(self, values: np.ndarray) -> None:
        if self.tokens:
            self._convert()
        self.parts.append(values)
        self.count += len(values)

    def _convert(self) -> None:
        places, where = self.places, self.where
        self.parts.append(to_numbers(self.tokens, lambda k: where(places[k // 3]), integer=False).reshape(-1, 3))
        self.tokens, self.places = [], array("q")

    def vertices(self) -> np.ndarray:
        if self.tokens:
            self._convert()
        return np.concatenate(self.parts) if self.parts else np.zeros((0, 3))


class Faces:
    """A file's faces as triangles, in the file's order: polygons written as plain vertex
    numbers are collected as tokens and converted together (:meth:`add_tokens`), others are
    given one by one (:meth:`add`) or as arrays. Up to ``max_faces`` triangles are kept;
    beyond, the file is refused at once (``stop``: a file that does not count its faces) or at
    the end, with the count. Places: as in :class:`Points`."""

    def __init__(self, max_faces: int, stop: bool = False, first: int = 0,
                 where: Callable[[int], str] = line_text) -> None:  # fmt: skip
        self.max_faces = max_faces
        self.stop = stop
        self.first = first
        """The number of the first vertex: 1 in an OBJ, 0 in a PLY."""
        self.where = where
        self.count = 0
        self.parts: list[np.ndarray] = []
        self.polygons = array("q")  # the triangles of the polygons given one by one, not yet in parts
        self.tokens: list[bytes] = []
        self.sizes = array("q")
        self.places = array("q")
        self.lowest: tuple[int, int] = (2**63 - 1, 0)
        """The smallest vertex number among the tokens, and its place."""
        self.highest: tuple[int, int] = (-(2**63), 0)
        """The largest vertex number among the tokens, and its place."""

    def _counted(self, corners: int, place: int) -> bool:
        if corners < 3:
            raise MeshFileError(f"{self.where(place)}: a face needs three or more vertices, got {corners}")
        self.count += corners - 2
        if self.count <= self.max_faces:
            return True
        if self.stop:
            raise MeshFileError(f"more than {self.max_faces:,} triangles", faces=self.count, exact=False)
        return False

    def add(self, polygon: list[int], place: int) -> None:
        """A polygon's vertex indices (from 0, checked by the caller)."""
        if self._counted(len(polygon), place):
            if self.tokens:
                self._convert()
            fan(polygon, self.polygons)

    def add_tokens(self, tokens: list[bytes], place: int) -> None:
        """A polygon's vertex numbers (counted from :attr:`first`) as the file writes them."""
        if self._counted(len(tokens), place):
            if self.polygons:
                self._take_polygons()
            self.tokens += tokens
            self.sizes.append(len(tokens))
            self.places.append(place)
            if len(self.tokens) >= BATCH:
                self._convert()

    def add_triangles(self, triangles: np.ndarray) -> None:
        """Triangles (m, 3) of vertex indices from 0, checked by the caller."""
        self.count += len(triangles)
        if self.count > self.max_faces:
            if self.stop:
                raise MeshFileError(f"more than {self.max_faces:,} triangles", faces=self.count, exact=False)
            return
        if self.tokens:
            self._convert()
        if self.polygons:
            self._take_polygons()
        self.parts.append(triangles)

    def _take_polygons(self) -> None:
        self.parts.append(np.frombuffer(self.polygons, dtype=np.int64).reshape(-1, 3))
        self.polygons = array("q")

    def _convert(self) -> None:
        sizes = np.frombuffer(self.sizes, dtype=np.int64)
        ends = np.cumsum(sizes)
        places = self.places

        def place_of(k: int) -> int:
            return places[int(np.searchsorted(ends, k, side="right"))]

        numbers = to_numbers(self.tokens, lambda k: self.where(place_of(k)), integer=True)
        low, high = int(np.argmin(numbers)), int(np.argmax(numbers))
        if int(numbers[low]) < self.lowest[0]:
            self.lowest = (int(numbers[low]), place_of(low))
        if int(numbers[high]) > self.highest[0]:
            self.highest = (int(numbers[high]), place_of(high))
        self.parts.append(fans_of(numbers - self.first, sizes))
        self.tokens, self.sizes, self.places = [], array("q"), array("q")

    def triangles(self) -> np.ndarray:
        if self.count > self.max_faces:
            raise MeshFileError(f"{self.count:,} triangles", faces=self.count)
        if self.tokens:
            self._convert()
        if self.polygons:
            self._take_polygons()
        return np.concatenate(self.parts) if self.parts else np.zeros((0, 3), dtype=np.int64)


_NEWLINE = b"\n"


def line_counter(data: bytes) -> Callable[[int], str]:
    """The words "line N" for a byte of ``data`` (counted when a message needs it)."""

    def line(at: int) -> str:
        return f"line {data.count(_NEWLINE, 0, at) + 1}"

    return line


def fans_of(flat: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """The fans of triangles (first, k, k + 1) of polygons written one after the other in
    ``flat``, of ``sizes`` corners each: (sum(sizes - 2), 3)."""
    if (sizes == 3).all():
        return flat.reshape(-1, 3)
    per = sizes - 2
    starts = np.repeat(np.cumsum(sizes) - sizes, per)
    step = np.arange(int(per.sum())) - np.repeat(np.cumsum(per) - per, per)
    return np.stack([flat[starts], flat[starts + step + 1], flat[starts + step + 2]], axis=1)


def fan(polygon: list[int], out: array) -> None:
    """The triangles (first, k, k + 1) of a polygon's vertices, appended to ``out``."""
    first = polygon[0]
    for k in range(1, len(polygon) - 1):
        out.extend((first, polygon[k], polygon[k + 1]))
