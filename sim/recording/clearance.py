"""Minimum distance between two robots along the executed states, with FCL, at the real geometry.

An FCL distance query between two UR10-class robots costs a few milliseconds, so querying
every frame of a 3000-frame schedule for every pair would take tens of seconds. Instead:

1. A per-frame *motion bound*: between frames f and f+1 no point of robot k moves farther
   than ``max_s |dt_s| + ||dR_s|| r_s`` (translation of shape s plus its rotation times its
   radius; ``||R1 - R0||_2 = sqrt(3 - tr(R1 R0^T))``). The distance between two rigid sets
   changes by at most the sum of both robots' bounds, so ``d`` is 1-Lipschitz in the
   cumulative motion ``C(f)``.
2. A walk that queries FCL where the robots have moved by a fraction of their distance since
   the last query (dense near contact, sparse when far apart), passing frames whose box
   bound (3.) alone keeps the distance above that fraction: the plotted time series.
3. A per-frame *box bound*: the smallest gap between the world boxes of any shape of one
   robot and any shape of the other (vectorised over all frames; the boxes hold the meshes,
   so it is a lower bound of the distance). It is tight where the nearest shapes are boxes
   that move little, e.g. two carriages held 0.1 m apart at their zone boundary while the
   arms move, where the motion bound alone is not.
4. Branch and bound: a frame f between two queried frames a and b satisfies
   ``d_f >= max(d_a - (C_f - C_a), d_b - (C_b - C_f), box bound_f, 0)``. Gaps in which that
   bound could beat the smallest distance found, or could hide a crossing of the clearance,
   are bisected until none can. The clearance verdict is exact to the frame and the minimum
   exact to a small tolerance (1 mm or 2 %), not sampled.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from robots.collision import PosedBodies
from robots.model import MeshBody


class PairClearance(NamedTuple):
    """FCL distances of one robot pair at the queried frames (sorted).

    ``frames int64 (E,)``, ``distance_m float64 (E,)`` (0 when touching or penetrating);
    ``min_distance_m`` and ``min_frame`` the exact minimum over all frames (to ``tol_m``);
    ``lower_bound_m float64 (F,)`` a certified lower bound of the distance at every frame.
    """

    frames: np.ndarray
    distance_m: np.ndarray
    min_distance_m: float
    min_frame: int
    lower_bound_m: np.ndarray


def motion_bound(T_world_shape: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
    """``float64 (F - 1,)``: how far any point of the shapes can move from frame f to f+1 [m].

    ``T_world_shape (F, S, 4, 4)``, ``radius_m (S,)``.
    """
    if T_world_shape.shape[0] < 2 or T_world_shape.shape[1] == 0:
        return np.zeros(max(T_world_shape.shape[0] - 1, 0))
    R0, R1 = T_world_shape[:-1, :, :3, :3], T_world_shape[1:, :, :3, :3]
    trace = np.einsum("fsij,fsij->fs", R1, R0)
    rotation = np.sqrt(np.clip(3.0 - trace, 0.0, None))
    translation = np.linalg.norm(T_world_shape[1:, :, :3, 3] - T_world_shape[:-1, :, :3, 3],
                                 axis=-1)
    return (translation + rotation * np.asarray(radius_m)[None, :]).max(axis=1)


def box_bound(bodies_a: PosedBodies, T_world_shape_a: np.ndarray, bodies_b: PosedBodies,
              T_world_shape_b: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """``float64 (F,)``: at every frame the smallest gap between the world boxes (of the
    local boxes' corners) of a shape of robot a and a shape of robot b [m], a lower bound of
    their distance. ``T_world_shape_* (F, S, 4, 4)``; ``chunk`` frames at a time."""
    from robots.collision import box_gaps

    n_frames = T_world_shape_a.shape[0]
    out = np.empty(n_frames)
    for start in range(0, n_frames, chunk):
        stop = min(start + chunk, n_frames)
        boxes_a = bodies_a.corner_boxes(T_world_shape_a[start:stop])  # (c, Sa, 2, 3)
        boxes_b = bodies_b.corner_boxes(T_world_shape_b[start:stop])  # (c, Sb, 2, 3)
        gaps = box_gaps(boxes_a[:, :, None], boxes_b[:, None, :])  # (c, Sa, Sb)
        out[start:stop] = gaps.reshape(stop - start, -1).min(axis=1)
    return out


def _frame_bound(frames: np.ndarray, values: np.ndarray, cumulative: np.ndarray,
                 boxes: np.ndarray) -> np.ndarray:
    """Certified lower bound of the distance at every frame from the queried ``frames``
    (sorted, with the first and the last frame) and their exact ``values``: the motion
    bound from the nearest queried frame on either side and the box bound; exact at the
    queried frames."""
    all_frames = np.arange(cumulative.size)
    right = np.clip(np.searchsorted(frames, all_frames, side="left"), 0, frames.size - 1)
    left = np.clip(right - 1, 0, frames.size - 1)
    right_is_exact = frames[right] == all_frames
    lower = np.maximum(values[left] - np.abs(cumulative - cumulative[frames[left]]),
                       values[right] - np.abs(cumulative[frames[right]] - cumulative))
    lower = np.maximum(np.maximum(lower, boxes), 0.0)
    return np.where(right_is_exact, values[right], lower)


def body_radii(bodies) -> np.ndarray:
    """``(S,)``: how far any vertex of each mesh lies from its frame's origin [m]."""
    return np.array([float(np.linalg.norm(b.vertices, axis=1).max()) for b in bodies])


def pair_clearance(shapes_a: tuple[MeshBody, ...], T_world_shape_a: np.ndarray,
                   shapes_b: tuple[MeshBody, ...], T_world_shape_b: np.ndarray,
                   clearance_m: float, rel_step: float = 0.25, min_step_m: float = 0.005,
                   tol_m: float = 1e-3, rel_tol: float = 0.02) -> PairClearance:
    """Minimum distance between robots a and b over the executed frames.

    ``T_world_shape_a (F, Sa, 4, 4)`` and ``T_world_shape_b (F, Sb, 4, 4)`` are the shapes'
    poses at the same frames (already time-warped). ``rel_step``: the walk queries FCL again
    once the robots have moved by this fraction of their last distance (at least
    ``min_step_m``). The minimum is exact to ``max(tol_m, rel_tol * minimum)``; whether the
    distance drops below ``clearance_m`` is decided exactly (to the frame).
    """
    n_frames = T_world_shape_a.shape[0]
    if T_world_shape_b.shape[0] != n_frames:
        raise ValueError("both robots need poses at the same frames")
    if not shapes_a or not shapes_b:
        inf = np.full(n_frames, np.inf)
        return PairClearance(np.zeros(0, np.int64), np.zeros(0), float("inf"), 0, inf)
    step = motion_bound(T_world_shape_a, body_radii(shapes_a)) + \
        motion_bound(T_world_shape_b, body_radii(shapes_b))
    cumulative = np.concatenate([[0.0], np.cumsum(step)])
    bodies_a, bodies_b = PosedBodies(shapes_a), PosedBodies(shapes_b)
    distances: dict[int, float] = {}

    def query(frame: int) -> float:
        if frame not in distances:
            bodies_a.place(T_world_shape_a[frame])
            bodies_b.place(T_world_shape_b[frame])
            distances[frame] = bodies_a.min_distance(bodies_b)
        return distances[frame]

    # The walk: dense where the robots are close, sparse where they are far apart; it
    # passes frames whose box bound alone keeps them within the step of the last distance.
    boxes = box_bound(bodies_a, T_world_shape_a, bodies_b, T_world_shape_b)
    frame = 0
    while frame < n_frames - 1:
        d = query(frame)
        margin = max(rel_step * d, min_step_m)
        reach = cumulative[frame] + margin
        frame = int(min(max(np.searchsorted(cumulative, reach, side="right") - 1, frame + 1),
                        n_frames - 1))
        below = np.flatnonzero(boxes[frame:] < d - margin)
        frame = n_frames - 1 if below.size == 0 else frame + int(below[0])
    query(n_frames - 1)

    # Branch and bound on the gaps between queried frames, on the per-frame bound.
    while True:
        frames = np.array(sorted(distances), dtype=np.int64)
        values = np.array([distances[f] for f in frames])
        best = float(values.min())
        lower = _frame_bound(frames, values, cumulative, boxes)
        a, b = frames[:-1], frames[1:]
        if a.size == 0:
            break
        da, db = values[:-1], values[1:]
        open_gap = b - a > 1
        # the least bound over each gap's inner frames (inf for a gap without any)
        inner = lower.copy()
        inner[frames] = np.inf
        bound = np.minimum.reduceat(inner, a)
        beats_best = bound < best - max(tol_m, rel_tol * best)
        hides_crossing = (bound < clearance_m) & ((da >= clearance_m) | (db >= clearance_m))
        refine = np.flatnonzero(open_gap & (beats_best | hides_crossing))
        if refine.size == 0:
            break
        for i in refine:
            query(int((a[i] + b[i]) // 2))

    lower = _frame_bound(frames, values, cumulative, boxes)
    i_min = int(np.argmin(values))
    return PairClearance(frames, values, float(values[i_min]), int(frames[i_min]), lower)
