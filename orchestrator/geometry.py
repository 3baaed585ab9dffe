"""The bench's meshes as ASCII STL text (numpy-stl), pure: no files are written here.

Coordinates: x = thickness, y = wave path (exciter wall at y = 0, receiver wall at y = L),
z = up. Every mesh is a set of triangles with unit normals (LIGGGHTS treats both faces of a
mesh as walls, so their sign does not matter). The plate is made at z = 0 and placed above
the packing by the deck.

An end wall is its transducer (the default), or a disc transducer in a steel frame: the
disc a regular polygon of the disc's area, the frame the rest of the wall, added to the box.
"""

from __future__ import annotations

import functools
import io
import math
from typing import NamedTuple

import numpy as np
from scipy.spatial import Delaunay
from stl import mesh as stl_mesh
from stl import Mode

Rect = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
Triangle = tuple[np.ndarray, np.ndarray, np.ndarray]
#: sides of the polygon that stands for a disc transducer (its area is the disc's)
DISC_SIDES = 48
#: the polygon's corners lie this far out (x its radius) of the disc of the same area
DISC_CORNER_FACTOR = math.sqrt(math.pi / (0.5 * DISC_SIDES * math.sin(2 * math.pi / DISC_SIDES)))
#: a disc stays this fraction of its diameter inside every edge of its end wall
DISC_MARGIN = 0.02


class Disc(NamedTuple):
    """A disc transducer on an end wall: centred across the thickness, at ``centre_height``."""

    diameter: float
    centre_height: float


def _rect(p0, p1, p2, p3) -> Rect:
    return tuple(np.asarray(p, dtype=float) for p in (p0, p1, p2, p3))  # type: ignore[return-value]


def _to_stl_text(name: str, rects: list[Rect], triangles: list[Triangle] | None = None) -> str:
    """Two triangles per rectangle (corners in order around the edge), then ``triangles``."""
    tris = []
    for a, b, c, d in rects:
        tris.append((a, b, c))
        tris.append((a, c, d))
    tris += list(triangles or [])
    data = np.zeros(len(tris), dtype=stl_mesh.Mesh.dtype)
    data["vectors"] = np.array(tris)
    m = stl_mesh.Mesh(data, remove_empty_areas=False)
    m.update_normals()
    m.normals[:] = m.get_unit_normals()
    buf = io.BytesIO()
    m.save(name, fh=buf, mode=Mode.ASCII, update_normals=False)
    return buf.getvalue().decode("ascii")


def box_walls(thickness: float, length: float, height: float, frames: list[Triangle] | None = None) -> str:
    """Bottom and the two side walls (x = 0 and x = thickness), and the end walls' frames
    around disc transducers (``frames``); a whole end wall is a transducer."""
    t, L, h = thickness, length, height
    rects = [
        _rect((0, 0, 0), (t, 0, 0), (t, L, 0), (0, L, 0)),  # bottom
        _rect((0, 0, 0), (0, L, 0), (0, L, h), (0, 0, h)),  # x = 0
        _rect((t, 0, 0), (t, 0, h), (t, L, h), (t, L, 0)),  # x = t
    ]
    return _to_stl_text("box", rects, frames)


def disc_polygon(thickness: float, disc: Disc) -> np.ndarray:
    """(x, z) corners of the regular polygon standing for ``disc`` on an end wall: the
    disc's area, so that a force over it is the same pressure."""
    n = DISC_SIDES
    r = 0.5 * disc.diameter * DISC_CORNER_FACTOR
    a = 2 * math.pi * np.arange(n) / n
    return np.column_stack([0.5 * thickness + r * np.cos(a), disc.centre_height + r * np.sin(a)])


def disc_problems(thickness: float, height: float, disc: Disc) -> list[str]:
    """Where ``disc`` would leave its end wall (pure): the distances it must keep."""
    reach = 0.5 * disc.diameter * DISC_CORNER_FACTOR + DISC_MARGIN * disc.diameter
    out = []
    if 2 * reach > thickness:
        out.append(f"needs a wall at least {2 * reach:.4g} m wide (box.thickness = {thickness:g} m)")
    if disc.centre_height - reach < 0 or disc.centre_height + reach > height:
        out.append(f"needs its centre between {reach:.4g} and {height - reach:.4g} m above the floor "
                   f"(box.height = {height:g} m)")
    return out


def _area(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """Area of a triangle in the wall's (x, z) plane."""
    (ux, uz), (vx, vz) = b - a, c - a
    return 0.5 * abs(float(ux * vz - uz * vx))


def _on_wall(points: np.ndarray, y: float) -> np.ndarray:
    return np.column_stack([points[:, 0], np.full(len(points), y), points[:, 1]])


def disc_triangles(thickness: float, y: float, disc: Disc) -> list[Triangle]:
    """The disc transducer at ``y``: a fan from its centre."""
    corners = _on_wall(disc_polygon(thickness, disc), y)
    centre = np.array([0.5 * thickness, y, disc.centre_height])
    return [(centre, corners[i], corners[(i + 1) % len(corners)]) for i in range(len(corners))]


def frame_triangles(thickness: float, height: float, y: float, disc: Disc) -> list[Triangle]:
    """The end wall at ``y`` but for the disc: a Delaunay triangulation of the wall's
    corners, points along its edges and the polygon's corners, without the triangles
    inside the polygon (its edges are Delaunay edges: the polygon is convex and every other
    point lies outside its circle). Checked: the frame and the polygon tile the wall."""
    polygon = disc_polygon(thickness, disc)
    t, h = thickness, height
    # edge points about as far apart as the polygon's corners keep the triangles compact
    spacing = math.pi * disc.diameter / DISC_SIDES
    edges = []
    for (x0, z0), (x1, z1) in (((0, 0), (t, 0)), ((t, 0), (t, h)), ((t, h), (0, h)), ((0, h), (0, 0))):
        k = max(1, math.ceil(math.hypot(x1 - x0, z1 - z0) / spacing))
        edges += [(x0 + (x1 - x0) * i / k, z0 + (z1 - z0) * i / k) for i in range(k)]
    points = np.vstack([np.asarray(edges, dtype=float), polygon])
    tri = Delaunay(points)
    centre = np.array([0.5 * t, disc.centre_height])
    apothem = float(np.linalg.norm(polygon[0] - centre)) * math.cos(math.pi / DISC_SIDES)
    keep = [s for s in tri.simplices if np.linalg.norm(points[s].mean(axis=0) - centre) >= apothem]
    covered = sum(_area(*points[s]) for s in keep)
    # a bug, never an input: config.transducer_problems keeps every disc inside its wall
    if not math.isclose(covered + math.pi * disc.diameter ** 2 / 4, t * h, rel_tol=1e-9):
        raise AssertionError(f"the end wall's frame does not tile the wall around a disc of diameter "
                             f"{disc.diameter:g} m at height {disc.centre_height:g} m")
    wall = _on_wall(points, y)
    return [(wall[a], wall[b], wall[c]) for a, b, c in keep]


def end_wall(thickness: float, height: float, y: float, name: str) -> str:
    """A full end wall at ``y`` (the exciter at 0, the receiver at the wave path length)."""
    t, h = thickness, height
    return _to_stl_text(name, [_rect((0, y, 0), (t, y, 0), (t, y, h), (0, y, h))])


def plate(thickness: float, length: float) -> str:
    """The pressure plate, a horizontal rectangle covering the box, at z = 0."""
    t, L = thickness, length
    return _to_stl_text("plate", [_rect((0, 0, 0), (0, L, 0), (t, L, 0), (t, 0, 0))])


def transducer(thickness: float, height: float, y: float, name: str, disc: Disc | None) -> tuple[str, list[Triangle]]:
    """The transducer's STL text and the frame it leaves in its end wall (none for a whole wall)."""
    if disc is None:
        return end_wall(thickness, height, y, name), []
    return _to_stl_text(name, [], disc_triangles(thickness, y, disc)), frame_triangles(thickness, height, y, disc)


def bench_meshes(thickness: float, length: float, height: float, exciter: Disc | None = None,
                 receiver: Disc | None = None) -> dict[str, str]:
    """File name -> STL text for every mesh of the bench; ``exciter`` and ``receiver``:
    disc transducers (None: the whole end wall)."""
    return dict(_bench_meshes(thickness, length, height, exciter, receiver))


@functools.lru_cache(maxsize=32)
def _bench_meshes(thickness: float, length: float, height: float, exciter: Disc | None,
                  receiver: Disc | None) -> tuple[tuple[str, str], ...]:
    # every case of a campaign renders the same meshes twice (its packing and itself): a
    # disc's frame is a triangulation, so it is made once per geometry
    exciter_text, exciter_frame = transducer(thickness, height, 0.0, "exciter", exciter)
    receiver_text, receiver_frame = transducer(thickness, height, length, "receiver", receiver)
    return (
        ("box.stl", box_walls(thickness, length, height, exciter_frame + receiver_frame)),
        ("exciter.stl", exciter_text),
        ("receiver.stl", receiver_text),
        ("plate.stl", plate(thickness, length)),
    )
