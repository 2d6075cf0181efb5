"""The part library: layup surfaces with a (u, v) chart, placed in the cell on their mould.

A :class:`Part` is a surface in its own frame (the *part frame*) plus the transform
``T_world_part (4, 4)`` that places it in the cell. Every surface has a chart
``(u, v) in [0, 1]^2 -> point`` with analytic first derivatives, so courses can be traced on
the exact surface (points lie on the surface to rounding error) and the triangulated
``mesh`` is only for display and collision checks.

Conventions of the part frame: ``x`` is the 0-degree (reference) fibre direction and runs
along the rail (world x for the preset cells), ``z`` points out of the layup side, i.e. the
side the head comes from. Units are metres. By default a part lies on the preset cell's
upright mould, on its -y face (worked by rail_0's units): the part's x along world x, its
y up the face (world z), its layup side towards the robots (world -y); see
:func:`place_on_mould` and ``robots.config``.

Library (dimensions are the defaults of the constructors):

- ``wingcover``: upper skin of a tapered, swept, cambered wing box. Span 4.6 m along x
  (root at x = -2.3 m, tip at x = +2.3 m), chord 1.2 m at the root tapering linearly to
  0.8 m at the tip (1.0 m mid-span), leading edge swept back by 0.3 m over the span, camber
  (skin height above the chord plane) 40 mm at the root scaling with the chord (27 mm at the
  tip), peak at 1/3 of the chord. Two units on one rail share it: one span half each, and
  their zones meet mid-span, where a 90-degree course is 1.0 m long (3.8 s at 0.3 m/s).
- ``fuselage``: a cylindrical fuselage shell segment: radius 2.0 m (a single-aisle
  fuselage), length 3.0 m, 45 degrees of arc (1.53 m wide, its crown 0.15 m proud of the
  mould face), axis along x, convex side out. Larger arcs (``arc_deg`` up to 180, a full
  half-shell) are supported by the chart, but a half-shell stands a radius proud of the
  face, too close to the preset rail for a UR10 to fold onto; on the double-sided mould the
  units of the other rail lay its mirror image on the other face (worked from both sides).
- ``fuselage_half``: a whole fuselage half-shell, 180 degrees of arc, radius 1.0 m (a
  business-jet barrel, 2 m across) and 3.0 m long, laid crown up on the ``fuselage``
  layout's mandrel (``robots.fuselage_cell``) by 4 units: per side a floor-rail unit lays
  the side band and a gantry unit the crown band.
- ``coupon``: a flat 0.6 m x 0.4 m plate, for fast tests.
- a mesh file (STL/OBJ/PLY): the top (+z after the given rotation) of the mesh is the layup
  surface, charted as a height field over its bounding box.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from .errors import PartError, PartFileError

PART_NAMES = ("wingcover", "fuselage", "fuselage_half", "coupon")
MESH_SUFFIXES = (".stl", ".obj", ".ply")


class Surface(Protocol):
    """A chart of a layup surface in the part frame."""

    def evaluate(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``uv (N, 2)`` -> point ``(N, 3)``, ``dP/du (N, 3)``, ``dP/dv (N, 3)`` in metres."""
        ...

    def inside(self, uv: np.ndarray) -> np.ndarray:
        """``uv (N, 2)`` -> ``(N,)`` bool: the point lies on the part (not beyond its edge)."""
        ...


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of ``(K, 3)`` arrays (much faster than ``np.cross`` for small K)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _unit_square(uv: np.ndarray) -> np.ndarray:
    return np.all((uv >= 0.0) & (uv <= 1.0), axis=-1)


@dataclass(frozen=True)
class PlateSurface:
    """Flat rectangular plate ``length_x_m`` x ``width_y_m`` centred on the part origin."""

    convex_domain = True  # the chart domain is the unit square

    length_x_m: float = 0.6
    width_y_m: float = 0.4

    def evaluate(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        uv = np.atleast_2d(uv)
        n = len(uv)
        p = np.zeros((n, 3))
        p[:, 0] = (uv[:, 0] - 0.5) * self.length_x_m
        p[:, 1] = (uv[:, 1] - 0.5) * self.width_y_m
        pu = np.zeros((n, 3))
        pu[:, 0] = self.length_x_m
        pv = np.zeros((n, 3))
        pv[:, 1] = self.width_y_m
        return p, pu, pv

    def inside(self, uv: np.ndarray) -> np.ndarray:
        return _unit_square(np.atleast_2d(uv))


@dataclass(frozen=True)
class WingSurface:
    """Upper skin of a tapered, swept, cambered wing: ``u`` spanwise, ``v`` chordwise.

    ``x = (u - 1/2) span``; ``y = sweep u + v c(u)`` with ``c(u)`` linear from root to tip
    chord; ``z = camber(u) f(v)`` with ``f(v) = 27/4 v (1 - v)^2`` (peak 1 at v = 1/3) and
    the camber scaling with the chord. The chord plane is ``z = 0``.
    """

    convex_domain = True  # the chart domain is the unit square

    span_m: float = 4.6
    root_chord_m: float = 1.2
    tip_chord_m: float = 0.8
    sweep_m: float = 0.3
    root_camber_m: float = 0.04

    def _chord(self, u):
        return self.root_chord_m + (self.tip_chord_m - self.root_chord_m) * u

    def evaluate(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        uv = np.atleast_2d(uv)
        u, v = uv[:, 0], uv[:, 1]
        c = self._chord(u)
        dc = self.tip_chord_m - self.root_chord_m
        h = self.root_camber_m * c / self.root_chord_m
        dh = self.root_camber_m * dc / self.root_chord_m
        f = 6.75 * v * (1.0 - v) ** 2
        df = 6.75 * (1.0 - v) * (1.0 - 3.0 * v)
        p = np.stack([(u - 0.5) * self.span_m, self.sweep_m * u + v * c, h * f], axis=1)
        pu = np.stack([np.full_like(u, self.span_m), self.sweep_m + v * dc, dh * f], axis=1)
        pv = np.stack([np.zeros_like(u), c, h * df], axis=1)
        return p, pu, pv

    def inside(self, uv: np.ndarray) -> np.ndarray:
        return _unit_square(np.atleast_2d(uv))


@dataclass(frozen=True)
class CylinderShellSurface:
    """Cylindrical shell about the x axis, apex up: ``u`` axial, ``v`` around the hoop.

    ``x = (u - 1/2) length``, angle ``theta = (v - 1/2) arc`` from the apex,
    ``y = R sin(theta)``, ``z = R cos(theta)``; the outside is the layup side.
    """

    convex_domain = True  # the chart domain is the unit square

    radius_m: float = 2.0
    length_m: float = 3.0
    arc_deg: float = 45.0

    def evaluate(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        uv = np.atleast_2d(uv)
        u, v = uv[:, 0], uv[:, 1]
        arc = np.deg2rad(self.arc_deg)
        th = (v - 0.5) * arc
        r = self.radius_m
        p = np.stack([(u - 0.5) * self.length_m, r * np.sin(th), r * np.cos(th)], axis=1)
        pu = np.zeros_like(p)
        pu[:, 0] = self.length_m
        pv = np.stack([np.zeros_like(u), r * arc * np.cos(th), -r * arc * np.sin(th)], axis=1)
        return p, pu, pv

    def inside(self, uv: np.ndarray) -> np.ndarray:
        return _unit_square(np.atleast_2d(uv))


@dataclass(frozen=True, eq=False)
class MeshHeightSurface:
    """The top of a triangle mesh, charted as a height field over its x-y bounding box.

    ``(u, v)`` maps linearly to ``(x, y)`` over the box; the point is the highest mesh hit of
    a vertical ray (computed in float64 on the hit triangle). Outside the mesh's footprint the
    chart continues on the least-squares plane of the mesh so courses can be traced up to the
    edge and clipped there (``inside`` is False there).
    """

    vertices: np.ndarray  # (V, 3) part frame, metres
    faces: np.ndarray  # (F, 3) int
    lo_xy: np.ndarray = field(init=False)  # (2,)
    size_xy: np.ndarray = field(init=False)  # (2,)
    plane: np.ndarray = field(init=False)  # (3,) z = a x + b y + c

    def __post_init__(self):
        v = np.asarray(self.vertices, dtype=float)
        lo, hi = v[:, :2].min(axis=0), v[:, :2].max(axis=0)
        a = np.c_[v[:, :2], np.ones(len(v))]
        plane = np.linalg.lstsq(a, v[:, 2], rcond=None)[0]
        object.__setattr__(self, "lo_xy", lo)
        object.__setattr__(self, "size_xy", np.maximum(hi - lo, 1e-9))
        object.__setattr__(self, "plane", plane)

    def _mesh(self):
        cached = self.__dict__.get("_trimesh")
        if cached is None:
            import trimesh

            cached = trimesh.Trimesh(self.vertices, self.faces, process=False)
            self.__dict__["_trimesh"] = cached
        return cached

    def _hit(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """xy (N, 2), triangle index (N,) (-1 for none), z (N,)."""
        xy = self.lo_xy + uv * self.size_xy
        mesh = self._mesh()
        top = mesh.bounds[1, 2] + 1.0
        origins = np.c_[xy, np.full(len(xy), top)]
        dirs = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
        tri = np.full(len(xy), -1, dtype=np.int64)
        z = np.full(len(xy), np.nan)
        idx_tri, idx_ray, locs = mesh.ray.intersects_id(
            origins, dirs, multiple_hits=True, return_locations=True
        )
        if len(idx_ray):
            # highest hit per ray
            order = np.lexsort((-locs[:, 2], idx_ray))
            idx_ray, idx_tri = idx_ray[order], idx_tri[order]
            first = np.r_[True, idx_ray[1:] != idx_ray[:-1]]
            tri[idx_ray[first]] = idx_tri[first]
        ok = tri >= 0
        if ok.any():
            # exact float64 height on the triangle's plane
            fn = mesh.face_normals[tri[ok]]
            p0 = mesh.vertices[mesh.faces[tri[ok], 0]]
            nz = np.where(np.abs(fn[:, 2]) < 1e-12, 1e-12, fn[:, 2])
            dx, dy = xy[ok, 0] - p0[:, 0], xy[ok, 1] - p0[:, 1]
            z[ok] = p0[:, 2] - (fn[:, 0] * dx + fn[:, 1] * dy) / nz
        return xy, tri, z

    def evaluate(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        uv = np.atleast_2d(np.asarray(uv, dtype=float))
        xy, tri, z = self._hit(uv)
        a, b, c = self.plane
        gx = np.full(len(uv), a)
        gy = np.full(len(uv), b)
        ok = tri >= 0
        if ok.any():
            fn = self._mesh().face_normals[tri[ok]]
            nz = np.where(np.abs(fn[:, 2]) < 1e-12, 1e-12, fn[:, 2])
            gx[ok] = -fn[:, 0] / nz
            gy[ok] = -fn[:, 1] / nz
        z = np.where(ok, z, a * xy[:, 0] + b * xy[:, 1] + c)
        p = np.c_[xy, z]
        sx, sy = self.size_xy
        pu = np.c_[np.full(len(uv), sx), np.zeros(len(uv)), gx * sx]
        pv = np.c_[np.zeros(len(uv)), np.full(len(uv), sy), gy * sy]
        return p, pu, pv

    def inside(self, uv: np.ndarray) -> np.ndarray:
        uv = np.atleast_2d(np.asarray(uv, dtype=float))
        return _unit_square(uv) & (self._hit(uv)[1] >= 0)

    def _top_vertex_normals(self) -> np.ndarray:
        """``(V, 3)`` area-weighted vertex normals of the upward faces only (the layup side),
        so the sides of a solid do not bend the normals at its edges."""
        cached = self.__dict__.get("_top_normals")
        if cached is None:
            mesh = self._mesh()
            fn = mesh.face_normals * mesh.area_faces[:, None]
            fn[mesh.face_normals[:, 2] <= 0.05] = 0.0
            cached = np.zeros((len(mesh.vertices), 3))
            for k in range(3):
                np.add.at(cached, mesh.faces[:, k], fn)
            norm = np.linalg.norm(cached, axis=1, keepdims=True)
            cached = np.where(norm > 0, cached / np.maximum(norm, 1e-300), [0.0, 0.0, 1.0])
            self.__dict__["_top_normals"] = cached
        return cached

    def smooth_normals(self, uv: np.ndarray) -> np.ndarray:
        """``(N, 3)`` unit normals interpolated from the vertex normals (barycentric in x-y),
        so the tool turns smoothly across triangle edges; the fitted plane's off the mesh."""
        uv = np.atleast_2d(np.asarray(uv, dtype=float))
        xy, tri, _ = self._hit(uv)
        a, b, _ = self.plane
        n = np.tile(np.array([-a, -b, 1.0]) / np.sqrt(a * a + b * b + 1.0), (len(uv), 1))
        ok = tri >= 0
        if ok.any():
            mesh = self._mesh()
            corners = mesh.vertices[mesh.faces[tri[ok]]][:, :, :2]  # (K, 3, 2)
            vn = self._top_vertex_normals()[mesh.faces[tri[ok]]]  # (K, 3, 3)
            e1, e2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
            d = xy[ok] - corners[:, 0]
            det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
            det = np.where(np.abs(det) < 1e-18, 1e-18, det)
            w1 = (d[:, 0] * e2[:, 1] - d[:, 1] * e2[:, 0]) / det
            w2 = (e1[:, 0] * d[:, 1] - e1[:, 1] * d[:, 0]) / det
            w = np.clip(np.stack([1.0 - w1 - w2, w1, w2], axis=1), 0.0, 1.0)
            m = np.einsum("kj,kjc->kc", w, vn)
            m *= np.sign(m[:, 2:3] + 1e-12)  # the layup side is +z
            n[ok] = m / np.linalg.norm(m, axis=1, keepdims=True)
        return n


@dataclass(frozen=True, eq=False)
class Part:
    """A layup surface placed in the cell.

    ``surface`` is the chart in the part frame, ``T_world_part (4, 4)`` places it,
    ``vertices (V, 3)`` / ``faces (F, 3)`` the triangulated surface in the part frame
    (display and collision), ``reference_axis (3,)`` the 0-degree fibre direction in the part
    frame (the rosette, projected onto the surface), ``description`` its dimensions,
    ``mould_side`` the mould face it lies on (-1 or +1, see :func:`place_on_mould`) or 0 for
    a free placement. On a double-sided mould, units working the other face lay the same
    part mirrored onto their face (``place_on_mould(part, -part.mould_side)``).
    """

    name: str
    surface: Surface
    T_world_part: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    reference_axis: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    description: str = ""
    mould_side: int = 0

    def __post_init__(self):
        t = np.asarray(self.T_world_part, dtype=float)
        if t.shape != (4, 4) or not np.allclose(t[3], [0, 0, 0, 1]):
            raise PartError(f"part {self.name!r}: T_world_part must be a (4, 4) rigid transform")
        r = t[:3, :3]
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise PartError(f"part {self.name!r}: T_world_part rotation is not a proper rotation")
        object.__setattr__(self, "T_world_part", t)

    def placed(self, T_world_part: np.ndarray) -> Part:
        """The same part at another (free) placement ``T_world_part (4, 4)``."""
        return dataclasses.replace(self, T_world_part=np.asarray(T_world_part, dtype=float),
                                   mould_side=0)

    @property
    def vertices_world(self) -> np.ndarray:
        """``(V, 3)`` mesh vertices in the world frame."""
        r, p = self.T_world_part[:3, :3], self.T_world_part[:3, 3]
        return self.vertices @ r.T + p

    def mesh_world(self):
        """The triangulated surface as a ``trimesh.Trimesh`` in the world frame."""
        import trimesh

        return trimesh.Trimesh(self.vertices_world, self.faces, process=False)

    def evaluate(self, uv: np.ndarray) -> SurfacePoints:
        """World point, unit normal (layup side) and chart tangents at ``uv (N, 2)``."""
        uv = np.atleast_2d(np.asarray(uv, dtype=float))
        p, pu, pv = self.surface.evaluate(uv)
        r, o = self.T_world_part[:3, :3], self.T_world_part[:3, 3]
        smooth = getattr(self.surface, "smooth_normals", None)
        if smooth is not None:  # meshes: interpolated vertex normals
            n = smooth(uv)
        else:
            n = _cross(pu, pv)
            n /= np.linalg.norm(n, axis=1, keepdims=True)
        return SurfacePoints(p @ r.T + o, n @ r.T, pu @ r.T, pv @ r.T)

    def inside(self, uv: np.ndarray) -> np.ndarray:
        """``(N,)`` bool: ``uv (N, 2)`` lies on the part."""
        return self.surface.inside(np.atleast_2d(np.asarray(uv, dtype=float)))

    @property
    def reference_axis_world(self) -> np.ndarray:
        """``(3,)`` 0-degree direction in the world frame (before projection on the surface)."""
        return self.T_world_part[:3, :3] @ self.reference_axis


@dataclass(frozen=True)
class SurfacePoints:
    """Surface samples in the world frame: ``p, n, du, dv`` each ``(N, 3)`` (m, unit, m)."""

    p: np.ndarray
    n: np.ndarray
    du: np.ndarray
    dv: np.ndarray


def triangulate(surface: Surface, n_u: int, n_v: int) -> tuple[np.ndarray, np.ndarray]:
    """Grid-triangulate a chart over the unit square: ``vertices (n_u n_v, 3)``, ``faces``."""
    u, v = np.meshgrid(np.linspace(0, 1, n_u), np.linspace(0, 1, n_v), indexing="ij")
    p = surface.evaluate(np.c_[u.ravel(), v.ravel()])[0]
    idx = np.arange(n_u * n_v).reshape(n_u, n_v)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    # orient faces so their normal points to the layup side (the chart's du x dv)
    pu, pv = surface.evaluate(np.c_[u.ravel(), v.ravel()])[1:]
    n_chart = np.cross(pu, pv)
    e1, e2 = p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]]
    flip = np.einsum("ij,ij->i", np.cross(e1, e2), n_chart[faces[:, 0]]) < 0
    faces[flip] = faces[flip][:, ::-1]
    return p, faces.astype(np.int64)


def _translation(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def T_face_part_centred(vertices: np.ndarray, standoff_m: float = 0.0) -> np.ndarray:
    """Part pose (4, 4) on a mould face frame: the footprint's x-y centre on the face
    centre, the lowest point ``standoff_m`` off the face (the face frame's z is its normal)."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    return _translation(-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2] + standoff_m)


def mould_face_pose(side: int = -1, mould=None) -> np.ndarray:
    """World pose (4, 4) of a mould face (``robots.T_world_mould_face``; default mould)."""
    from robots.config import MouldConfig, T_world_mould_face

    return T_world_mould_face(MouldConfig() if mould is None else mould, side)


def place_on_mould(part: Part, side: int = -1, mould=None, standoff_m: float = 0.0) -> Part:
    """``part`` laid on mould face ``side`` (-1: the face towards -y, +1) of ``mould``.

    The part frame's x runs along the face frame's x (the span), its layup side (+z) faces
    away from the mould. ``mould`` is a ``robots.MouldConfig`` (default: the preset mould).
    """
    if side not in (-1, 1):
        raise PartError(f"part {part.name!r}: mould side must be -1 or +1, got {side!r}")
    T = mould_face_pose(side, mould) @ T_face_part_centred(part.vertices, standoff_m)
    return dataclasses.replace(part, T_world_part=T, mould_side=side)


def wingcover(T_world_part: np.ndarray | None = None, **dims: float) -> Part:
    """The default part: a tapered, swept, cambered upper wing skin (see module docstring)."""
    surface = _build(WingSurface, "wingcover", dims)
    verts, faces = triangulate(surface, 185, 61)
    desc = (
        f"wing cover: span {surface.span_m} m, chord {surface.root_chord_m} -> "
        f"{surface.tip_chord_m} m, sweep {surface.sweep_m} m, camber {surface.root_camber_m} m"
    )
    return _finish(Part("wingcover", surface, np.eye(4), verts, faces, description=desc),
                   T_world_part)


def fuselage(T_world_part: np.ndarray | None = None, **dims: float) -> Part:
    """A cylindrical fuselage shell segment, axis along x, convex side out (module docstring)."""
    surface = _build(CylinderShellSurface, "fuselage", dims)
    verts, faces = triangulate(surface, 61, 257)
    desc = (
        f"fuselage shell: radius {surface.radius_m} m, length {surface.length_m} m, "
        f"arc {surface.arc_deg} deg"
    )
    return _finish(Part("fuselage", surface, np.eye(4), verts, faces, description=desc),
                   T_world_part)


def fuselage_half(T_world_part: np.ndarray | None = None, **dims: float) -> Part:
    """A fuselage half-shell (module docstring): radius 1.0 m, 3.0 m long, 180 degrees."""
    dims = {"radius_m": 1.0, "length_m": 3.0, "arc_deg": 180.0, **dims}
    return dataclasses.replace(fuselage(T_world_part, **dims), name="fuselage_half")


def coupon(T_world_part: np.ndarray | None = None, **dims: float) -> Part:
    """A small flat plate (default 0.6 m x 0.4 m) for fast tests."""
    surface = _build(PlateSurface, "coupon", dims)
    verts, faces = triangulate(surface, 2, 2)
    desc = f"flat coupon: {surface.length_x_m} m x {surface.width_y_m} m"
    return _finish(Part("coupon", surface, np.eye(4), verts, faces, description=desc),
                   T_world_part)


def _build(cls, name: str, dims: dict):
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(dims) - names)
    if unknown:
        raise PartError(f"part {name!r}: unknown dimension(s) {unknown}; known: {sorted(names)}")
    for key, value in dims.items():
        if not np.isfinite(value) or (value <= 0 and key not in ("sweep_m", "root_camber_m")):
            raise PartError(f"part {name!r}: dimension {key} = {value} must be positive")
    surface = cls(**{k: float(v) for k, v in dims.items()})
    if isinstance(surface, CylinderShellSurface) and not 0 < surface.arc_deg <= 180:
        raise PartError(f"part {name!r}: arc_deg = {surface.arc_deg} must be in (0, 180]")
    return surface


def _finish(part: Part, T_world_part) -> Part:
    """Default placement: on the preset mould's -y face (worked by rail_0's units)."""
    if T_world_part is None:
        return place_on_mould(part, -1)
    return part.placed(T_world_part)


def rotation_rpy(rpy_deg: tuple[float, float, float]) -> np.ndarray:
    """``(3, 3)`` rotation from roll, pitch, yaw in degrees (fixed axes x, y, z: R = Rz Ry Rx)."""
    r, p, y = np.deg2rad(np.asarray(rpy_deg, dtype=float))
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def load_part_mesh(
    path: str | Path,
    *,
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0),
    scale: float = 1.0,
    T_world_part: np.ndarray | None = None,
) -> Part:
    """A user part from an STL/OBJ/PLY file.

    The mesh is scaled by ``scale`` (e.g. 0.001 for a file in millimetres), rotated by
    ``rpy_deg`` so that its layup side faces +z, and recentred so that the part frame origin
    is the centre of its x-y footprint at its lowest point. ``T_world_part`` defaults to the
    preset mould's -y face (:func:`place_on_mould`).
    """
    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise PartFileError(
            f"{path}: unsupported part file type {path.suffix!r}; use STL, OBJ or PLY"
        )
    if not path.is_file():
        raise PartFileError(f"{path}: part mesh file not found")
    if not (np.isfinite(scale) and scale > 0):
        raise PartError(f"{path}: scale {scale} must be positive")
    import trimesh

    try:
        loaded = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # trimesh raises many kinds on corrupt files
        raise PartFileError(f"{path}: cannot read the mesh ({type(exc).__name__}: {exc})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise PartFileError(f"{path}: the file holds no triangles")
    v = np.asarray(loaded.vertices, dtype=float) * scale
    if not np.all(np.isfinite(v)):
        raise PartFileError(f"{path}: the mesh has non-finite vertex coordinates")
    v = v @ rotation_rpy(rpy_deg).T
    lo, hi = v.min(axis=0), v.max(axis=0)
    extent = float(np.max(hi[:2] - lo[:2]))
    if not 0.05 <= extent <= 50.0:
        raise PartFileError(
            f"{path}: footprint {extent:.4g} m is not a plausible part size (0.05-50 m);"
            " set scale (0.001 for millimetres) or the orientation rpy_deg"
        )
    v = v - np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    faces = np.asarray(loaded.faces, dtype=np.int64)
    surface = MeshHeightSurface(v, faces)
    size = hi - lo
    desc = f"mesh part {path.name}: {size[0]:.3f} x {size[1]:.3f} x {size[2]:.3f} m"
    return _finish(Part(path.stem, surface, np.eye(4), v, faces, description=desc), T_world_part)


def make_part(name: str, T_world_part: np.ndarray | None = None, **options) -> Part:
    """A part by library name (``wingcover``, ``fuselage``, ``coupon``) or mesh file path.

    ``options`` are the dimensions of a library part (e.g. ``span_m=5.0``) or, for a mesh
    file, ``rpy_deg`` and ``scale``.
    """
    builders = {"wingcover": wingcover, "fuselage": fuselage, "fuselage_half": fuselage_half,
                "coupon": coupon}
    if name in builders:
        return builders[name](T_world_part, **options)
    if Path(name).suffix.lower() in MESH_SUFFIXES:
        return load_part_mesh(name, T_world_part=T_world_part, **options)
    raise PartError(
        f"unknown part {name!r}: use one of {list(PART_NAMES)} or a mesh file (.stl, .obj, .ply)"
    )
