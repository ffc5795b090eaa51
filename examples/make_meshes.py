"""Write the meshes the shipped envelope tasks use (tasks/meshes/), reproducibly.

* ``organ.stl``: an organ-like surface (an open height field, normals up) under the PLRCM's
  laparoscope: a 160 x 110 mm patch 8 mm below the camera tip's path of translate-gaze, with a
  smooth bump that rises above that path, and shallow ripples. tasks/envelope-organ.yaml keeps
  the tip 2 mm above it.
* ``cavity.stl``: an abdominal-cavity dome under the port of robots/panda-laparoscope.yaml (a
  closed half-ellipsoid, 300 x 240 mm wide, 200 mm deep, its flat top 5 mm under the port).
  tasks/envelope-cavity.yaml keeps the shaft's distal 100 mm inside it.

    .venv/bin/python examples/make_meshes.py        # needs trimesh: pip install trimesh

(trimesh builds and writes the meshes here; ccmc reads them with its own reader.)
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import trimesh

OUT = Path(__file__).resolve().parent.parent / "tasks" / "meshes"


def organ(nx: int = 48, ny: int = 33) -> trimesh.Trimesh:
    """z = -150 + a Gaussian bump of 12 mm at (-50, -85), sigma 15 mm, + 1 mm ripples."""
    xs = np.linspace(-130.0, 30.0, nx)
    ys = np.linspace(-140.0, -30.0, ny)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    Z = -150.0 + 12.0 * np.exp(-((X + 50.0) ** 2 + (Y + 85.0) ** 2) / (2 * 15.0**2))
    Z += 1.0 * np.sin(X / 9.0) * np.cos(Y / 11.0)
    vertices = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    faces = []
    for i in range(nx - 1):
        for j in range(ny - 1):
            a, b, c, d = i * ny + j, (i + 1) * ny + j, (i + 1) * ny + j + 1, i * ny + j + 1
            faces += [(a, b, c), (a, c, d)]  # counter-clockwise seen from above: normals up
    return trimesh.Trimesh(vertices, np.array(faces), process=True)


def cavity(rings: int = 24, sectors: int = 48) -> trimesh.Trimesh:
    """A closed half-ellipsoid: semi-axes 150, 120 (wide) and 200 (deep), its top at z = -5."""
    top = -5.0
    vertices = [(0.0, 0.0, top)]  # the centre of the flat top
    cap = []  # the top disc's rings, out to the rim; then the dome's, down to its bottom
    for k in range(1, rings + 1):
        s = k / rings
        cap.append([(150.0 * s * math.cos(2 * math.pi * j / sectors), 120.0 * s * math.sin(2 * math.pi * j / sectors),
                     top) for j in range(sectors)])  # fmt: skip
    dome = []
    for k in range(1, rings):
        phi = (math.pi / 2) * k / rings  # 0 at the rim, pi/2 at the bottom
        dome.append([(150.0 * math.cos(phi) * math.cos(2 * math.pi * j / sectors),
                      120.0 * math.cos(phi) * math.sin(2 * math.pi * j / sectors),
                      top - 200.0 * math.sin(phi)) for j in range(sectors)])  # fmt: skip
    rows = cap + dome
    for row in rows:
        vertices += row
    bottom = len(vertices)
    vertices.append((0.0, 0.0, top - 200.0))
    index = [[1 + r * sectors + j for j in range(sectors)] for r in range(len(rows))]
    faces = []
    for j in range(sectors):  # the top's centre fan: normals up (out of the cavity)
        faces.append((0, index[0][j], index[0][(j + 1) % sectors]))
    for r in range(len(rows) - 1):
        for j in range(sectors):
            a, b = index[r][j], index[r][(j + 1) % sectors]
            c, d = index[r + 1][(j + 1) % sectors], index[r + 1][j]
            faces += [(a, d, c), (a, c, b)]
    for j in range(sectors):  # the bottom fan
        faces.append((bottom, index[-1][(j + 1) % sectors], index[-1][j]))
    mesh = trimesh.Trimesh(np.array(vertices), np.array(faces), process=True)
    trimesh.repair.fix_normals(mesh)  # outward, whatever the winding above
    return mesh


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for name, mesh in (("organ", organ()), ("cavity", cavity())):
        path = OUT / f"{name}.stl"
        mesh.export(path)
        kind = "closed" if mesh.is_watertight else "open"
        print(f"{path.relative_to(OUT.parent.parent)}: {len(mesh.faces)} triangles, {kind}, "
              f"extent {np.ptp(mesh.vertices, axis=0).round(1).tolist()} mm")  # fmt: skip


if __name__ == "__main__":
    main()
