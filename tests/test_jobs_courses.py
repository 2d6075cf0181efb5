"""Courses: on the surface, parallel at the band width, clipped to the part edge."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from jobs import (
    CourseError,
    Ply,
    PlyBook,
    default_plybook,
    make_part,
    plan_courses,
    plan_ply_courses,
)


def _spacing_errors(courses, band_m):
    """Relative deviation of neighbour distances from the band width (interior points)."""
    worst = 0.0
    for a, b in zip(courses[:-1], courses[1:]):
        if abs(b.offset_m - a.offset_m - band_m) > 1e-9:
            continue
        pb = b.frames_at(np.linspace(0, b.length_m, int(b.length_m / 0.0005)))[0]
        d, i = cKDTree(pb).query(a.p)
        ok = (i > 0) & (i < len(pb) - 1)
        if ok.any():
            worst = max(worst, float(np.abs(d[ok] / band_m - 1).max()))
    return worst


@pytest.mark.parametrize("angle", [0.0, 45.0, -45.0, 90.0])
def test_wingcover_courses_on_surface_and_parallel(angle):
    """Wing cover courses lie on the part mesh (< 0.1 mm) and sit one band apart (< 0.5 %)."""
    part = make_part("wingcover")
    ply = Ply(angle)
    courses = plan_ply_courses(part, ply)
    mesh = part.mesh_world()
    pts = np.concatenate([c.p[::25] for c in courses])
    _, dist, _ = trimesh.proximity.closest_point(mesh, pts)
    assert dist.max() < 1e-4
    assert _spacing_errors(courses, ply.band_width_m) < 5e-3
    # resampled at uniform arc length
    for c in courses:
        steps = np.diff(c.s_m)
        assert steps.max() <= 0.005 * (1 + 1e-4) and steps.min() > 0.999 * steps.max()


def test_courses_clipped_to_the_boundary():
    """Course ends lie on the chart's edge and no sample lies outside the part."""
    part = make_part("wingcover")
    for course in plan_ply_courses(part, Ply(45.0)):
        assert part.inside(course.uv).all()
        ends = course.uv[[0, -1]]
        edge_dist = np.minimum(ends, 1.0 - ends).min(axis=1)
        assert edge_dist.max() < 1e-9


def test_coupon_90_ply_known_answer():
    """A 0.6 x 0.4 m coupon at 90 degrees: courses 0.4 m long at x = k * band."""
    part = make_part("coupon")
    ply = Ply(90.0, tow_count=8, tow_width_m=0.01)  # 0.08 m band
    courses = plan_ply_courses(part, ply)
    assert len(courses) == 7  # centrelines at x = -0.24 .. 0.24
    for c in courses:
        assert c.length_m == pytest.approx(0.4, abs=1e-9)
    xs = sorted(c.p[:, 0].mean() for c in courses)
    np.testing.assert_allclose(xs, 0.08 * np.arange(-3, 4), atol=1e-9)
    # layup direction: the ply angle about the normal from the reference axis (+x)
    n = courses[0].n[0]
    d = courses[0].t[0]
    assert np.dot(np.cross([1.0, 0.0, 0.0], d), n) == pytest.approx(1.0)


@settings(max_examples=6)
@given(angle=st.floats(-90, 90), offset=st.floats(-0.05, 0.05))
def test_fuselage_courses_exactly_parallel(angle, offset):
    """On the developable half-shell every ply gives courses one band apart (within 0.5 %)."""
    part = _FUSELAGE
    ply = Ply(angle, tow_count=8, tow_width_m=0.0125, start_offset_m=offset)
    courses = plan_ply_courses(part, ply, step_m=0.01)
    # nearest-point (straight-line) gaps are a little shorter than the 0.1 m on the surface
    assert _spacing_errors(courses, ply.band_width_m) < 5e-3


_FUSELAGE = make_part("fuselage")


def test_reversed_course_is_the_same_band():
    """Reversing a course keeps its points and flips its tangents."""
    course = plan_ply_courses(make_part("coupon"), Ply(30.0))[2]
    rev = course.reversed()
    np.testing.assert_allclose(rev.p, course.p[::-1])
    np.testing.assert_allclose(rev.t, -course.t[::-1])
    assert rev.length_m == pytest.approx(course.length_m)
    p, n, t = rev.frames_at(np.array([0.0, rev.length_m]))
    np.testing.assert_allclose(p, course.p[[-1, 0]], atol=1e-12)


def test_plybook_courses_and_errors():
    """A ply book gives one course tuple per ply; an impossible ply is a CourseError."""
    part = make_part("coupon")
    per_ply = plan_courses(part, default_plybook())
    assert len(per_ply) == 4 and all(len(c) >= 4 for c in per_ply)
    with pytest.raises(CourseError, match="no course"):
        plan_ply_courses(part, Ply(0.0), min_length_m=1.0)
    assert PlyBook.from_dict(default_plybook().to_dict()) == default_plybook()
