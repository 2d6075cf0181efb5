"""Courses: parallel bands of a ply on the part surface, clipped to its edge.

Method (exact on the surface, parallel at the band width):

1. At the part centre the fibre direction is the part's reference axis projected onto the
   tangent plane and rotated by the ply angle about the normal (the usual rosette rule).
2. A *transverse* geodesic through the centre, perpendicular to the fibre, carries the
   course seeds at arc lengths ``start_offset + k * band_width`` (k = ..., -1, 0, 1, ...).
3. From each seed a geodesic is traced both ways in the fibre direction (the rosette
   direction at the seed). Geodesics leaving a transverse geodesic at right angles and equal
   spacing stay at that spacing on developable surfaces (plate, cylinder) and to within
   ``K L^2 / 2`` of it on gently doubly curved ones (the wing: far below 0.1 %).
4. Each trace is clipped to the part edge (crossings solved on the chart), then resampled at
   ``step_m`` of arc length; points are evaluated on the exact chart, so they lie on the
   surface to rounding error.

The geodesics are traced on the chart by midpoint steps: move ``step`` along the current
direction in the tangent plane (a 2x2 least-squares solve in (u, v)) and parallel-transport
the direction by the smallest rotation between the surface normals.
All courses of a ply are traced at once (vectorised over courses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import CourseError
from .parts import Part, _cross
from .plies import Ply, PlyBook


@dataclass(frozen=True, eq=False)
class Course:
    """One course (band) of a ply, ordered in its layup direction.

    ``uv (N, 2)`` chart samples, ``s_m (N,)`` arc length from the start (uniform ~``step_m``),
    ``p (N, 3)`` world points on the surface, ``n (N, 3)`` unit surface normals (layup side),
    ``t (N, 3)`` unit tangents (layup direction, orthogonal to ``n``).
    ``offset_m`` is the seed's signed arc length on the transverse geodesic (its place in the
    ply), ``band_width_m`` the band width.
    """

    part: Part
    ply_index: int
    index: int
    offset_m: float
    band_width_m: float
    uv: np.ndarray
    s_m: np.ndarray
    p: np.ndarray
    n: np.ndarray
    t: np.ndarray

    @property
    def length_m(self) -> float:
        """Arc length of the course centreline in metres."""
        return float(self.s_m[-1])

    @property
    def centroid(self) -> np.ndarray:
        """``(3,)`` mean world point of the course."""
        return self.p.mean(axis=0)

    def frames_at(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Point, normal and tangent ``(M, 3)`` each at arc lengths ``s_m (M,)``.

        Cubic splines through the course samples (5 mm apart): on the library parts the
        points stay within 1e-6 m of the exact surface; the tangent is re-orthogonalised
        against the normal.
        """
        s = np.clip(np.asarray(s_m, dtype=float), 0.0, self.length_m)
        spline = self.__dict__.get("_spline")
        if spline is None:
            from scipy.interpolate import CubicSpline

            if len(self.s_m) >= 4:
                spline = CubicSpline(self.s_m, np.hstack([self.p, self.n, self.t]), axis=0)
            else:
                def spline(x, s=self.s_m, v=np.hstack([self.p, self.n, self.t])):
                    return np.stack([np.interp(x, s, v[:, k]) for k in range(9)], axis=1)
            self.__dict__["_spline"] = spline
        v = spline(s)
        p, n, t = v[:, :3], v[:, 3:6], v[:, 6:]
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
        t = t - np.einsum("ij,ij->i", t, n)[:, None] * n
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        return p, n, t

    def piece(self, first: int, last: int) -> Course:
        """The samples ``first..last`` (inclusive) as a course of their own."""
        sl = slice(first, last + 1)
        return Course(self.part, self.ply_index, self.index, self.offset_m, self.band_width_m,
                      self.uv[sl].copy(), self.s_m[sl] - self.s_m[first], self.p[sl].copy(),
                      self.n[sl].copy(), self.t[sl].copy())

    def reversed(self) -> Course:
        """The same band laid in the opposite direction."""
        s = self.length_m - self.s_m[::-1]
        return Course(self.part, self.ply_index, self.index, self.offset_m, self.band_width_m,
                      self.uv[::-1].copy(), s, self.p[::-1].copy(), self.n[::-1].copy(),
                      -self.t[::-1])


def _normalize(a: np.ndarray) -> np.ndarray:
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def _project(d: np.ndarray, n: np.ndarray) -> np.ndarray:
    return _normalize(d - np.einsum("ij,ij->i", d, n)[:, None] * n)


def _smooth_rows(a: np.ndarray, sigma_samples: float) -> np.ndarray:
    """Gaussian smoothing of ``(N, 3)`` rows along the first axis (ends held)."""
    if len(a) < 3 or sigma_samples < 0.5:
        return a
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(a, sigma_samples, axis=0, mode="nearest")


def _uv_step(sp, d: np.ndarray, step: float) -> np.ndarray:
    """Chart increment ``(K, 2)`` that moves ``step`` metres along tangent direction ``d``."""
    guu = np.einsum("ij,ij->i", sp.du, sp.du)
    guv = np.einsum("ij,ij->i", sp.du, sp.dv)
    gvv = np.einsum("ij,ij->i", sp.dv, sp.dv)
    bu = np.einsum("ij,ij->i", sp.du, d) * step
    bv = np.einsum("ij,ij->i", sp.dv, d) * step
    det = guu * gvv - guv * guv
    return np.c_[(gvv * bu - guv * bv) / det, (guu * bv - guv * bu) / det]


def _transport(d: np.ndarray, n_from: np.ndarray, n_to: np.ndarray) -> np.ndarray:
    """Rotate tangent directions ``d (K, 3)`` by the smallest rotation taking each unit
    normal ``n_from`` to ``n_to`` (discrete Levi-Civita transport; second order)."""
    k = _cross(n_from, n_to)
    c = np.einsum("ij,ij->i", n_from, n_to)[:, None]
    kd = _cross(k, d)
    return _project(d + kd + _cross(k, kd) / (1.0 + c), n_to)


def trace_geodesics(
    part: Part, uv0: np.ndarray, d0: np.ndarray, step_m: float, n_steps: int,
    *, stop_outside: bool = False,
) -> np.ndarray:
    """Trace ``K`` geodesics from ``uv0 (K, 2)`` along world directions ``d0 (K, 3)``.

    Returns the chart samples ``(n_steps + 1, K, 2)``. Each step is a midpoint (second
    order) step of ``step_m`` metres with the direction parallel-transported by the smallest
    rotation between surface normals; charts are evaluated beyond the unit square too, so
    traces run past the part edge and are clipped afterwards. ``stop_outside`` ends the
    tracing early (repeating the last sample) once every trace has been on the part and
    left it, if the part's chart domain is convex (a trace cannot come back).
    """
    uv = np.array(uv0, dtype=float)
    sp = part.evaluate(uv)
    d = _project(np.asarray(d0, dtype=float), sp.n)
    out = np.empty((n_steps + 1, len(uv), 2))
    out[0] = uv
    # On a convex chart domain a trace that has left the part never comes back: stop early.
    convex = stop_outside and getattr(part.surface, "convex_domain", False)
    entered = part.inside(uv)
    for i in range(n_steps):
        if convex and i % 8 == 0 and i > 0:
            ins = part.inside(uv)
            entered |= ins
            if not ins.any() and entered.all():
                out[i + 1:] = uv
                break
        half = uv + _uv_step(sp, d, 0.5 * step_m)
        sp_half = part.evaluate(half)
        d_half = _transport(d, sp.n, sp_half.n)
        uv_new = uv + _uv_step(sp_half, d_half, step_m)
        sp_new = part.evaluate(uv_new)
        d = _transport(d_half, sp_half.n, sp_new.n)
        uv, sp = uv_new, sp_new
        out[i + 1] = uv
    return out


def fibre_direction(part: Part, n: np.ndarray, angle_deg: float) -> np.ndarray:
    """``(K, 3)`` fibre directions: the reference axis projected on the tangent plane at
    normals ``n (K, 3)`` and rotated by ``angle_deg`` about the normal (right hand)."""
    ref = np.broadcast_to(part.reference_axis_world, n.shape)
    r = ref - np.einsum("ij,ij->i", ref, n)[:, None] * n
    bad = np.linalg.norm(r, axis=1) < 1e-6
    if np.any(bad):
        raise CourseError(
            f"part {part.name!r}: the reference axis is normal to the surface at some points;"
            " choose another reference axis"
        )
    r = _normalize(r)
    b = _cross(n, r)
    a = np.deg2rad(angle_deg)
    return np.cos(a) * r + np.sin(a) * b


def _boundary_crossing(part: Part, uv_in: np.ndarray, uv_out: np.ndarray) -> np.ndarray:
    """Chart point on the part edge between an inside and an outside sample (bisection)."""
    lo, hi = uv_in.copy(), uv_out.copy()
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        ins = part.inside(mid)
        lo = np.where(ins[:, None], mid, lo)
        hi = np.where(ins[:, None], hi, mid)
    return lo


def _resample(part: Part, uv: np.ndarray, step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Chart samples at uniform arc length (``step_m`` or a little less): ``uv``, ``s``.

    A cubic spline of the chart samples by arc length, evaluated twice (the second pass on
    the first's finer, exact-surface polyline), so the spacing is uniform to ~1e-6.
    """
    from scipy.interpolate import CubicSpline

    for _ in range(2):
        p = part.evaluate(uv).p
        s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
        keep = np.r_[True, np.diff(s) > 1e-12]
        s, uv = s[keep], uv[keep]
        n = max(2, int(np.ceil(s[-1] / step_m - 1e-9)) + 1)
        s_new = np.linspace(0.0, s[-1], n)
        if len(s) >= 4:
            uv = CubicSpline(s, uv, axis=0)(s_new)
        else:
            uv = np.c_[np.interp(s_new, s, uv[:, 0]), np.interp(s_new, s, uv[:, 1])]
    p = part.evaluate(uv).p
    return uv, np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]


def _extent_m(part: Part) -> float:
    v = part.vertices
    return float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))


def plan_ply_courses(
    part: Part,
    ply: Ply,
    *,
    ply_index: int = 0,
    step_m: float = 0.005,
    min_length_m: float = 0.1,
    trace_step_m: float = 0.02,
) -> tuple[Course, ...]:
    """All courses of ``ply`` on ``part``, ordered by their offset across the ply.

    ``step_m`` is the arc-length spacing of the course samples, ``min_length_m`` drops
    slivers at the part edge, ``trace_step_m`` is the geodesic integration step (the traces
    are splined and resampled at ``step_m``). Raises :class:`CourseError` if the ply yields
    no course.
    """
    if not 0.0005 <= step_m <= 0.05 or not 0.001 <= trace_step_m <= 0.05:
        raise CourseError(f"ply {ply.name!r}: step_m {step_m} and trace_step_m {trace_step_m}"
                          " must be 0.5-50 mm and 1-50 mm")
    w = ply.band_width_m
    centre = np.array([[0.5, 0.5]])
    if not part.inside(centre)[0]:
        raise CourseError(f"part {part.name!r}: the chart centre (0.5, 0.5) is not on the part")
    # mean triangle edge of a mesh part (0 for analytic charts)
    facet_m = 0.0
    if hasattr(part.surface, "smooth_normals"):
        f = part.faces
        edges = part.vertices[f[:, [1, 2, 0]]] - part.vertices[f]
        facet_m = float(np.linalg.norm(edges, axis=2).mean())
    sp0 = part.evaluate(centre)
    d0 = fibre_direction(part, sp0.n, ply.angle_deg)
    b0 = _cross(sp0.n, d0)

    extent = _extent_m(part)
    h = float(trace_step_m)
    n_steps = int(np.ceil(extent / h)) + 2
    # transverse geodesic both ways from the centre, fine enough to place seeds exactly
    both = trace_geodesics(part, np.repeat(centre, 2, axis=0), np.r_[b0, -b0], h, n_steps)
    lines = []
    for side in (0, 1):
        uv_line = both[:, side]
        p_line = part.evaluate(uv_line).p
        lines.append((uv_line, np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p_line, axis=0),
                                                                    axis=1))]))
    k_lo = int(np.floor((-lines[1][1][-1] - ply.start_offset_m) / w))
    k_hi = int(np.ceil((lines[0][1][-1] - ply.start_offset_m) / w))
    seeds_uv, seeds_off = [], []
    for k in range(k_lo, k_hi + 1):
        off = ply.start_offset_m + k * w
        uv_line, s_line = lines[0] if off >= 0 else lines[1]
        dist = abs(off)
        if dist > s_line[-1] - h:
            continue
        seeds_uv.append([np.interp(dist, s_line, uv_line[:, 0]),
                         np.interp(dist, s_line, uv_line[:, 1])])
        seeds_off.append(off)
    if not seeds_off:
        raise CourseError(f"part {part.name!r}, ply {ply_index}: no course seed on the part")
    order = np.argsort(seeds_off)
    seeds_uv = np.asarray(seeds_uv)[order]
    seeds_off = np.asarray(seeds_off)[order]

    # Course directions: at right angles to the transverse geodesic (its tangent in the
    # direction of growing offset), i.e. the centre's fibre direction transported along it.
    # This keeps neighbouring courses at the band width; the rosette projection would not.
    sp_seed = part.evaluate(seeds_uv)
    eps = 0.5 * h
    t_off = np.empty((len(seeds_off), 3))
    for j, off in enumerate(seeds_off):
        uv_line, s_line = lines[0] if off >= 0 else lines[1]
        dist = abs(off)
        ab = np.clip([dist - eps, dist + eps], 0.0, s_line[-1])
        uv_ab = np.c_[np.interp(ab, s_line, uv_line[:, 0]), np.interp(ab, s_line, uv_line[:, 1])]
        p_ab = part.evaluate(uv_ab).p
        t_off[j] = (p_ab[1] - p_ab[0]) * (1.0 if off >= 0 else -1.0)
    if abs(seeds_off).min() < eps:  # the centre seed: use the exact transverse direction
        t_off[np.argmin(abs(seeds_off))] = b0[0]
    t_off = _project(t_off, sp_seed.n)
    d_seed = _cross(t_off, sp_seed.n)
    k = len(seeds_uv)
    fwd = trace_geodesics(part, seeds_uv, d_seed, h, n_steps, stop_outside=True)
    bwd = trace_geodesics(part, seeds_uv, -d_seed, h, n_steps, stop_outside=True)
    traces = np.concatenate([bwd[::-1], fwd[1:]], axis=0)  # (S, K, 2) in layup direction

    courses: list[Course] = []
    for j in range(k):
        uv_line = traces[:, j]
        ins = part.inside(uv_line)
        if not ins.any():
            continue
        # contiguous inside runs; each long enough run is one course
        edges = np.flatnonzero(np.diff(ins.astype(np.int8)))
        starts = [0] if ins[0] else []
        ends = []
        for e in edges:
            if ins[e]:
                ends.append(e)
            else:
                starts.append(e + 1)
        if ins[-1]:
            ends.append(len(ins) - 1)
        for a, b in zip(starts, ends, strict=True):
            pieces = [uv_line[a:b + 1]]
            if a > 0:
                pieces.insert(0, _boundary_crossing(part, uv_line[a:a + 1], uv_line[a - 1:a]))
            if b < len(ins) - 1:
                pieces.append(_boundary_crossing(part, uv_line[b:b + 1], uv_line[b + 1:b + 2]))
            uv_run = np.concatenate(pieces, axis=0)
            if len(uv_run) < 2:
                continue
            uv_c, s_c = _resample(part, uv_run, step_m)
            if s_c[-1] < min_length_m:
                continue
            sp = part.evaluate(uv_c)
            p, n = sp.p, sp.n
            ds = max(float(s_c[1] - s_c[0]), 1e-9)
            if facet_m > 0:
                # faceted mesh: the head follows a smoothed path (within the mesh's own
                # faceting error) instead of kinking at every triangle edge, and its tool
                # axis turns smoothly (the interpolated normals kink at the edges, which
                # would jerk the wrist at layup speed)
                p = _smooth_rows(p, 0.75 * facet_m / ds)
                n = _normalize(_smooth_rows(n, 0.75 * facet_m / ds))
            t = np.gradient(p, s_c, axis=0)
            # a light smoothing (sigma 10 mm) keeps the head's yaw smooth
            t = _project(_smooth_rows(t, 0.01 / ds), n)
            s_p = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
            courses.append(Course(part, ply_index, len(courses), float(seeds_off[j]), w,
                                  uv_c, s_p, p, n, t))
    if not courses:
        raise CourseError(
            f"part {part.name!r}, ply {ply_index} ({ply.name}): no course of at least "
            f"{min_length_m} m fits on the part (band width {w} m)"
        )
    return tuple(courses)


def plan_courses(
    part: Part, plybook: PlyBook, *, step_m: float = 0.005, min_length_m: float = 0.1,
    trace_step_m: float = 0.02,
) -> tuple[tuple[Course, ...], ...]:
    """Courses of every ply of ``plybook``: one tuple per ply, in ply order."""
    return tuple(
        plan_ply_courses(part, ply, ply_index=i, step_m=step_m, min_length_m=min_length_m,
                         trace_step_m=trace_step_m)
        for i, ply in enumerate(plybook.plies)
    )
