"""Mesh regions' files: every bad file is a located SpecError that says how to fix it.

A task's ``region: {mesh: {file: ...}}`` names a file relative to the task file's folder. Each
case below writes a task beside (or away from) a mesh and loads it: the error must point at the
``file:`` key of the task (file:line:col) and say what is wrong with the mesh, when a controller
is made and when ``ccmc validate`` checks the task. A controller builds the region's query
structures (coal's hierarchy) when it is made; validate only reads and checks the file.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import pytest
from shipped import robot

import ccmc
from ccmc.envelope import mesh as mesh_module
from ccmc.errors import SpecError

pytest.importorskip("coal", reason="mesh regions need the mesh extra: pip install 'ccmc[mesh]'")

FILE_LINE = 11  # the line of `region: {mesh: {file: ...}}` in TASK (1-based)

TASK = """\
command: gaze
geometry:
  tip: {{frame: camera, point: [0, 0, 0], radius: 1 mm}}
objectives:
  - frame: gaze
    target: command
    weights: [H, H, H, L, L, H]
constraints:
  - kind: {keep}
    geometry: tip
    region: {{mesh: {{file: {file}{units}}}}}
    margin: 2 mm
"""


def tetrahedron(scale: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float) * scale + [0, 0, -300]
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return v, f


def binary_stl(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    out = bytearray(b"\0" * 80 + struct.pack("<I", len(faces)))
    for tri in faces:
        out += struct.pack("<3f", 0, 0, 0)
        for i in tri:
            out += struct.pack("<3f", *vertices[i])
        out += b"\0\0"
    return bytes(out)


def obj(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in vertices.tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces.tolist()]
    return ("\n".join(lines) + "\n").encode()


def load(folder: Path, file: str, keep: str = "out", units: str = "") -> ccmc.Controller:
    task = folder / "task.yaml"
    task.write_text(TASK.format(keep=f"keep-{keep}", file=file, units=f", units: {units}" if units else ""))
    return ccmc.Controller(robot("plrcm"), ccmc.load_task(task))


def refused(folder: Path, file: str, keep: str = "out", units: str = "") -> str:
    with pytest.raises(SpecError) as info:
        load(folder, file, keep, units)
    text = str(info.value)
    assert text.startswith(f"{folder / 'task.yaml'}:{FILE_LINE}:"), text
    assert "\n" not in text.strip(), text
    return text


def test_a_good_mesh_in_a_subfolder_loads(tmp_path: Path) -> None:
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "tet.stl").write_bytes(binary_stl(*tetrahedron()))
    ctrl = load(tmp_path, "meshes/tet.stl")
    assert len(ctrl.envelope_names) == 1


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("../outside.stl", "must be inside the task file's folder"),
        ("/etc/passwd.stl", "relative to the task file's folder, not absolute"),
        ("mesh.step", "a mesh file is .stl, .obj or .ply"),
        ("missing.stl", "missing.stl"),
    ],
)
def test_paths_that_are_not_a_mesh_of_the_folder(tmp_path: Path, name: str, message: str) -> None:
    (tmp_path.parent / "outside.stl").write_bytes(binary_stl(*tetrahedron()))
    assert message in refused(tmp_path, name)


def test_a_symlink_out_of_the_folder_is_refused(tmp_path: Path) -> None:
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "tet.stl").write_bytes(binary_stl(*tetrahedron()))
    task_folder = tmp_path / "task"
    task_folder.mkdir()
    os.symlink(elsewhere / "tet.stl", task_folder / "tet.stl")
    assert "leads out of it" in refused(task_folder, "tet.stl")


def test_special_files_are_refused_unread(tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "pipe.stl")  # reading it would block forever
    assert "pipe.stl" in refused(tmp_path, "pipe.stl")
    (tmp_path / "dir.stl").mkdir()
    assert "dir.stl" in refused(tmp_path, "dir.stl")


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "is empty: export the mesh again"),
        (b"solid nothing\nendsolid nothing\n", "no triangles"),
        (b"\x00\x01garbage" * 50, "tet.stl"),
    ],
)
def test_empty_and_broken_files(tmp_path: Path, content: bytes, message: str) -> None:
    (tmp_path / "tet.stl").write_bytes(content)
    assert message in refused(tmp_path, "tet.stl")


def test_non_finite_and_degenerate_meshes(tmp_path: Path) -> None:
    v, f = tetrahedron()
    bad = v.copy()
    bad[1, 0] = np.nan
    (tmp_path / "nan.obj").write_bytes(obj(bad, f))
    text = refused(tmp_path, "nan.obj")
    assert "not finite" in text or "nan.obj" in text
    flat = v.copy()
    flat[:, 2] = -300.0
    flat[:, 1] = 0.0  # every triangle on one line
    (tmp_path / "flat.obj").write_bytes(obj(flat, f))
    assert "flat.obj" in refused(tmp_path, "flat.obj")
    (tmp_path / "index.obj").write_bytes(obj(v, f) + b"f 1 2 99\n")  # a vertex it does not have
    assert "index.obj" in refused(tmp_path, "index.obj")


def test_a_non_manifold_mesh_says_how_to_repair_it(tmp_path: Path) -> None:
    v, f = tetrahedron()
    v = np.vstack([v, [[25, -40, -280]]])
    f = np.vstack([f, [[0, 1, 4]]])  # a third triangle on the edge 0-1
    (tmp_path / "fin.obj").write_bytes(obj(v, f))
    text = refused(tmp_path, "fin.obj")
    assert "not manifold" in text and "repair" in text


def test_a_keep_in_mesh_must_be_closed(tmp_path: Path) -> None:
    v, f = tetrahedron()
    (tmp_path / "open.obj").write_bytes(obj(v, f[:3]))  # one face missing
    load(tmp_path, "open.obj", keep="out")  # an open surface bounds a keep-out
    assert "closed (watertight)" in refused(tmp_path, "open.obj", keep="in")


def test_a_mesh_in_meters_says_to_give_its_units(tmp_path: Path) -> None:
    v, f = tetrahedron(scale=0.05)  # 50 mm written in meters
    v[:, 2] += 300 - 0.3
    (tmp_path / "tet.stl").write_bytes(binary_stl(v, f))
    assert "units: m" in refused(tmp_path, "tet.stl")
    ctrl = load(tmp_path, "tet.stl", units="m")
    assert len(ctrl.envelope_names) == 1


def test_huge_meshes_are_refused_with_the_limit_named(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    v, f = tetrahedron()
    (tmp_path / "tet.stl").write_bytes(binary_stl(v, f))
    monkeypatch.setattr(mesh_module, "MAX_MESH_FACES", 3)
    assert "MAX_MESH_FACES" in refused(tmp_path, "tet.stl")
    monkeypatch.setattr(mesh_module, "MAX_MESH_FACES", 10**6)
    monkeypatch.setattr(mesh_module, "MAX_MESH_BYTES", 100)
    text = refused(tmp_path, "tet.stl")
    assert "tet.stl" in text and ("larger" in text or "bytes" in text or "MB" in text)


def test_a_binary_stl_claiming_more_triangles_than_it_has(tmp_path: Path) -> None:
    data = bytearray(binary_stl(*tetrahedron()))
    data[80:84] = struct.pack("<I", 2**31)  # the header's count: far more than the file holds
    (tmp_path / "tet.stl").write_bytes(bytes(data))
    try:
        ctrl = load(tmp_path, "tet.stl")
    except SpecError as exc:
        assert str(exc).startswith(f"{tmp_path / 'task.yaml'}:{FILE_LINE}:")
    else:  # a reader that trusts the file's length instead of its header reads the 4 faces
        assert len(ctrl.envelope_names) == 1


def test_the_nearest_point_of_each_face_is_the_minimum_over_the_triangle() -> None:
    """closest_on_faces (the rows' compiled loop) against the triangle's definition: min over
    barycentric (u, v) >= 0, u + v <= 1 of |a + u (b - a) + v (c - a) - x|, solved by cvxpy."""
    import cvxpy as cp

    rng = np.random.default_rng(11)
    V = rng.normal(size=(60, 3)) * 20
    F = np.array([rng.choice(60, 3, replace=False) for _ in range(40)], dtype=np.int64)
    u, v = cp.Variable(), cp.Variable()
    a, ab, ac, x = (cp.Parameter(3) for _ in range(4))
    problem = cp.Problem(cp.Minimize(cp.sum_squares(a + u * ab + v * ac - x)), [u >= 0, v >= 0, u + v <= 1])
    out, dist = np.zeros((len(F), 3)), np.zeros(len(F))
    for trial in range(6):
        point = rng.normal(size=3) * (5 if trial % 2 else 40)
        mesh_module.closest_on_faces(V, F, np.arange(len(F)), point, out, dist)
        for k, (i, j, m) in enumerate(F):
            a.value, ab.value, ac.value, x.value = V[i], V[j] - V[i], V[m] - V[i], point
            problem.solve(solver=cp.CLARABEL)
            best = V[i] + float(u.value) * (V[j] - V[i]) + float(v.value) * (V[m] - V[i])
            assert np.linalg.norm(out[k] - point) == pytest.approx(np.linalg.norm(best - point), abs=1e-5)
            assert dist[k] == pytest.approx(np.linalg.norm(out[k] - point), abs=1e-12)


def ascii_ply(vertices: np.ndarray, faces: np.ndarray, header: str = "") -> bytes:
    head = f"ply\nformat ascii 1.0\n{header}element vertex {len(vertices)}\nproperty float x\nproperty float y\n"
    head += f"property float z\nelement face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    rows = [f"{x!r} {y!r} {z!r}" for x, y, z in vertices.tolist()] + [f"3 {a} {b} {c}" for a, b, c in faces.tolist()]
    return (head + "\n".join(rows) + "\n").encode()


def _bad_files() -> list[tuple[str, bytes, str]]:
    v, f = tetrahedron()
    stl = binary_stl(v, f)
    far = v.copy()
    far[0] = [2e9, 0, 0]
    return [
        ("short.stl", stl[:-60], "short.stl: truncated binary STL: 2 of 4 triangles"),
        ("long.stl", stl + b"\0" * 9, "long.stl: binary STL of 4 triangles (284 bytes) with 9 bytes more after them"),
        ("count.stl", stl[:80] + struct.pack("<I", 10**9) + stl[84:], "count.stl: truncated binary STL: 4 of 1,000,000,000 triangles"),
        ("ascii.stl", b"solid a\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n  endloop\n", "ascii.stl: line 6: a facet with 2 vertices; an STL facet is a triangle (3)"),
        ("words.stl", b"solid a\nfacet normal 0 0 1\nouter loop\nvertex 0 0 zero\n", "words.stl: line 4: 'zero' is not a number"),
        ("index.obj", obj(v, f) + b"f 1 2 40\n", "index.obj: line 9: a face names vertex 40, the file has 4"),
        ("back.obj", b"v 0 0 0\nf -1 -2 -3\n" + obj(v, f), "back.obj: line 2: a face names vertex -2, counted back from the 1 vertices before it"),
        ("line.obj", obj(v, f) + b"l 1 2\n", "line.obj: line 9: cannot read 'l' lines"),
        ("slash.obj", obj(v, f).replace(b"f 1 3 2", b"f 1/ 3 2"), "slash.obj: line 5: '1/' is not a face's vertex (i, i/t, i//n or i/t/n)"),
        ("header.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float128 x\nend_header\n", "header.ply: header line 4: a property is 'property TYPE NAME'"),
        ("ends.ply", ascii_ply(v, f)[:-8], "ends.ply: the file ends after 3 of its 4 'face' records"),
        ("names.ply", ascii_ply(v, f).replace(b"\n3 1 2 3\n", b"\n3 1 2 30\n"), "names.ply: line 17: a face names vertex 30, the file has 4 (numbered from 0)"),
        ("claims.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 3000000000\nproperty list uchar int vertex_indices\nend_header\n", "claims.ply has more than 2000000 triangles; at most 2000000 (ccmc.envelope.mesh.MAX_MESH_FACES): simplify it"),
        ("far.obj", obj(far, f), "far.obj has vertices more than 1e+09 mm from the origin (ccmc.limits.MAX_VALUE); check its units"),
        ("nan.stl", binary_stl(np.where(np.arange(12).reshape(4, 3) == 4, np.nan, v), f), "nan.stl has vertices that are not finite numbers"),
        ("flat.ply", ascii_ply(v * [1, 0, 0], f), "flat.ply: every triangle has zero area"),
        ("empty.obj", b"# nothing\n", "empty.obj has no triangles"),
    ]


BAD_FILES = _bad_files()


@pytest.mark.parametrize(("name", "content", "message"), BAD_FILES, ids=[n for n, _, _ in BAD_FILES])
def test_every_unreadable_mesh_is_a_located_error_for_the_controller_and_validate(
    tmp_path: Path, name: str, content: bytes, message: str
) -> None:
    from ccmc.validate import validate_paths

    (tmp_path / name).write_bytes(content)
    text = refused(tmp_path, name)
    assert f": constraints[0].region.mesh.file: {message}" in text, text
    (issue,) = validate_paths([tmp_path / "task.yaml"]).issues
    assert issue.line == FILE_LINE and issue.message.startswith(message), issue


def test_a_controller_builds_the_queries_when_it_is_made_and_validate_does_not(tmp_path: Path) -> None:
    from ccmc.validate import check_task

    (tmp_path / "tet.stl").write_bytes(binary_stl(*tetrahedron()))
    ctrl = load(tmp_path, "tet.stl")
    (region,) = {c.rows.region for c in ctrl.compiled.constraints if hasattr(c.rows, "region")}
    assert region.prepared  # built by compile_task: the first step does not build it
    loaded: dict[str, object] = {}
    assert check_task(ccmc.load_task(tmp_path / "task.yaml"), loaded) == []
    (checked,) = loaded.values()
    assert isinstance(checked, mesh_module.MeshRegion) and not checked.prepared
    assert checked.signed_distance((0.0, 0.0, 0.0)) == pytest.approx(region.signed_distance((0.0, 0.0, 0.0)))
    assert checked.prepared  # a query builds what it needs when nothing did


def test_without_coal_validate_and_a_controller_say_to_install_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from ccmc.validate import validate_paths

    (tmp_path / "tet.stl").write_bytes(binary_stl(*tetrahedron()))
    monkeypatch.setitem(sys.modules, "coal", None)  # import coal fails, find_spec finds none
    message = "mesh regions need coal: pip install 'ccmc[mesh]'"
    text = refused(tmp_path, "tet.stl")
    assert text.endswith(message), text
    issues = validate_paths([tmp_path / "task.yaml"]).issues
    assert [(i.line, i.message) for i in issues] == [(FILE_LINE, message)]
