"""Between-step safety: how far any point of a robot can move from one step to the next.

For a link with bounding sphere (centre ``c``, radius ``r``, link frame) moving from pose
``(R0, t0)`` to ``(R1, t1)``, every point ``x = c + u`` (``|u| <= r``) is displaced by
``(R1 - R0) c + (t1 - t0) + (R1 - R0) u``, so by at most
``|(R1 - R0) c + t1 - t0| + ||R1 - R0||_2 r``, and ``||R1 - R0||_2 = sqrt(3 - tr(R0^T R1))``
(``2 sin(theta / 2)`` for the relative rotation angle ``theta``). If the clearance is smaller
than the two robots' combined per-step motion, two bodies could touch between two sampled
steps while both samples are clear.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .geometry import LinkSet


def step_motion(links: LinkSet, T_world_link: np.ndarray) -> np.ndarray:
    """Bound ``(T - 1,)`` m on the displacement of any point of the robot from step i to i+1."""
    T = np.asarray(T_world_link, float)
    if len(T) < 2:
        return np.zeros(0)
    return link_step_motion(links, T).max(axis=1)


def cumulative_link_motion(links: LinkSet, T_world_link: np.ndarray) -> np.ndarray:
    """``cum (T, L)`` m with ``cum[0] = 0``: any point of link l moves by at most
    ``|cum[j, l] - cum[i, l]|`` between steps i and j (the triangle inequality over the steps
    between them). Per step it uses ``|dR c + dt| + ||dR||_F r`` (the Frobenius norm bounds the
    2-norm of any matrix, so this holds even for poses that are rotations only to rounding),
    padded by a relative 1e-9 plus 1e-12 m so that rounding never makes it too small."""
    T = np.asarray(T_world_link, float)
    out = np.zeros((len(T), T.shape[1]))
    if len(T) >= 2:
        dR = T[1:, :, :3, :3] - T[:-1, :, :3, :3]
        centre = np.linalg.norm(np.einsum("tlij,lj->tli", dR, links.sphere_centre)
                                + (T[1:, :, :3, 3] - T[:-1, :, :3, 3]), axis=-1)
        step = centre + np.sqrt(np.einsum("tlij,tlij->tl", dR, dR)) * links.sphere_radius
        out[1:] = np.cumsum(step * (1.0 + 1e-9) + 1e-12, axis=0)
    return out


def link_step_motion(links: LinkSet, T_world_link: np.ndarray) -> np.ndarray:
    """Bound ``(T - 1, L)`` m on the displacement of any point of each link from step i to
    i+1 (see the module docstring)."""
    T = np.asarray(T_world_link, float)
    R0, R1 = T[:-1, :, :3, :3], T[1:, :, :3, :3]
    dR = R1 - R0
    centre_motion = np.linalg.norm(
        np.einsum("tlij,lj->tli", dR, links.sphere_centre) + (T[1:, :, :3, 3] - T[:-1, :, :3, 3]),
        axis=-1)
    trace = np.einsum("tlji,tlji->tl", R0, R1)
    spin = np.sqrt(np.maximum(3.0 - trace, 0.0))
    return centre_motion + spin * links.sphere_radius


class BetweenSteps(NamedTuple):
    """Largest per-step motion of each robot (m, and the step where it happens) and whether the
    clearance covers their sum."""

    motion_a_m: float
    step_a: int
    motion_b_m: float
    step_b: int
    clearance_m: float

    @property
    def combined_m(self) -> float:
        return self.motion_a_m + self.motion_b_m

    @property
    def safe(self) -> bool:
        return self.clearance_m >= self.combined_m

    def message(self) -> str:
        return (f"clearance {self.clearance_m * 1e3:.3g} mm is smaller than the robots' combined "
                f"per-step motion {self.combined_m * 1e3:.3g} mm (a: {self.motion_a_m * 1e3:.3g} "
                f"mm at step {self.step_a}, b: {self.motion_b_m * 1e3:.3g} mm at step "
                f"{self.step_b}); a collision between two steps could be missed: raise the "
                "clearance or sample the motion more finely")


def between_steps(links_a: LinkSet, T_a: np.ndarray, links_b: LinkSet, T_b: np.ndarray,
                  clearance_m: float) -> BetweenSteps:
    """The between-step report of one robot pair."""
    ma, mb = step_motion(links_a, T_a), step_motion(links_b, T_b)
    ia = int(ma.argmax()) if len(ma) else 0
    ib = int(mb.argmax()) if len(mb) else 0
    return BetweenSteps(float(ma[ia]) if len(ma) else 0.0, ia,
                        float(mb[ib]) if len(mb) else 0.0, ib, float(clearance_m))
