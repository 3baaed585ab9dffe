"""Bench meshes: STL text numpy-stl can parse, with the right vertices, bounds, normals."""

from __future__ import annotations

import io

import numpy as np
import pytest
from stl import mesh as stl_mesh

from orchestrator import geometry

T, L, H = 0.016, 0.05, 0.07


def parse(text: str) -> stl_mesh.Mesh:
    assert text.lstrip().startswith("solid")  # ASCII STL, as LIGGGHTS reads it
    # calculate_normals=False: keep the normals written in the file (the default recomputes them)
    return stl_mesh.Mesh.from_file("x.stl", fh=io.BytesIO(text.encode("ascii")), calculate_normals=False)


def text_name(m: stl_mesh.Mesh) -> str:
    return m.name.decode() if isinstance(m.name, bytes) else str(m.name)


def bounds(m: stl_mesh.Mesh) -> tuple[np.ndarray, np.ndarray]:
    pts = m.vectors.reshape(-1, 3)
    return pts.min(axis=0), pts.max(axis=0)


def unit_normals(m: stl_mesh.Mesh) -> np.ndarray:
    n = np.asarray(m.normals, dtype=float)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def test_bench_mesh_files():
    meshes = geometry.bench_meshes(T, L, H)
    assert set(meshes) == {"box.stl", "exciter.stl", "receiver.stl", "plate.stl"}
    counts = {name: len(parse(text).vectors) for name, text in meshes.items()}
    # two triangles per rectangle: box = bottom + two side walls
    assert counts == {"box.stl": 6, "exciter.stl": 2, "receiver.stl": 2, "plate.stl": 2}


def test_box_walls():
    m = parse(geometry.box_walls(T, L, H))
    lo, hi = bounds(m)
    np.testing.assert_allclose(lo, [0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(hi, [T, L, H], rtol=1e-6)
    n = unit_normals(m)
    # bottom (two triangles) normal along z, each side wall along x
    np.testing.assert_allclose(np.abs(n[0:2]), [[0, 0, 1]] * 2, atol=1e-6)
    np.testing.assert_allclose(np.abs(n[2:6]), [[1, 0, 0]] * 4, atol=1e-6)
    # bottom in z = 0, walls at x = 0 and x = T
    assert np.allclose(m.vectors[0:2, :, 2], 0)
    assert np.allclose(m.vectors[2:4, :, 0], 0)
    assert np.allclose(m.vectors[4:6, :, 0], T)
    # the end walls y = 0 and y = L are left open for the transducers
    for tri in m.vectors:
        assert not np.allclose(tri[:, 1], 0) and not np.allclose(tri[:, 1], L)


@pytest.mark.parametrize("name, y", [("exciter", 0.0), ("receiver", L)])
def test_end_walls(name, y):
    m = parse(geometry.end_wall(T, H, y, name))
    assert text_name(m) == name
    assert np.allclose(m.vectors[:, :, 1], y)
    lo, hi = bounds(m)
    np.testing.assert_allclose([lo[0], lo[2], hi[0], hi[2]], [0, 0, T, H], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.abs(unit_normals(m)), [[0, 1, 0]] * 2, atol=1e-6)


def test_plate_covers_the_box_at_z0():
    m = parse(geometry.plate(T, L))
    assert np.allclose(m.vectors[:, :, 2], 0)
    lo, hi = bounds(m)
    np.testing.assert_allclose(lo, [0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(hi, [T, L, 0], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.abs(unit_normals(m)), [[0, 0, 1]] * 2, atol=1e-6)


def test_rectangles_are_covered_exactly():
    # the two triangles of a rectangle share its diagonal and add up to its area
    for text, area in [(geometry.plate(T, L), T * L), (geometry.end_wall(T, H, 0.0, "e"), T * H),
                       (geometry.box_walls(T, L, H), T * L + 2 * L * H)]:
        m = parse(text)
        assert float(np.sum(m.areas)) == pytest.approx(area, rel=1e-6)
        assert np.all(m.areas > 0)  # no degenerate triangle


def test_normals_are_unit_and_perpendicular():
    for text in geometry.bench_meshes(T, L, H).values():
        m = parse(text)
        n = np.asarray(m.normals, dtype=float)
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, rtol=1e-5)
        edges = m.vectors[:, 1] - m.vectors[:, 0], m.vectors[:, 2] - m.vectors[:, 0]
        for e in edges:
            assert np.allclose(np.sum(n * e, axis=1), 0, atol=1e-6)


def test_pure_and_deterministic():
    assert geometry.bench_meshes(T, L, H) == geometry.bench_meshes(T, L, H)
    assert geometry.bench_meshes(T, L, H) != geometry.bench_meshes(T, L, 0.08)


def triangle_areas(v: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)


@pytest.mark.parametrize("disc", [geometry.Disc(0.010, 0.02), geometry.Disc(0.0145, 0.0085), geometry.Disc(0.004, 0.06)])
def test_a_disc_transducer_and_its_frame_tile_the_end_wall(disc):
    receiver = geometry.Disc(0.008, 0.015)
    meshes = {k: parse(v) for k, v in geometry.bench_meshes(T, L, H, exciter=disc, receiver=receiver).items()}
    for name, y, d in (("exciter.stl", 0.0, disc), ("receiver.stl", L, receiver)):
        tri = meshes[name].vectors.astype(float)
        assert np.allclose(tri[:, :, 1], y)
        # the polygon has the disc's area: a force over it is the disc's pressure
        assert triangle_areas(tri).sum() == pytest.approx(np.pi * d.diameter ** 2 / 4, rel=1e-6)
        centre = tri.reshape(-1, 3).mean(axis=0)
        assert centre[0] == pytest.approx(T / 2, rel=1e-6) and centre[2] == pytest.approx(d.centre_height, rel=1e-6)
        # the frame (box triangles in that wall) with the disc covers the wall once: areas add
        # up, every frame triangle lies inside the wall and outside the disc
        box = meshes["box.stl"].vectors.astype(float)
        frame = box[np.all(np.isclose(box[:, :, 1], y), axis=1)]
        assert len(frame) > 0
        assert triangle_areas(frame).sum() + triangle_areas(tri).sum() == pytest.approx(T * H, rel=1e-6)
        assert frame[:, :, 0].min() >= -1e-9 and frame[:, :, 0].max() <= T * (1 + 1e-6)
        assert frame[:, :, 2].min() >= -1e-9 and frame[:, :, 2].max() <= H * (1 + 1e-6)
        g = frame.mean(axis=1)
        assert (np.hypot(g[:, 0] - T / 2, g[:, 2] - d.centre_height) > 0.5 * d.diameter * np.cos(np.pi / 48)).all()


def test_whole_walls_are_the_default_meshes():
    assert geometry.bench_meshes(T, L, H) == geometry.bench_meshes(T, L, H, None, None)
    assert len(parse(geometry.bench_meshes(T, L, H)["box.stl"]).vectors) == 6


def test_a_disc_outside_its_wall_is_named_with_the_room_it_needs():
    assert geometry.disc_problems(T, H, geometry.Disc(0.010, 0.02)) == []
    wide = geometry.disc_problems(T, H, geometry.Disc(T, 0.02))
    assert len(wide) == 1 and wide[0].startswith("needs a wall at least") and f"box.thickness = {T:g} m" in wide[0]
    low = geometry.disc_problems(T, H, geometry.Disc(0.010, 0.004))
    assert len(low) == 1 and "needs its centre between" in low[0]
