"""Part library: charts, derivatives, placement on the mould, user mesh files."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from jobs import PartError, PartFileError, load_part_mesh, make_part, place_on_mould
from jobs.parts import CylinderShellSurface, PlateSurface, WingSurface

RNG = np.random.default_rng(0)


@pytest.mark.parametrize("surface", [WingSurface(), CylinderShellSurface(), PlateSurface()])
def test_chart_derivatives_match_finite_differences(surface):
    """Analytic dP/du, dP/dv agree with central differences of the chart."""
    uv = RNG.uniform(0.0, 1.0, (50, 2))
    _, pu, pv = surface.evaluate(uv)
    h = 1e-6
    fu = (surface.evaluate(uv + [h, 0])[0] - surface.evaluate(uv - [h, 0])[0]) / (2 * h)
    fv = (surface.evaluate(uv + [0, h])[0] - surface.evaluate(uv - [0, h])[0]) / (2 * h)
    np.testing.assert_allclose(pu, fu, atol=1e-6)
    np.testing.assert_allclose(pv, fv, atol=1e-6)


def test_wingcover_dimensions_and_placement():
    """The wing cover has the documented span, chords and camber and sits on the -y face."""
    part = make_part("wingcover")
    s = part.surface
    assert (s.span_m, s.root_chord_m, s.tip_chord_m) == (4.6, 1.2, 0.8)
    root = part.evaluate(np.array([[0.0, 0.0], [0.0, 1.0]])).p
    tip = part.evaluate(np.array([[1.0, 0.0], [1.0, 1.0]])).p
    assert np.linalg.norm(root[1] - root[0]) == pytest.approx(1.2)
    assert np.linalg.norm(tip[1] - tip[0]) == pytest.approx(0.8)
    assert tip[0, 0] - root[0, 0] == pytest.approx(4.6)
    # camber: the skin bulges towards the robots (world -y) by 40 mm at the root
    v = np.linspace(0, 1, 301)
    bulge = part.evaluate(np.c_[np.zeros_like(v), v]).p[:, 1]
    assert bulge.max() - bulge.min() == pytest.approx(0.04, rel=1e-3)
    # layup side faces the rail (-y), the part touches the mould's -y face
    n = part.evaluate(np.array([[0.5, 0.5]])).n[0]
    assert n[1] < -0.99
    assert part.vertices_world[:, 1].max() == pytest.approx(-0.125)


def test_normals_are_unit_and_orthogonal_to_tangents():
    """Normals of every library part are unit length and orthogonal to both chart tangents."""
    for name in ("wingcover", "fuselage", "coupon"):
        sp = make_part(name).evaluate(RNG.uniform(0, 1, (40, 2)))
        np.testing.assert_allclose(np.linalg.norm(sp.n, axis=1), 1.0, atol=1e-12)
        assert np.abs(np.einsum("ij,ij->i", sp.n, sp.du)).max() < 1e-9
        assert np.abs(np.einsum("ij,ij->i", sp.n, sp.dv)).max() < 1e-9


def test_mesh_vertices_lie_on_the_chart():
    """The display/collision mesh is sampled from the exact chart (fuselage within 0.1 mm)."""
    part = make_part("fuselage")
    mesh = part.mesh_world()
    pts = part.evaluate(RNG.uniform(0, 1, (200, 2))).p
    _, dist, _ = trimesh.proximity.closest_point(mesh, pts)
    assert dist.max() < 1e-4


def test_mirrored_part_on_the_other_face():
    """The same part on the +y face is the mirror image, layup side towards +y."""
    part = make_part("wingcover")
    other = place_on_mould(part, +1)
    assert other.mould_side == 1
    assert other.vertices_world[:, 1].min() == pytest.approx(0.125)
    np.testing.assert_allclose(other.vertices_world[:, 1], -part.vertices_world[:, 1], atol=1e-12)
    assert other.evaluate(np.array([[0.5, 0.5]])).n[0, 1] > 0.99


def test_bad_part_names_and_dimensions():
    """Unknown names, unknown or negative dimensions and bad placements are clear errors."""
    with pytest.raises(PartError, match="unknown part 'wing'"):
        make_part("wing")
    with pytest.raises(PartError, match="unknown dimension"):
        make_part("wingcover", wingspan=3.0)
    with pytest.raises(PartError, match="must be positive"):
        make_part("coupon", length_x_m=-1.0)
    with pytest.raises(PartError, match="rigid transform"):
        make_part("coupon", T_world_part=np.zeros((4, 4)))


def test_user_mesh_file_roundtrip(tmp_path):
    """An STL in millimetres, stood on its side, loads with scale and orientation."""
    plate = trimesh.creation.box(extents=(500.0, 20.0, 300.0))  # mm, thin in y
    path = tmp_path / "panel.stl"
    plate.export(path)
    part = load_part_mesh(path, rpy_deg=(90.0, 0.0, 0.0), scale=0.001)
    lo, hi = part.vertices.min(axis=0), part.vertices.max(axis=0)
    np.testing.assert_allclose(hi - lo, (0.5, 0.3, 0.02), atol=1e-9)
    sp = part.evaluate(np.array([[0.5, 0.5], [0.1, 0.9]]))
    assert np.allclose(sp.n, [[0, -1, 0], [0, -1, 0]], atol=1e-9)  # top of the panel faces -y
    assert part.inside(np.array([[0.5, 0.5]]))[0] and not part.inside(np.array([[1.2, 0.5]]))[0]


def test_user_mesh_file_errors(tmp_path):
    """Missing, wrong-kind, corrupt and mis-scaled files raise PartFileError."""
    with pytest.raises(PartFileError, match="not found"):
        load_part_mesh(tmp_path / "nope.stl")
    with pytest.raises(PartFileError, match="unsupported"):
        load_part_mesh(tmp_path / "part.step")
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"ply\nformat nonsense\n")
    with pytest.raises(PartFileError):
        load_part_mesh(bad)
    big = tmp_path / "big.stl"
    trimesh.creation.box(extents=(500.0, 300.0, 10.0)).export(big)
    with pytest.raises(PartFileError, match="scale"):
        load_part_mesh(big)
