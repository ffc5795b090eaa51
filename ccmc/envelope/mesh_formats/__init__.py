"""The readers behind :mod:`ccmc.envelope.mesh_file`: a module a format (:mod:`.stl`,
:mod:`.obj`, :mod:`.ply` with :mod:`.ply_header` and :mod:`.ply_binary`), what the text
formats share (:mod:`.text`), and what every reader gives (:mod:`.base`)."""

from ccmc.envelope.mesh_formats.base import MeshData, MeshFileError

__all__ = ["MeshData", "MeshFileError"]
