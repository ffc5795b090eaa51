"""What every mesh reader gives: the mesh as read, or the error that says where and why."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class MeshFileError(Exception):
    """A mesh file that cannot be read; ``message`` says where and why, for the user.

    ``faces``: when the file has more triangles than the reader was allowed, how many
    (``exact``), or how many at least (a text file is not read past the limit; a PLY header's
    face count); else None."""

    def __init__(self, message: str, faces: int | None = None, exact: bool = True) -> None:
        super().__init__(message)
        self.message = message
        self.faces = faces
        self.exact = exact


class MeshData(NamedTuple):
    """A mesh as read: vertices (n, 3) float64 in the file's units, triangles (m, 3) int64
    indices into them."""

    vertices: np.ndarray
    faces: np.ndarray
