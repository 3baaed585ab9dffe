"""The bench's meshes as ASCII STL text (numpy-stl), pure: no files are written here.

Coordinates: x = thickness, y = wave path (exciter wall at y = 0, receiver wall at y = L),
z = up. Every mesh is a set of rectangles, two triangles each, with unit normals (LIGGGHTS
treats both faces of a mesh as walls, so their sign does not matter). The plate is made at
z = 0 and placed above the packing by the deck.
"""

from __future__ import annotations

import io

import numpy as np
from stl import mesh as stl_mesh
from stl import Mode

Rect = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _rect(p0, p1, p2, p3) -> Rect:
    return tuple(np.asarray(p, dtype=float) for p in (p0, p1, p2, p3))  # type: ignore[return-value]


def _to_stl_text(name: str, rects: list[Rect]) -> str:
    """Two triangles per rectangle (corners in order around the edge)."""
    tris = []
    for a, b, c, d in rects:
        tris.append((a, b, c))
        tris.append((a, c, d))
    data = np.zeros(len(tris), dtype=stl_mesh.Mesh.dtype)
    data["vectors"] = np.array(tris)
    m = stl_mesh.Mesh(data, remove_empty_areas=False)
    m.update_normals()
    m.normals[:] = m.get_unit_normals()
    buf = io.BytesIO()
    m.save(name, fh=buf, mode=Mode.ASCII, update_normals=False)
    return buf.getvalue().decode("ascii")


def box_walls(thickness: float, length: float, height: float) -> str:
    """Bottom and the two side walls (x = 0 and x = thickness); the end walls are the
    transducers."""
    t, L, h = thickness, length, height
    rects = [
        _rect((0, 0, 0), (t, 0, 0), (t, L, 0), (0, L, 0)),  # bottom
        _rect((0, 0, 0), (0, L, 0), (0, L, h), (0, 0, h)),  # x = 0
        _rect((t, 0, 0), (t, 0, h), (t, L, h), (t, L, 0)),  # x = t
    ]
    return _to_stl_text("box", rects)


def end_wall(thickness: float, height: float, y: float, name: str) -> str:
    """A full end wall at ``y`` (the exciter at 0, the receiver at the wave path length)."""
    t, h = thickness, height
    return _to_stl_text(name, [_rect((0, y, 0), (t, y, 0), (t, y, h), (0, y, h))])


def plate(thickness: float, length: float) -> str:
    """The pressure plate, a horizontal rectangle covering the box, at z = 0."""
    t, L = thickness, length
    return _to_stl_text("plate", [_rect((0, 0, 0), (0, L, 0), (t, L, 0), (t, 0, 0))])


def bench_meshes(thickness: float, length: float, height: float) -> dict[str, str]:
    """File name -> STL text for every mesh of the bench."""
    return {
        "box.stl": box_walls(thickness, length, height),
        "exciter.stl": end_wall(thickness, height, 0.0, "exciter"),
        "receiver.stl": end_wall(thickness, height, length, "receiver"),
        "plate.stl": plate(thickness, length),
    }
