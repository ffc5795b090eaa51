"""ccmc's mesh file reader (ccmc.envelope.mesh_file) against trimesh, and on hostile files.

trimesh (in the test extra, not in ``ccmc[mesh]``) is the independent reference: every format
and variant below, read by both, gives the same triangles (as sets of their three corner
points, to 1e-9 of the file's units), and every file the test writes gives the triangles it
wrote (also the few that trimesh does not read: binary PLY lists of different lengths,
comments after values, negative OBJ indices between vertices). Then a seeded mutation fuzz: a
few hundred flipped, inserted, cut or renumbered versions of a file of each format, each
checked as ``ccmc validate`` checks a task's mesh region: the only outcomes are a clean pass or
located errors (file:line:col, one line each), never another exception or a numpy warning
(benchmarks/fuzz_meshes.py runs 10^4 of them with their times and memory); and a few bytes
that claim a billion triangles are refused without allocating for them.
"""

from __future__ import annotations

import contextlib
import io
import struct
import tracemalloc
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest
from shipped import ROOT

import ccmc
from ccmc.envelope import mesh_file
from ccmc.envelope.mesh_file import MeshFileError, merge_vertices, read_mesh
from ccmc.envelope.mesh_formats import obj as obj_format
from ccmc.envelope.mesh_formats import ply as ply_format
from ccmc.envelope.mesh_formats import text as text_format
from ccmc.validate import check_task

trimesh = pytest.importorskip("trimesh", reason="trimesh is the reference reader (the test extra)")

MESHES = ROOT / "tasks" / "meshes"
LIMIT = 2_000_000


# -- meshes and writers ----------------------------------------------------------------------------


def tetrahedron() -> tuple[np.ndarray, list[list[int]]]:
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float) * 50.0 + [0, 0, -300]
    return v, [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]


def cube() -> tuple[np.ndarray, list[list[int]]]:
    """A 40 mm cube of six quads (outward)."""
    v = np.array([[x, y, z] for x in (0, 40) for y in (0, 40) for z in (0, 40)], dtype=float) - 20.0
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    return v, quads


def ball() -> tuple[np.ndarray, list[list[int]]]:
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=30.0)
    return np.asarray(sphere.vertices) + np.array([1.25, -2.5, 3.0]), np.asarray(sphere.faces).tolist()


def fan(polygons: list[list[int]]) -> list[list[int]]:
    return [[p[0], p[k], p[k + 1]] for p in polygons for k in range(1, len(p) - 1)]


def binary_stl(v: np.ndarray, polygons: list[list[int]], header: bytes = b"") -> bytes:
    faces = fan(polygons)
    out = bytearray(header.ljust(80, b" ")[:80] + struct.pack("<I", len(faces)))
    for tri in faces:
        out += struct.pack("<3f", 0, 0, 0) + b"".join(struct.pack("<3f", *v[i]) for i in tri) + b"\0\0"
    return bytes(out)


def ascii_stl(v: np.ndarray, polygons: list[list[int]], solids: int = 1) -> bytes:
    faces = fan(polygons)
    pts = np.asarray(v, dtype=float).tolist()
    lines = []
    for s in range(solids):
        lines.append(f"solid part{s}")
        for tri in faces[s::solids]:
            lines += ["  facet normal 0 0 0", "    outer loop"]
            lines += [f"      vertex {pts[i][0]!r} {pts[i][1]!r} {pts[i][2]!r}" for i in tri]
            lines += ["    endloop", "  endfacet"]
        lines.append(f"endsolid part{s}")
    return ("\r\n".join(lines) + "\r\n").encode()


def obj(v: np.ndarray, polygons: list[list[int]], style: str = "plain") -> bytes:
    """An OBJ; ``style``: plain (``f i j k``); i/t/n, i//n or i/t (with vt and vn lines);
    negative (the faces after the vertices, counted back from the last); relative (each face's
    vertices just before it, counted back); decorated (o, g, s, usemtl, mtllib, comments, blank
    lines, a weight after each vertex); commented (a comment after each vertex and face)."""
    pts = np.asarray(v, dtype=float).tolist()
    lines = ["# written by the test", ""]
    if style == "relative":
        for p in polygons:
            lines += [f"v {pts[i][0]!r} {pts[i][1]!r} {pts[i][2]!r}" for i in p]
            lines.append("f " + " ".join(str(k - len(p)) for k in range(len(p))))
        return ("\n".join(lines) + "\n").encode()
    after = {"decorated": " 1.0", "commented": "  # a vertex"}.get(style, "")
    if style == "decorated":
        lines += ["mtllib nowhere.mtl", "o thing", "g part"]
    lines += [f"v {x!r} {y!r} {z!r}{after}" for x, y, z in pts]
    if style == "decorated":
        lines += ["", "usemtl skin", "s 1", "s off"]
    forms = {"i/t/n": "{i}/2/1", "i//n": "{i}//2", "i/t": "{i}/1"}
    if style in forms:
        lines += ["vt 0.5 0.5", "vt 0.25 0.75", "vn 0 0 1", "vn 0 1 0"]
    form = forms.get(style, "{i}")
    for p in polygons:
        numbers = [i - len(pts) if style == "negative" else i + 1 for i in p]
        lines.append(
            "f " + " ".join(form.format(i=i) for i in numbers) + ("  # a face" if style == "commented" else "")
        )
    return ("\n".join(lines) + "\n").encode()


EXTRAS = frozenset({"vertex", "element", "element-list", "flags", "texcoord"})
"""What :func:`ply` may add: more vertex properties (a double before x, normals, colours, a
short), an element before the faces (with a list), a flag before each face's list and a
texture-coordinate list after it."""


def ply(v: np.ndarray, polygons: list[list[int]], fmt: str = "ascii", extras: frozenset[str] = frozenset(),
        index_name: str = "vertex_indices", count_type: str = "uchar", index_type: str = "int") -> bytes:  # fmt: skip
    """A PLY of format ``fmt`` (ascii, binary_little_endian, binary_big_endian) with ``extras``."""
    codes = {"char": "b", "uchar": "B", "short": "h", "ushort": "H", "int": "i", "uint": "I",
             "float": "f", "double": "d", "int8": "b", "uint8": "B", "int16": "h", "uint16": "H",
             "int32": "i", "uint32": "I", "float32": "f", "float64": "d"}  # fmt: skip
    pts = np.asarray(v, dtype=float).tolist()
    vertex_props = [("float", "x"), ("float", "y"), ("float", "z")]
    if "vertex" in extras:
        vertex_props = [("double", "quality"), ("double", "x"), ("double", "y"), ("double", "z"),
                        ("float32", "nx"), ("float32", "ny"), ("float32", "nz"),
                        ("uint8", "red"), ("uint8", "green"), ("uint8", "blue"), ("short", "label")]  # fmt: skip
    camera_props = [("float32", "view_px"), ("char", "c")]
    if "element-list" in extras:
        camera_props.insert(1, ("list uint8 ushort", "path"))
    cameras = [{"view_px": 1.5, "path": [3, 1, 4], "c": -1}, {"view_px": 2.5, "path": [], "c": 2}]
    face_props = [(f"list {count_type} {index_type}", "indices")]
    if "flags" in extras:
        face_props.insert(0, ("int", "flags"))
    if "texcoord" in extras:
        face_props.append(("list uchar float", "texcoord"))
    head = ["ply", f"format {fmt} 1.0", "comment written by the test", "obj_info nothing", f"element vertex {len(v)}"]
    head += [f"property {t} {n}" for t, n in vertex_props]
    if "element" in extras or "element-list" in extras:
        head.append(f"element camera {len(cameras)}")
        head += [f"property {t} {n}" for t, n in camera_props]
    head.append(f"element face {len(polygons)}")
    head += [f"property {t} {index_name if n == 'indices' else n}" for t, n in face_props]
    text = "\n".join([*head, "end_header"]) + "\n"
    records: list[list[tuple[str, object]]] = []  # (type, value) of each record, in order
    for x, y, z in pts:
        values = {"quality": 0.5, "x": x, "y": y, "z": z, "nx": 0.0, "ny": 1.0, "nz": 0.0, "red": 255, "green": 7,
                  "blue": 0, "label": -3}  # fmt: skip
        records.append([(t, values[n]) for t, n in vertex_props])
    if "element" in extras or "element-list" in extras:
        records += [[(t, c[n]) for t, n in camera_props] for c in cameras]
    for j, p in enumerate(polygons):
        values = {"flags": j, "indices": p, "texcoord": [0.25] * (2 * len(p))}
        records.append([(t, values[n]) for t, n in face_props])
    if fmt == "ascii":
        rows = []
        for record in records:
            row: list[str] = []
            for _, value in record:
                if isinstance(value, list):
                    row += [str(len(value)), *(repr(x) if isinstance(x, float) else str(x) for x in value)]
                else:
                    row.append(repr(value) if isinstance(value, float) else str(value))
            rows.append(" ".join(row))
        return (text + "\n".join(rows) + "\n").encode()
    e = "<" if fmt == "binary_little_endian" else ">"
    body = bytearray()
    for record in records:
        for t, value in record:
            if isinstance(value, list):
                _, count, item = t.split()
                body += struct.pack(e + codes[count], len(value)) + struct.pack(f"{e}{len(value)}{codes[item]}", *value)
            else:
                body += struct.pack(e + codes[t], value)
    return text.encode() + bytes(body)


def corners(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Each triangle as its three corner points sorted (9 numbers), the rows sorted."""
    rows = sorted(
        tuple(sorted(map(tuple, tri))) for tri in np.asarray(vertices, dtype=float)[np.asarray(faces)].tolist()
    )
    return np.array(rows, dtype=float).reshape(-1, 9)


def ccmc_corners(data: bytes, kind: str) -> np.ndarray:
    mesh = read_mesh(data, kind, LIMIT)
    return corners(*merge_vertices(*mesh))


def trimesh_corners(data: bytes, kind: str) -> np.ndarray:
    loaded = trimesh.load(io.BytesIO(data), file_type=kind, force="mesh", process=True)
    return corners(loaded.vertices, loaded.faces)


# -- the same triangles as trimesh -------------------------------------------------------------------


class Variant(NamedTuple):
    name: str
    kind: str
    data: bytes
    truth: np.ndarray | None
    """The triangles written (corners), None for a file the test did not write."""
    reference: bool = True
    """Whether trimesh reads it (it does not read binary PLY lists of different lengths, an OBJ's
    comment after a vertex, or negative indices between vertices)."""


def _truth(v: np.ndarray, polygons: list[list[int]], single: bool) -> np.ndarray:
    """The corners of the triangles written, as a file of float32 (``single``) or text holds them."""
    stored = np.asarray(v, dtype=np.float32).astype(float) if single else np.asarray(v, dtype=float)
    return corners(stored, np.array(fan(polygons)))


def variants() -> list[Variant]:
    out = [Variant(f"shipped {p.name}", "stl", p.read_bytes(), None) for p in sorted(MESHES.glob("*.stl"))]
    organ = trimesh.load(MESHES / "organ.stl", force="mesh")
    out.append(Variant("organ OBJ written by trimesh", "obj", organ.export(file_type="obj").encode(), None))
    out.append(Variant("organ PLY written by trimesh", "ply", organ.export(file_type="ply"), None))
    for name, (v, polygons) in {"tetrahedron": tetrahedron(), "cube": cube(), "ball": ball()}.items():
        tris = fan(polygons)
        exact, single = _truth(v, polygons, False), _truth(v, polygons, True)
        out += [
            Variant(f"{name} binary STL", "stl", binary_stl(v, polygons), single),
            Variant(f"{name} binary STL whose header begins with solid", "stl",
                    binary_stl(v, polygons, b"solid made by x"), single),
            Variant(f"{name} ASCII STL", "stl", ascii_stl(v, polygons), exact),
            Variant(f"{name} ASCII STL of three solids", "stl", ascii_stl(v, polygons, solids=3), exact),
            Variant(f"{name} OBJ", "obj", obj(v, polygons), exact),
            Variant(f"{name} OBJ of triangles", "obj", obj(v, tris), exact),
            Variant(f"{name} OBJ negative indices", "obj", obj(v, polygons, "negative"), exact),
            Variant(f"{name} OBJ negative indices between vertices", "obj", obj(v, polygons, "relative"), exact,
                    reference=False),
            Variant(f"{name} OBJ o g s usemtl mtllib, weights", "obj", obj(v, polygons, "decorated"), exact),
            Variant(f"{name} OBJ comments after values", "obj", obj(v, polygons, "commented"), exact, reference=False),
        ]  # fmt: skip
        for form in ("i/t/n", "i//n", "i/t"):
            out.append(Variant(f"{name} OBJ {form}", "obj", obj(v, polygons, form), exact))
        for fmt in ("ascii", "binary_little_endian", "binary_big_endian"):
            binary = fmt != "ascii"
            out += [
                Variant(f"{name} PLY {fmt}", "ply", ply(v, polygons, fmt), single),
                Variant(f"{name} PLY {fmt} of triangles", "ply", ply(v, tris, fmt), single),
                Variant(f"{name} PLY {fmt} with more elements and properties", "ply",
                        ply(v, polygons, fmt, EXTRAS - {"element-list"} if binary else EXTRAS), exact),
                Variant(f"{name} PLY {fmt} with an element of lists", "ply", ply(v, polygons, fmt, EXTRAS), exact,
                        reference=not binary),
                Variant(f"{name} PLY {fmt} vertex_index, uint8 / uint32", "ply",
                        ply(v, polygons, fmt, index_name="vertex_index", count_type="uint8", index_type="uint32"),
                        single),
                Variant(f"{name} PLY {fmt} ushort / short", "ply",
                        ply(v, tris, fmt, count_type="ushort", index_type="short"), single),
                Variant(f"{name} PLY {fmt} char / uint16", "ply",
                        ply(v, polygons, fmt, count_type="char", index_type="uint16"), single),
            ]  # fmt: skip
    v, quads = cube()
    mixed = [*fan(quads[:3]), *quads[3:]]  # triangles and quads: faces of different lengths
    exact, single = _truth(v, mixed, False), _truth(v, mixed, True)
    out.append(Variant("cube OBJ of triangles and quads", "obj", obj(v, mixed), exact))
    for fmt in ("ascii", "binary_little_endian", "binary_big_endian"):
        out.append(Variant(f"cube PLY {fmt} of triangles and quads", "ply", ply(v, mixed, fmt), single,
                           reference=fmt == "ascii"))  # fmt: skip
        out.append(Variant(f"cube PLY {fmt} of triangles and quads, more properties", "ply",
                           ply(v, mixed, fmt, EXTRAS), exact, reference=False))  # fmt: skip
    return out


VARIANTS = variants()


@pytest.mark.parametrize("variant", [v for v in VARIANTS if v.reference], ids=lambda v: v.name)
def test_every_format_gives_the_triangles_trimesh_reads(variant: Variant) -> None:
    ours, theirs = ccmc_corners(variant.data, variant.kind), trimesh_corners(variant.data, variant.kind)
    assert ours.shape == theirs.shape and len(ours) > 0
    assert np.allclose(ours, theirs, rtol=0, atol=1e-9)


@pytest.mark.parametrize("variant", [v for v in VARIANTS if v.truth is not None], ids=lambda v: v.name)
def test_every_format_gives_the_triangles_written(variant: Variant) -> None:
    assert variant.truth is not None
    ours = ccmc_corners(variant.data, variant.kind)
    assert ours.shape == variant.truth.shape
    assert np.allclose(ours, variant.truth, rtol=0, atol=1e-9)


def test_merged_vertices_are_trimesh_s_merged_vertices() -> None:
    """The shipped STLs merged: the same vertices, in the same order, and the same faces."""
    for path in sorted(MESHES.glob("*.stl")):
        vertices, faces = read_mesh(path.read_bytes(), "stl", LIMIT)
        merged = merge_vertices(vertices, faces)
        reference = trimesh.Trimesh(vertices, faces, process=True, validate=False)
        assert np.array_equal(merged.vertices, reference.vertices) and np.array_equal(merged.faces, reference.faces)
        assert merged.vertices.dtype == np.float64 and merged.faces.dtype == np.int64


def test_merging_rounds_to_1e_8_and_drops_unused_vertices() -> None:
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1 + 4e-9, 0, 0], [0, 1 + 2e-8, 0], [9, 9, 9]], dtype=float)
    merged = merge_vertices(v, np.array([[0, 1, 2], [0, 3, 4]]))
    assert merged.vertices.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 1 + 2e-8, 0]]
    assert merged.faces.tolist() == [[0, 1, 2], [0, 1, 3]]


# -- what the reader refuses -----------------------------------------------------------------------


def _error(data: bytes, kind: str, max_faces: int = LIMIT) -> MeshFileError:
    with pytest.raises(MeshFileError) as info:
        read_mesh(data, kind, max_faces)
    assert "\n" not in info.value.message
    return info.value


@pytest.mark.parametrize(
    ("kind", "data", "message"),
    [
        ("stl", binary_stl(*tetrahedron())[:-60], "truncated binary STL: 2 of 4 triangles"),
        ("stl", binary_stl(*tetrahedron()) + b"\0" * 7, "binary STL of 4 triangles (284 bytes) with 7 bytes more"),
        ("stl", b"\x00\x01" * 20, "not an STL file: 40 bytes"),
        (
            "stl",
            b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nendloop\n",
            "line 6: a facet with 2 vertices",
        ),
        ("stl", b"solid x\nvertex 0 0 0\nvertex 1 0 0\nendsolid\n", "this one has 2"),
        ("stl", b"solid x\nvertex 0 0 zero\n", "line 2: 'zero' is not a number"),
        ("stl", b"solid x\nvertex 0 0\n", "line 2: a vertex line has three numbers"),
        ("stl", b"solid x\nfacet normal 0 0 1\nbogus line\n", "line 3: 'bogus' is not a line of an ASCII STL"),
        ("obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 40\n", "line 4: a face names vertex 40, the file has 3"),
        ("obj", b"v 0 0 0\nf -1 -2 -3\nv 1 0 0\n", "line 2: a face names vertex -2, counted back from the 1 vertices"),
        (
            "obj",
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n",
            "line 4: a face names vertex 0; an OBJ counts vertices from 1",
        ),
        ("obj", b"v 0 0 0\nv 1 0 0\nf 1 2\n", "line 3: a face needs three or more vertices, got 2"),
        ("obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/ 2 3\n", "line 4: '1/' is not a face's vertex"),
        ("obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/2/3/4 2 3\n", "'1/2/3/4' is not a face's vertex"),
        ("obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\n", "line 4: cannot read 'l' lines"),
        ("obj", b"v 0 0 0\ncurv 0 1 1 2\n", "cannot read 'curv' lines"),
        ("obj", b"v 0 0\n", "line 1: a vertex is 'v x y z'"),
        ("obj", b"v 0 0 1e\n", "line 1: '1e' is not a number"),
        ("obj", b"v 0 0 1\nf 1 x 1\n", "line 2: 'x' is not a whole number"),
        (
            "obj",
            b"v 0 0 1\nf 1 1 " + b"9" * 40 + b"\n",
            "a face names vertex '999999999999999999999999...'; a mesh has at most 6,000,000 vertices",
        ),
        ("ply", b"PLY\n", "not a PLY file"),
        ("ply", b"ply\nformat ascii 1.0\nelement vertex 3\n", "no end_header line"),
        ("ply", b"ply\nformat ascii 2.0\nend_header\n", "header line 2: the format is ascii, binary_little_endian"),
        ("ply", b"ply\nelement vertex 0\nend_header\n", "no format line"),
        (
            "ply",
            b"ply\nformat ascii 1.0\nproperty float x\nend_header\n",
            "header line 3: a property before any element",
        ),
        (
            "ply",
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n",
            "header line 4: a property is 'property TYPE NAME'",
        ),
        (
            "ply",
            b"ply\nformat ascii 1.0\nelement face 1\nproperty list float int vertex_indices\nend_header\n",
            "COUNT an integer type",
        ),
        (
            "ply",
            b"ply\nformat ascii 1.0\nelement vertex -1\nend_header\n",
            "header line 3: the 'vertex' element has -1 records",
        ),
        (
            "ply",
            b"ply\nformat ascii 1.0\nelement vertex 1\nelement vertex 1\nend_header\n",
            "header line 4: a second 'vertex' element",
        ),
        ("ply", b"ply\nformat ascii 1.0\nbogus\nend_header\n", "header line 3: 'bogus' is not a PLY header line"),
        (
            "ply",
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n",
            "the vertex element has no 'z' value",
        ),
        (
            "ply",
            b"ply\nformat ascii 1.0\nelement face 1\nproperty int flags\nend_header\n",
            "the face element has no vertex_indices list",
        ),
        (
            "ply",
            b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar float vertex_indices\nend_header\n",
            "vertex indices are floating-point",
        ),
        (
            "ply",
            b"ply\nformat ascii 1.0\nelement tristrips 1\nproperty list int int vertex_indices\nend_header\n",
            "'tristrips' element is not read",
        ),
        ("ply", ply(*tetrahedron()).rstrip(b"\n").rsplit(b"\n", 1)[0], "the file ends after 3 of its 4 'face' records"),
        ("ply", ply(*tetrahedron())[:-4], "line 19: a list of '3' items with 1 values after its count"),
        (
            "ply",
            ply(*tetrahedron()).replace(b"\n3 0 2 1\n", b"\n3 0 2 1 7\n"),
            "1 values more than a 'face' record has",
        ),
        ("ply", ply(*tetrahedron()).replace(b"\n3 0 2 1\n", b"\n3 0 2\n"), "a list of '3' items with 2 values"),
        (
            "ply",
            ply(*tetrahedron()).replace(b"\n3 0 2 1\n", b"\n2 0 2\n"),
            "a face needs three or more vertices, got 2",
        ),
        (
            "ply",
            ply(*tetrahedron()).replace(b"\n3 0 2 1\n", b"\n3 0 2 9\n"),
            "a face names vertex 9, the file has 4 (numbered from 0)",
        ),
        ("ply", ply(*tetrahedron()).replace(b"-300.0", b"low", 1), "'low' is not a number"),
        (
            "ply",
            ply(*tetrahedron(), "binary_little_endian")[:-10],
            "truncated binary PLY: 'face' record 3 of 4 has a list of 3 items past",
        ),
        (
            "ply",
            ply(*tetrahedron(), "binary_little_endian")[:-50],
            "truncated binary PLY: at most 2 of 4 'face' records",
        ),
        (
            "ply",
            ply(*cube(), "binary_big_endian", EXTRAS)[:-30],
            "truncated binary PLY: 'face' record 5 of 6 has a list of 8 items",
        ),
        (
            "ply",
            ply(*cube(), "binary_big_endian", EXTRAS)[:-52],
            "truncated binary PLY: it ends in 'face' record 5 of 6",
        ),
    ],
)
def test_what_the_reader_refuses_it_says_where(kind: str, data: bytes, message: str) -> None:
    assert message in _error(data, kind).message


def test_more_triangles_than_allowed_are_counted_or_refused_at_the_limit() -> None:
    """Binary files and PLY files (whose header counts the faces) say how many triangles they
    have; a text file without counts is not read past the limit."""
    v, quads = cube()
    for kind, data in [("stl", binary_stl(v, quads)), ("ply", ply(v, quads)), ("ply", ply(v, quads, "binary_little_endian")),
                       ("ply", ply(v, [*fan(quads[:1]), *quads[1:]], "binary_big_endian", EXTRAS))]:  # fmt: skip
        error = _error(data, kind, max_faces=7)
        assert (error.faces, error.exact) == (12, True), kind
    for kind, data in [("stl", ascii_stl(v, quads)), ("obj", obj(v, quads)), ("obj", obj(v, quads, "commented"))]:
        error = _error(data, kind, max_faces=7)
        assert error.faces is not None and error.faces > 7, kind
        assert (error.exact, error.message) == (False, "more than 7 triangles"), kind
    error = _error(ply(*tetrahedron(), "binary_little_endian"), "ply", max_faces=3)
    assert (error.faces, error.exact) == (4, False)  # the header's count of faces: at least 4 triangles


@pytest.mark.parametrize(
    ("kind", "data"),
    [
        ("stl", b"\0" * 80 + struct.pack("<I", 10**9) + b"\0" * 16),
        ("stl", b"solid " + b"x" * 74 + struct.pack("<I", 10**9) + b"\0" * 16),
        (
            "ply",
            b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            b"property float z\nelement face 1000000000\nproperty list uchar int vertex_indices\nend_header\n",
        ),
        (
            "ply",
            b"ply\nformat binary_big_endian 1.0\nelement vertex 1999999\nproperty double x\nproperty double y\n"
            b"property double z\nend_header\n" + b"\0" * 40,
        ),
        (
            "ply",
            b"ply\nformat binary_little_endian 1.0\nelement junk 4000000000\nproperty list uchar int i\nend_header\n\3",
        ),
        (
            "ply",
            b"ply\nformat ascii 1.0\nelement vertex 1999999\nproperty float x\nproperty float y\n"
            b"property float z\nelement face 1999999\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n",
        ),
        ("ply", b"ply\nformat ascii 1.0\nelement nothing 999999999999\nend_header\n"),
    ],
)
def test_a_count_in_a_header_is_not_trusted(kind: str, data: bytes) -> None:
    """A hundred bytes that claim a billion triangles (or two million): refused, or read as what
    they hold, without allocating for the claim."""
    tracemalloc.start()
    with contextlib.suppress(MeshFileError):
        read_mesh(data, kind, LIMIT)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 1_000_000, peak


# -- the fuzz: mutated files are a located error or a mesh ------------------------------------------

TASK = """\
command: gaze
geometry:
  tip: {{frame: camera, point: [0, 0, 0], radius: 1 mm}}
objectives:
  - frame: gaze
    target: command
    weights: [H, H, H, L, L, H]
constraints:
  - kind: keep-out
    geometry: tip
    region: {{mesh: {{file: {file}}}}}
"""
FILE_LINE = 11


def _mutations(data: bytes, rng: np.random.Generator, count: int) -> list[bytes]:
    """Seeded mutations of a file: bytes flipped, inserted, deleted, a cut, a chunk repeated,
    digits changed, a large number written over a count."""
    out = []
    for _ in range(count):
        b = bytearray(data)
        for _ in range(int(rng.integers(1, 4))):
            kind = int(rng.integers(0, 7))
            at = int(rng.integers(0, max(len(b), 1)))
            if kind == 0 and b:
                b[at] = int(rng.integers(0, 256))
            elif kind == 1:
                b[at:at] = bytes(rng.integers(0, 256, int(rng.integers(1, 9)), dtype=np.uint8))
            elif kind == 2:
                del b[at : at + int(rng.integers(1, 17))]
            elif kind == 3:
                b = b[:at]
            elif kind == 4:
                b[at:at] = b[at : at + int(rng.integers(1, 64))]
            elif kind == 5:
                digits = [i for i, c in enumerate(b) if 48 <= c <= 57]
                if digits:
                    b[digits[int(rng.integers(0, len(digits)))]] = int(rng.integers(48, 58))
            else:
                b[at:at] = str(int(rng.choice([0, -1, 2**31, 2**32 - 1, 10**9, 10**30]))).encode()
        out.append(bytes(b))
    return out


FUZZED = [
    ("stl", binary_stl(*tetrahedron())),
    ("stl", ascii_stl(*cube())),
    ("obj", obj(*cube(), "i/t/n")),
    ("obj", obj(*tetrahedron(), "relative")),
    ("ply", ply(*cube(), "ascii", extras=EXTRAS)),
    ("ply", ply(*cube(), "binary_little_endian", extras=EXTRAS)),
    ("ply", ply(*tetrahedron(), "binary_big_endian")),
]


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize(("kind", "data"), FUZZED, ids=[f"{k}-{i}" for i, (k, _) in enumerate(FUZZED)])
def test_mutated_files_are_a_located_error_or_a_mesh(tmp_path: Path, kind: str, data: bytes) -> None:
    pytest.importorskip("coal", reason="mesh regions need the mesh extra: pip install 'ccmc[mesh]'")
    rng = np.random.default_rng(len(data))
    (tmp_path / "task.yaml").write_text(TASK.format(file=f"m.{kind}"))
    task = ccmc.load_task(tmp_path / "task.yaml")
    mesh = tmp_path / f"m.{kind}"
    outcomes = {"ok": 0, "refused": 0}
    for mutated in _mutations(data, rng, 150):
        mesh.write_bytes(mutated)
        issues = check_task(task)
        for issue in issues:
            assert (issue.file, issue.line) == (str(tmp_path / "task.yaml"), FILE_LINE), str(issue)
            assert "\n" not in str(issue), str(issue)
        outcomes["refused" if issues else "ok"] += 1
    assert outcomes["refused"] > 0  # (benchmarks/fuzz_meshes.py: 10^4 of them, with times and memory)


def test_the_reader_opens_no_other_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    opened: list[str] = []
    monkeypatch.setattr("builtins.open", lambda *a, **k: opened.append(str(a[0])))
    data = b"mtllib " + str(tmp_path / "x.mtl").encode() + b"\n" + obj(*tetrahedron())
    read_mesh(data, "obj", LIMIT)
    assert opened == []
    assert mesh_file.__all__ == ["MeshData", "MeshFileError", "merge_vertices", "read_mesh"]


def test_the_numpy_paths_read_what_the_line_by_line_paths_read(monkeypatch: pytest.MonkeyPatch) -> None:
    """Text files are read a chunk (OBJ) or a window of records (PLY) at a time with numpy when
    their lines have one shape; line by line (the path that says where an error is) otherwise.
    Both give the same mesh."""
    texts = [v for v in VARIANTS if v.kind in ("obj", "ply") and not v.data.startswith(b"ply\nformat binary")]
    at_once = {v.name: read_mesh(v.data, v.kind, LIMIT) for v in texts}
    monkeypatch.setattr(obj_format, "_at_once", lambda *args: None)
    monkeypatch.setattr(ply_format, "_points_at_once", lambda *args: False)
    monkeypatch.setattr(ply_format, "_faces_at_once", lambda *args: False)
    for v in texts:
        by_line = read_mesh(v.data, v.kind, LIMIT)
        assert np.array_equal(by_line.vertices, at_once[v.name].vertices), v.name
        assert np.array_equal(by_line.faces, at_once[v.name].faces), v.name


@pytest.mark.parametrize("chunk", [1, 37, 200])
def test_where_a_text_file_is_cut_into_chunks_changes_nothing(monkeypatch: pytest.MonkeyPatch, chunk: int) -> None:
    texts = [v for v in VARIANTS if not v.data.startswith((b"ply\nformat binary", b"\0")) and b"\0" not in v.data[:84]]
    whole = {v.name: read_mesh(v.data, v.kind, LIMIT) for v in texts}
    monkeypatch.setattr(text_format, "LINES_CHUNK", chunk)
    for v in texts:
        cut = read_mesh(v.data, v.kind, LIMIT)
        assert np.array_equal(cut.vertices, whole[v.name].vertices), v.name
        assert np.array_equal(cut.faces, whole[v.name].faces), v.name
    for kind, data, message in [("obj", b"v 0 0 0\n" * 40 + b"f 1 2 3\n" * 40 + b"f 1 2 99\n", "line 81: a face names vertex 99"),
                                ("stl", ascii_stl(*cube()).replace(b"vertex 20.0 20.0 20.0", b"vertex 20 x 20", 1), "'x' is not a number"),
                                ("ply", ply(*cube()).replace(b"\n4 0 2 6 4\n", b"\n4 0 2 6 44\n"), "line 24: a face names vertex 44")]:  # fmt: skip
        assert message in _error(data, kind).message
