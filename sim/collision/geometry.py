"""Per-link bounding geometry for exact culling: capsules and a sphere tree over triangles.

Everything here is computed once per link, in the link's mesh frame, with numpy:

- an outer capsule (segment ``p0, p1`` and ``radius`` m) that contains every triangle (it
  contains every vertex and is convex), used to cull whole blocks of time steps;
- an oriented bounding box (``obb_centre``, ``obb_axes`` columns, ``obb_half`` extents m) that
  contains every vertex (so every triangle: a box is convex), the tighter bound for box-like
  links (carriages, risers) whose capsule is far too fat; see :func:`fit_obb`;
- convex parts: the largest subtrees of the sphere tree with at most ``PART_TRIANGLES``
  triangles, each with the vertices of the convex hull of its triangles, for the hull distance
  lower bound (:func:`sim.collision.distance.hull_gap`) that certifies near misses without
  comparing triangles (a link is the union of its parts, each inside its hull);
- a bounding sphere (``centre``, ``radius``) used by the per-step motion bound;
- a binary sphere tree over the triangles (each node's sphere contains all vertices of its
  triangles), used by the exact thresholded triangle test in :mod:`sim.collision.fast`.

Links are plain objects with ``vertices (V, 3)`` and ``faces (F, 3)`` (``robots.MeshBody`` or
anything shaped like it); :class:`LinkSet` packs a robot's links into flat arrays that can be
sent to worker processes and numba kernels.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import CollisionInputError

LEAF_TRIANGLES = 4
PART_TRIANGLES = 128
# Covering radii are inflated by this much (m) so rounding never makes a bound too tight.
COVER_PAD_M = 1e-9


@dataclass(frozen=True)
class LinkSet:
    """The collision links of one robot as flat arrays (all in each link's mesh frame, m).

    ``vertices (NV, 3)``, ``faces (NF, 3)`` (indices into ``vertices``),
    ``face_start (L + 1,)`` (faces of link l are ``face_start[l]:face_start[l + 1]``);
    capsules ``cap_p0, cap_p1 (L, 3)``, ``cap_radius (L,)``; bounding spheres
    ``sphere_centre (L, 3)``, ``sphere_radius (L,)``; capsule tree ``node_p0, node_p1 (N, 3)``,
    ``node_radius (N,)``, ``node_left, node_right (N,)`` (-1 at leaves), ``node_first,
    node_count (N,)`` (leaf triangles ``tri_order[first:first + count]``), ``link_root (L,)``;
    per-triangle capsules ``tri_p0, tri_p1 (NF, 3)``, ``tri_radius (NF,)``; oriented boxes
    ``obb_centre (L, 3)``, ``obb_axes (L, 3, 3)`` (orthonormal columns), ``obb_half (L, 3)``;
    convex parts: ``part_start (L + 1,)`` (parts of link l are ``part_start[l]:part_start[l +
    1]``), ``part_node (P,)`` (the tree node holding a part's triangles), ``part_hull (P + 1,)``
    (the hull vertices of part p are ``hull_vertices[part_hull[p]:part_hull[p + 1]]``),
    ``hull_vertices (NH, 3)``.
    """

    names: tuple[str, ...]
    vertices: np.ndarray
    faces: np.ndarray
    face_start: np.ndarray
    cap_p0: np.ndarray
    cap_p1: np.ndarray
    cap_radius: np.ndarray
    sphere_centre: np.ndarray
    sphere_radius: np.ndarray
    node_p0: np.ndarray
    node_p1: np.ndarray
    node_radius: np.ndarray
    node_left: np.ndarray
    node_right: np.ndarray
    node_first: np.ndarray
    node_count: np.ndarray
    tri_order: np.ndarray
    link_root: np.ndarray
    tri_p0: np.ndarray
    tri_p1: np.ndarray
    tri_radius: np.ndarray
    obb_centre: np.ndarray
    obb_axes: np.ndarray
    obb_half: np.ndarray
    part_start: np.ndarray
    part_node: np.ndarray
    part_hull: np.ndarray
    hull_vertices: np.ndarray

    @property
    def n_links(self) -> int:
        return len(self.names)

    def link_mesh(self, link: int) -> tuple[np.ndarray, np.ndarray]:
        """``(vertices (V, 3), faces (F, 3))`` of one link, faces indexing its own vertices."""
        faces = self.faces[self.face_start[link]:self.face_start[link + 1]]
        used = np.unique(faces)
        remap = np.full(len(self.vertices), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        return self.vertices[used], remap[faces]

    def fingerprint(self) -> bytes:
        """Bytes that identify the geometry (for checkpoint headers)."""
        return b"".join(np.ascontiguousarray(a).tobytes() for a in (
            self.vertices, self.faces, self.face_start)) + "|".join(self.names).encode()


def fit_capsule(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """A capsule containing all ``vertices (V, 3)``: axis along the principal direction, caps
    pulled in as far as the radius allows. Returns ``(p0 (3,), p1 (3,), radius)`` m."""
    v = np.asarray(vertices, float)
    centre = v.mean(axis=0)
    if len(v) > 2:
        _, _, vt = np.linalg.svd(v - centre, full_matrices=False)
        axis = vt[0]
    else:
        axis = np.array([1.0, 0.0, 0.0])
    s = (v - centre) @ axis
    perp = np.linalg.norm((v - centre) - s[:, None] * axis, axis=1)
    r = float(perp.max())
    slack = np.sqrt(np.maximum(r * r - perp * perp, 0.0))
    t0, t1 = float((s + slack).min()), float((s - slack).max())
    if t0 > t1:  # rounder than long: the caps cross, use a sphere on the axis
        t0 = t1 = 0.5 * (t0 + t1)
    p0, p1 = centre + t0 * axis, centre + t1 * axis
    radius = float(_point_segment_distances(v, p0, p1).max()) + COVER_PAD_M
    return p0, p1, radius


def fit_obb(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An oriented box containing all ``vertices (V, 3)``: the smaller (by volume) of the box
    on the mesh frame's axes and the box on the principal axes. Returns ``centre (3,)``,
    ``axes (3, 3)`` (orthonormal columns) and ``half (3,)`` extents m, padded by
    ``COVER_PAD_M`` so that rounding never makes the box too small."""
    v = np.asarray(vertices, float)
    candidates = [np.eye(3)]
    if len(v) > 3:
        _, _, vt = np.linalg.svd(v - v.mean(axis=0), full_matrices=False)
        if vt.shape[0] == 3:
            q, _ = np.linalg.qr(vt.T)
            candidates.append(q)
    best = None
    for axes in candidates:
        s = v @ axes
        lo, hi = s.min(axis=0), s.max(axis=0)
        half = 0.5 * (hi - lo)
        centre = axes @ (0.5 * (hi + lo))
        # the exact containment margin after rounding, plus the pad
        local = (v - centre) @ axes
        half = np.maximum(half, np.abs(local).max(axis=0)) + COVER_PAD_M
        vol = float(np.prod(half))
        if best is None or vol < best[0] - 1e-15:
            best = (vol, centre, np.ascontiguousarray(axes), half)
    return best[1], best[2], best[3]


def hull_points(vertices: np.ndarray) -> np.ndarray:
    """The vertices of the convex hull of ``vertices (V, 3)`` (qhull), or all of them when
    qhull cannot build a hull (flat or tiny sets): the support function is the same either way,
    the hull only has fewer points to scan."""
    v = np.asarray(vertices, float)
    if len(v) > 4:
        from scipy.spatial import ConvexHull, QhullError

        try:
            return np.ascontiguousarray(v[np.sort(ConvexHull(v).vertices)])
        except (QhullError, ValueError):
            pass
    return np.ascontiguousarray(v)


def obb_corners(links: LinkSet) -> np.ndarray:
    """The 8 corners of every link's box in its mesh frame: ``(L, 8, 3)`` m."""
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    return links.obb_centre[:, None, :] + np.einsum(
        "lij,lkj->lki", links.obb_axes, signs[None] * links.obb_half[:, None])


def _point_segment_distances(points: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    d = p1 - p0
    dd = float(d @ d)
    t = np.zeros(len(points)) if dd == 0.0 else np.clip((points - p0) @ d / dd, 0.0, 1.0)
    return np.linalg.norm(points - (p0 + t[:, None] * d), axis=1)


def triangle_capsules(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per triangle ``tri (F, 3, 3)``: a capsule on its longest edge through the third vertex
    (it contains the triangle). Returns ``p0, p1 (F, 3)``, ``radius (F,)`` m."""
    edges = np.stack([tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 1], tri[:, 0] - tri[:, 2]], 1)
    k = np.argmax(np.linalg.norm(edges, axis=-1), axis=1)
    rows = np.arange(len(tri))
    p0, p1, opposite = tri[rows, k], tri[rows, (k + 1) % 3], tri[rows, (k + 2) % 3]
    d = p1 - p0
    dd = np.einsum("ij,ij->i", d, d)
    t = np.clip(np.einsum("ij,ij->i", opposite - p0, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    radius = np.linalg.norm(opposite - (p0 + t[:, None] * d), axis=1) + COVER_PAD_M
    return p0, p1, radius


def _sphere_of(points: np.ndarray) -> tuple[np.ndarray, float]:
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    return centre, float(np.linalg.norm(points - centre, axis=1).max()) + COVER_PAD_M


def _build_tree(tri_vertices: np.ndarray, first_face: int, nodes: list, order: list) -> int:
    """Append a capsule tree over triangles ``tri_vertices (F, 3, 3)`` to ``nodes``; return its
    root index. Splits at the median of triangle centroids along the widest axis."""
    centroids = tri_vertices.mean(axis=1)

    def build(idx: np.ndarray) -> int:
        p0, p1, radius = fit_capsule(tri_vertices[idx].reshape(-1, 3))
        me = len(nodes)
        nodes.append([(p0, p1), radius, -1, -1, 0, 0])
        if len(idx) <= LEAF_TRIANGLES:
            nodes[me][4], nodes[me][5] = len(order), len(idx)
            order.extend(int(first_face + i) for i in idx)
            return me
        c = centroids[idx]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        idx = idx[np.argsort(c[:, axis], kind="stable")]
        half = len(idx) // 2
        left = build(idx[:half])
        right = build(idx[half:])
        nodes[me][2], nodes[me][3] = left, right
        return me

    return build(np.arange(len(tri_vertices)))


def _parts(nodes: list, order: list, root: int, tri_vertices: np.ndarray, first_face: int,
           max_triangles: int) -> tuple[list[int], list[np.ndarray]]:
    """The largest subtrees under ``root`` with at most ``max_triangles`` triangles (or leaves):
    their node indices and the hull vertices of their triangles ``tri_vertices (F, 3, 3)``."""
    def faces_under(n: int) -> list[int]:
        if nodes[n][2] < 0:
            return order[nodes[n][4]:nodes[n][4] + nodes[n][5]]
        return faces_under(nodes[n][2]) + faces_under(nodes[n][3])

    part_nodes, hulls = [], []
    todo = [root]
    while todo:
        n = todo.pop()
        faces = faces_under(n)
        if len(faces) <= max_triangles or nodes[n][2] < 0:
            part_nodes.append(n)
            hulls.append(hull_points(tri_vertices[np.asarray(faces) - first_face].reshape(-1, 3)))
        else:
            todo += [nodes[n][3], nodes[n][2]]
    return part_nodes, hulls


def _check_link(link: Any, where: str) -> tuple[np.ndarray, np.ndarray]:
    try:
        v = np.asarray(link.vertices, dtype=np.float64)
        f = np.asarray(link.faces)
    except AttributeError:
        raise CollisionInputError(f"{where}: a link needs .vertices (V, 3) and .faces (F, 3)") \
            from None
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3 or not np.all(np.isfinite(v)):
        raise CollisionInputError(f"{where}: vertices must be finite (V >= 3, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or not np.issubdtype(f.dtype, np.integer):
        raise CollisionInputError(f"{where}: faces must be integer (F >= 1, 3), got {f.shape}")
    if f.min() < 0 or f.max() >= len(v):
        raise CollisionInputError(f"{where}: face indices outside 0..{len(v) - 1}")
    return v, f.astype(np.int64)


_PREPARED: dict[str, LinkSet] = {}
_PREPARED_MAX = 16


def prepare_links(links: Sequence[Any], robot: str = "robot") -> LinkSet:
    """Pack a robot's collision links (objects with ``vertices``/``faces``) into a LinkSet.
    Units built from the same meshes share one (cached by content: the trees and hulls take
    seconds to build)."""
    if len(links) == 0:
        raise CollisionInputError(f"{robot}: no collision links")
    checked = [_check_link(link, f"{robot} link {k} ({getattr(link, 'name', f'link{k}')})")
               for k, link in enumerate(links)]
    h = hashlib.sha256()
    for k, (link, (v, f)) in enumerate(zip(links, checked, strict=True)):
        h.update(str(getattr(link, "name", f"link{k}")).encode() + b"\0")
        h.update(np.ascontiguousarray(v).tobytes() + b"|" + np.ascontiguousarray(f).tobytes())
    key = h.hexdigest()
    if key not in _PREPARED:
        if len(_PREPARED) >= _PREPARED_MAX:
            _PREPARED.pop(next(iter(_PREPARED)))
        _PREPARED[key] = _prepare_links(links, robot)
    return _PREPARED[key]


def _prepare_links(links: Sequence[Any], robot: str) -> LinkSet:
    names, all_v, all_f, face_start = [], [], [], [0]
    p0s, p1s, caps, sc, sr, roots = [], [], [], [], [], []
    oc, oa, oh = [], [], []
    part_start, part_node, hulls = [0], [], []
    nodes: list = []
    order: list = []
    n_vertices = 0
    for k, link in enumerate(links):
        name = str(getattr(link, "name", f"link{k}"))
        v, f = _check_link(link, f"{robot} link {k} ({name})")
        used = v[np.unique(f)]
        p0, p1, r = fit_capsule(used)
        centre, radius = _sphere_of(used)
        c, ax, h = fit_obb(used)
        oc.append(c)
        oa.append(ax)
        oh.append(h)
        roots.append(_build_tree(v[f], face_start[-1], nodes, order))
        pn, ph = _parts(nodes, order, roots[-1], v[f], face_start[-1], PART_TRIANGLES)
        part_node += pn
        hulls += ph
        part_start.append(len(part_node))
        names.append(name)
        all_v.append(v)
        all_f.append(f + n_vertices)
        n_vertices += len(v)
        face_start.append(face_start[-1] + len(f))
        p0s.append(p0)
        p1s.append(p1)
        caps.append(r)
        sc.append(centre)
        sr.append(radius)
    vertices = np.concatenate(all_v)
    faces = np.concatenate(all_f)
    tri_p0, tri_p1, tri_radius = triangle_capsules(vertices[faces])
    return LinkSet(
        names=tuple(names),
        vertices=vertices,
        faces=faces,
        tri_p0=tri_p0, tri_p1=tri_p1, tri_radius=tri_radius,
        face_start=np.asarray(face_start, dtype=np.int64),
        cap_p0=np.asarray(p0s), cap_p1=np.asarray(p1s), cap_radius=np.asarray(caps),
        sphere_centre=np.asarray(sc), sphere_radius=np.asarray(sr),
        node_p0=np.asarray([n[0][0] for n in nodes]),
        node_p1=np.asarray([n[0][1] for n in nodes]),
        node_radius=np.asarray([n[1] for n in nodes]),
        node_left=np.asarray([n[2] for n in nodes], dtype=np.int64),
        node_right=np.asarray([n[3] for n in nodes], dtype=np.int64),
        node_first=np.asarray([n[4] for n in nodes], dtype=np.int64),
        node_count=np.asarray([n[5] for n in nodes], dtype=np.int64),
        tri_order=np.asarray(order, dtype=np.int64),
        link_root=np.asarray(roots, dtype=np.int64),
        obb_centre=np.asarray(oc), obb_axes=np.asarray(oa), obb_half=np.asarray(oh),
        part_start=np.asarray(part_start, dtype=np.int64),
        part_node=np.asarray(part_node, dtype=np.int64),
        part_hull=np.cumsum([0] + [len(h) for h in hulls]).astype(np.int64),
        hull_vertices=np.concatenate(hulls),
    )


def check_poses(T_world_link: np.ndarray, n_links: int, robot: str) -> np.ndarray:
    """Validate ``T_world_link (T, L, 4, 4)``: shape, finiteness, rigid rotations."""
    T = np.asarray(T_world_link, dtype=np.float64)
    if T.ndim != 4 or T.shape[1:] != (n_links, 4, 4) or T.shape[0] == 0:
        raise CollisionInputError(
            f"{robot}: T_world_link must be (T, {n_links}, 4, 4) for its {n_links} collision "
            f"links, got {T.shape}")
    if not np.all(np.isfinite(T)):
        bad = np.argwhere(~np.isfinite(T).all(axis=(2, 3)))[0]
        raise CollisionInputError(f"{robot}: non-finite pose at step {bad[0]}, link {bad[1]}")
    R = T[..., :3, :3]
    err = np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max(axis=(2, 3))
    if err.max() > 1e-6:
        i, k = np.unravel_index(int(err.argmax()), err.shape)
        raise CollisionInputError(f"{robot}: pose of link {k} at step {i} is not a rotation "
                                  f"(|R R^T - I| = {err.max():.2g})")
    return np.ascontiguousarray(T)


def _posed_points(T_world_link: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points ``(L, K, 3)`` in each link's frame posed by ``T_world_link (T, L, 4, 4)`` ->
    ``(T, L, K, 3)`` world (one batched matmul; einsum's generic loop is far slower here)."""
    R, t = T_world_link[..., :3, :3], T_world_link[..., :3, 3]
    out = np.matmul(R, np.swapaxes(points, -1, -2)[None])  # (T, L, 3, K)
    return np.swapaxes(out, -1, -2) + t[:, :, None, :]


def world_capsules(links: LinkSet, T_world_link: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Capsule endpoints in the world per step: ``(P0, P1)`` each ``(T, L, 3)`` m."""
    P = _posed_points(T_world_link, np.stack([links.cap_p0, links.cap_p1], axis=1))
    return np.ascontiguousarray(P[:, :, 0]), np.ascontiguousarray(P[:, :, 1])


def world_obbs(links: LinkSet, T_world_link: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Box centres ``(T, L, 3)`` and axes ``(T, L, 3, 3)`` (columns) in the world per step."""
    C = _posed_points(T_world_link, links.obb_centre[:, None, :])[:, :, 0]
    Ax = np.matmul(T_world_link[..., :3, :3], links.obb_axes[None])
    return np.ascontiguousarray(C), np.ascontiguousarray(Ax)


def world_obb_corners(links: LinkSet, T_world_link: np.ndarray) -> np.ndarray:
    """The 8 box corners of every link in the world per step: ``(T, L, 8, 3)`` m."""
    return _posed_points(T_world_link, obb_corners(links))
