"""``dqn-local``: the shipped scan network read on a receding window, never on the whole matrix.

At each replanning point ``(i, j)`` the walker looks at a bounded view ahead of it (a
foveated pyramid, :class:`WindowSpec`):

* level 0: the ``window x window`` cells ``[i, i + window) x [j, j + window)`` at full
  resolution (collision bits);
* level ``k >= 1`` (:meth:`WindowSpec.coarse_levels`): ``n x n`` blocks of ``f x f`` cells,
  as the **collision fraction** of each block (a block that is partly free stays partly
  free: a start hugging a blob still has a way), cut to the matrix; the blocks start at the
  walker's cell, or (``lattice``, the shipped view :data:`SHIPPED_VIEW`) at
  ``(i // f * f, j // f * f)`` on the matrix's fixed lattice, so that they do not shift from
  one view to the next.

:meth:`WindowSpec.view_box` is the square that holds every level: the walker reads no cell
outside it (and, with ``edge_strip``, the last row and column over it).

Every cell of every level also carries the cheap features the network was trained with: its
remaining steps to the goal per robot (normalised by the longer side of the matrix). Nothing
else: no exact solver, no reach marks, no cell outside the view.

The learned scan (:class:`~scheduler.rl.networks.ScanQNet`, the shipped ``dqn`` weights) runs
on the coarsest level first, whose far edges read the network's learned outside state; each
finer level's far edges (its exits: the row and column just beyond it) then read the
coarser level's scan states of the blocks they lie in, so an exit into a region that the
coarse view shows as walled off is valued as such. The walker plays ``act`` greedy moves on
the finest level's values ``Q(s, a) = v(h(s')) + b_a``, then slides the view to where it
stands and repeats (receding horizon). :func:`window_walk` reads the matrix only through
:func:`window_observation`, which ``tests/test_rl_window_walk.py`` poisons outside the view.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import torch

from .errors import RLConfigError
from .networks import ScanQNet
from .rewards import OUTCOME_COLLISION, OUTCOME_GOAL, RewardTable
from .rollout import OUTCOME_NAMES, Episode


@dataclass(frozen=True)
class WindowSpec:
    """The view of the windowed walk.

    ``window``: side of the full-resolution level in cells; ``coarse``: side of each coarser
    level in blocks; ``factor``: block side ratio between consecutive levels; ``levels``:
    number of coarser levels; ``act``: greedy moves between two views (at most ``window //
    2``); ``edge_strip``: the view also reads the matrix's last row and last column over its
    extent at full resolution (1-D strips), and the dead-end marks use them (off by default:
    it fixed 1 of the 10 whole-ply failures, scheduler/rl/README.md); ``threshold``: a
    block's collision fraction at or above which the coarse scan reads it as a collision
    (``None``: the fraction itself is the network's collision input); ``pyramid``: the
    coarse levels as ``(block side in cells, blocks per side)`` pairs, finest first, each
    block side a multiple of the previous one (``None``: ``levels`` levels of ``factor**k``
    cells and ``coarse`` blocks); ``lattice``: each coarse level's blocks lie on the matrix's
    fixed lattice (rows and columns at multiples of the block side, so a level starts at
    ``(i // f * f, j // f * f)``, up to ``f - 1`` cells behind the walker) instead of at the
    walker's cell: the blocks do not shift between views, so a wall's edge read inside one
    block by one view is read inside the same block by the next.
    """

    window: int = 1024
    coarse: int = 256
    factor: int = 8
    levels: int = 2
    act: int = 256
    threshold: float | None = 0.5
    marks: bool = True
    ladder: tuple[float, ...] = (0.05, 0.25, 0.5, 0.75, 0.9, 0.99, 2.0)
    mask: bool = False
    dead_input: bool = True
    edge_strip: bool = False
    pyramid: tuple[tuple[int, int], ...] | None = None
    lattice: bool = False

    def __post_init__(self) -> None:
        if self.window < 2 or self.coarse < 2 or self.factor < 2 or self.levels < 0:
            raise RLConfigError(f"WindowSpec {self}: window, coarse, factor >= 2, levels >= 0")
        if not 1 <= self.act <= self.window // 2:
            raise RLConfigError(f"WindowSpec {self}: act must be in [1, window // 2]")
        if self.pyramid is not None:
            object.__setattr__(self, "pyramid", tuple((int(b), int(n)) for b, n in self.pyramid))
        lv = self.coarse_levels()
        if lv and self.window % lv[0][0]:
            raise RLConfigError(f"WindowSpec {self}: window must be a multiple of factor (the "
                                "first coarse level's block side)")
        for (b0, _), (b1, n1) in zip(lv, lv[1:], strict=False):
            if b1 % b0 or b1 <= b0 or n1 < 2:
                raise RLConfigError(f"WindowSpec {self}: each coarse level's block side must be "
                                    "a larger multiple of the previous one")

    def coarse_levels(self) -> tuple[tuple[int, int], ...]:
        """``((block side in cells, blocks per side), ...)`` of the coarse levels, finest
        first."""
        if self.pyramid is not None:
            return self.pyramid
        return tuple((self.factor ** k, self.coarse) for k in range(1, self.levels + 1))

    def extent(self) -> int:
        """Side in cells of the region the view covers (its coarsest level)."""
        return max([self.window] + [b * n for b, n in self.coarse_levels()])

    def corners(self, origin: tuple[int, int]) -> tuple[tuple[int, int], ...]:
        """The top-left cell of each level of the view from ``origin`` (level 0 first)."""
        i, j = origin
        return ((i, j),) + tuple((i // f * f, j // f * f) if self.lattice else (i, j)
                                 for f, _ in self.coarse_levels())

    def view_box(self, origin: tuple[int, int]) -> tuple[int, int, int, int]:
        """``(r0, r1, c0, c1)``: the square region ``[r0, r1) x [c0, c1)`` that holds every
        level of the view from ``origin`` (before cutting to the matrix); with
        ``edge_strip`` the view also reads the last row over ``[c0, c1)`` and the last
        column over ``[r0, r1)``."""
        sides = [self.window] + [f * n for f, n in self.coarse_levels()]
        cs = self.corners(origin)
        return (min(a for a, _ in cs), max(a + e for (a, _), e in zip(cs, sides, strict=True)),
                min(b for _, b in cs), max(b + e for (_, b), e in zip(cs, sides, strict=True)))


#: the shipped ``dqn-window`` (and ``dqn-local``) view: a 2048-cell window, 8 x 8 blocks over
#: 4096 cells and 64 x 64 blocks over 16 384, both on the matrix's fixed lattice, 1024 moves
#: per view (``WindowSpec()``'s defaults are the first window view, kept for comparison)
SHIPPED_VIEW = WindowSpec(window=2048, act=1024, pyramid=((8, 512), (64, 256)), lattice=True)


@dataclass(frozen=True)
class WindowObservation:
    """What the walker sees at ``origin``: ``grids[k]`` ``float32 (h_k, w_k)`` (level 0:
    collision bits; level k: collision fraction per block of ``block[k]`` cells), cut to the
    matrix, and ``remaining (2,)`` the steps each robot has left from ``origin`` to its last
    (a cheap feature: distance to the goal)."""

    origin: tuple[int, int]
    grids: tuple[np.ndarray, ...]
    block: tuple[int, ...]
    remaining: tuple[int, int]
    last_row: np.ndarray | None = None
    last_col: np.ndarray | None = None
    corners: tuple[tuple[int, int], ...] = ()
    strip_corner: tuple[int, int] = (0, 0)

    def level_remaining(self, k: int) -> tuple[int, int]:
        """The steps each robot has left from level ``k``'s top-left cell."""
        (i, j), (a, b) = self.origin, self.corners[k]
        return self.remaining[0] + i - a, self.remaining[1] + j - b

    def edge_live(self) -> tuple[np.ndarray, np.ndarray]:
        """``bool (len(last_row),), bool (len(last_col),)``: the cells of the two goal-edge
        strips from which the strip shows a free run along the edge to its end (the only
        moves left once a robot has finished); beyond the strip: optimistic (free)."""
        out = []
        for strip in (self.last_row, self.last_col):
            s = np.zeros(0, dtype=bool) if strip is None else np.asarray(strip, dtype=bool)
            out.append(~np.maximum.accumulate(s[::-1])[::-1] if len(s) else s)
        return out[0], out[1]


def window_observation(collision: np.ndarray, origin: tuple[int, int],
                       spec: WindowSpec) -> WindowObservation:
    """The view of ``collision bool (n1, n2)`` from ``origin``: reads only cells in
    ``[i, i + spec.extent()) x [j, j + spec.extent())`` and, with ``spec.edge_strip``, the two
    1-D goal-edge strips ``collision[n1 - 1, j:j + extent]`` (the last row: robot 1
    finished) and ``collision[i:i + extent, n2 - 1]`` (the last column) at full resolution:
    a look along the edges the walker is heading for. A strip cell from which the edge is
    blocked further on (a dead stretch: the only moves left there run into the collision)
    counts as a collision in the coarse levels' block fractions."""
    n1, n2 = collision.shape
    i, j = origin
    corners = spec.corners(origin)
    r0, r1, c0, c1 = spec.view_box(origin)
    fine = np.asarray(collision[i:i + spec.window, j:j + spec.window], dtype=np.float32)
    grids = [fine]
    blocks = [1]
    last_row = last_col = None
    if spec.edge_strip:
        last_row = np.array(collision[n1 - 1, c0:c1], dtype=bool)
        last_col = np.array(collision[r0:r1, n2 - 1], dtype=bool)
        row_live = ~np.maximum.accumulate(last_row[::-1])[::-1]
        col_live = ~np.maximum.accumulate(last_col[::-1])[::-1]
    for (f, side), (a, b) in zip(spec.coarse_levels(), corners[1:], strict=True):
        ext = side * f
        region = np.array(collision[a:a + ext, b:b + ext], dtype=np.float32)
        h, w = region.shape
        if spec.edge_strip:  # the strips' dead stretches count as collisions in the blocks
            if h == n1 - a:
                region[-1] = np.maximum(region[-1], ~row_live[b - c0:b - c0 + w])
            if w == n2 - b:
                region[:, -1] = np.maximum(region[:, -1], ~col_live[a - r0:a - r0 + h])
        hb, wb = -(-h // f), -(-w // f)
        pad = np.zeros((hb * f, wb * f), dtype=np.float32)
        cnt = np.zeros_like(pad)
        pad[:h, :w] = region
        cnt[:h, :w] = 1.0
        s = pad.reshape(hb, f, wb, f).sum(axis=(1, 3))
        c = cnt.reshape(hb, f, wb, f).sum(axis=(1, 3))
        grids.append((s / c).astype(np.float32))
        blocks.append(f)
    return WindowObservation((i, j), tuple(grids), tuple(blocks), (n1 - 1 - i, n2 - 1 - j),
                             last_row, last_col, corners, (r0, c0))


@numba.njit(cache=True, nogil=True)
def view_reach(blocked: np.ndarray, bottom: np.ndarray, right: np.ndarray, goal_i: int,
               goal_j: int) -> np.ndarray:
    """``bool (h, w)``: the cells of one level of a view that are free and have a monotone
    free path to an open exit (``bottom (w + 1,)``: row ``h``; ``right (h + 1,)``: column
    ``w``) or to the goal cell ``(goal_i, goal_j)`` (``-1``: not in this level), judged from
    the view alone (``blocked bool (h, w)``). One backward pass, O(h w)."""
    h, w = blocked.shape
    alive = np.zeros((h + 1, w + 1), dtype=np.bool_)
    alive[h, :] = bottom
    alive[:, w] = right
    for i in range(h - 1, -1, -1):
        for j in range(w - 1, -1, -1):
            if blocked[i, j]:
                continue
            if (i == goal_i and j == goal_j) or alive[i + 1, j] or alive[i, j + 1] or \
                    alive[i + 1, j + 1]:
                alive[i, j] = True
    return alive[:h, :w]


def _exit_blocks(obs: WindowObservation, k: int) -> tuple[int, int, np.ndarray, np.ndarray]:
    """Where level ``k``'s exits (row ``h`` and column ``w`` of its ``(h, w)`` grid) lie in
    level ``k + 1``: ``(ci, cj, rows (h + 1,), cols (w + 1,))``, the coarser block row of the
    exit row, the block column of the exit column, and the block of each exit; an index equal
    to the coarser grid's side is that level's own exit."""
    h, w = obs.grids[k].shape
    f, (a, b) = obs.block[k], obs.corners[k]
    fc, (ac, bc) = obs.block[k + 1], obs.corners[k + 1]
    hc, wc = obs.grids[k + 1].shape
    ci = min((a - ac + h * f) // fc, hc)
    cj = min((b - bc + w * f) // fc, wc)
    rows = np.minimum((a - ac + np.arange(h + 1) * f) // fc, hc)
    cols = np.minimum((b - bc + np.arange(w + 1) * f) // fc, wc)
    return ci, cj, rows, cols


def view_marks(obs: WindowObservation, threshold: float) -> np.ndarray:
    """``bool (h, w)``: the finest level's cells the view shows as live: free, with a way
    to the goal or to an exit that the next coarser level shows as live (coarse blocks whose
    collision fraction is at least ``threshold`` count as walls; the coarsest level's exits
    into the rest of the matrix count as open, the matrix's own end does not). Computed from
    the observation alone: an approximation of the dead ends, not the matrix's exact reach.
    With the goal-edge strips, the finest level's exit beside the last row (column ``w`` of
    row ``rem1``) and below the last column is live only when the strip shows a free run
    from there along the edge."""
    row_live, col_live = obs.edge_live()
    coarse_alive = None
    for k in range(len(obs.grids) - 1, -1, -1):
        g = obs.grids[k]
        f = obs.block[k]
        a, b = obs.corners[k]
        rem1, rem2 = obs.level_remaining(k)
        h, w = g.shape
        blocked = g > 0.5 if k == 0 else g >= threshold
        if coarse_alive is None:
            bottom = np.ones(w + 1, dtype=np.bool_)
            right = np.ones(h + 1, dtype=np.bool_)
        else:  # this level's exits read the coarser level's block that holds them
            hc, wc = coarse_alive.shape
            pc = np.zeros((hc + 1, wc + 1), dtype=np.bool_)
            pc[:hc, :wc] = coarse_alive
            pc[hc, :] = True
            pc[:, wc] = True
            ci, cj, rows, cols = _exit_blocks(obs, k)
            bottom = pc[ci, cols]
            right = pc[rows, cj]
        gi = gj = -1
        bottom, right = np.array(bottom, dtype=np.bool_), np.array(right, dtype=np.bool_)
        if h * f > rem1:  # the matrix's last row is in this level: no exit below it, and
            bottom[:] = False  # the corner exit past the matrix's end is closed too
            right[h] = False
        if w * f > rem2:
            right[:] = False
            bottom[w] = False
        if h * f > rem1 and w * f > rem2:
            gi, gj = rem1 // f, rem2 // f
        if k == 0:  # the goal-edge strips: exact along the last row / column
            si, sj = obs.origin[0] - obs.strip_corner[0], obs.origin[1] - obs.strip_corner[1]
            if rem1 < h and sj + w < len(row_live):
                right[rem1] = row_live[sj + w]
                right[rem1 + 1:] = False  # the exit corner past the matrix's end
            if rem2 < w and si + h < len(col_live):
                bottom[rem2] = col_live[si + h]
                bottom[rem2 + 1:] = False
        coarse_alive = view_reach(np.ascontiguousarray(blocked), np.ascontiguousarray(bottom),
                                  np.ascontiguousarray(right), gi, gj)
    return coarse_alive


@torch.jit.script
def _window_states(coll: torch.Tensor, rem1: float, rem2: float, step: float, norm: float,
                   w_in: torch.Tensor, b_in: torch.Tensor, w_rec_s: torch.Tensor,
                   w_out_t: torch.Tensor, b_out: torch.Tensor, outside: torch.Tensor,
                   bottom: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
    """``float32 (h + 1, w + 1, C)``: the scan's states of every cell of ``coll (h, w)`` and of
    its exits, row ``h`` (``bottom (w + 1, C)``) and column ``w`` (``right (h + 1, C)``),
    which are given, not computed. ``rem1 - step i`` / ``rem2 - step j``, over ``norm``: the
    remaining-steps inputs of cell ``(i, j)``. The recurrence of
    :func:`scheduler.rl.scan_walk._scan_values`, on the rectangle plus its exits."""
    h1 = coll.shape[0] + 1
    w1 = coll.shape[1] + 1
    c = outside.shape[0]
    one = outside.reshape(1, c)
    cpad = torch.zeros(h1, w1, dtype=torch.float32)
    cpad[:h1 - 1, :w1 - 1] = coll
    states = torch.empty(h1 * w1, c, dtype=torch.float32)
    e1 = torch.cat([one, one], dim=0)
    e2 = e1
    lo1 = h1
    lo2 = h1
    for d in range(h1 + w1 - 2, -1, -1):
        lo = max(0, d - w1 + 1)
        hi = min(d, h1 - 1)
        n = hi - lo + 1
        i = torch.arange(lo, hi + 1)
        j = d - i
        x = torch.stack([cpad[i, j], (rem1 - step * i.to(torch.float32)) / norm,
                         (rem2 - step * j.to(torch.float32)) / norm], dim=1)
        o_r = lo - lo1 + 1
        o_b = lo - lo2 + 2
        z = torch.cat([e1[o_r + 1:o_r + 1 + n], e1[o_r:o_r + n], e2[o_b:o_b + n]], dim=1)
        u = torch.relu(torch.addmm(b_in, x, w_in) + z @ w_rec_s)
        hs = torch.tanh(torch.addmm(b_out, u, w_out_t))
        if hi == h1 - 1:  # the exit row
            hs[n - 1] = bottom[d - hi]
        if d - lo == w1 - 1:  # the exit column
            hs[0] = right[lo]
        states[i * w1 + j] = hs
        e2 = e1
        lo2 = lo1
        e1 = torch.cat([one, hs, one], dim=0)
        lo1 = lo
    return states.reshape(h1, w1, c)


class WindowScanner:
    """The shipped scan network's weights, laid out for :func:`_window_states`."""

    def __init__(self, net: ScanQNet) -> None:
        (self.w_in, self.b_in, self.w_rec_s, self.w_out_t, self.b_out, self.outside,
         self.w_val, self.b_val) = net.inference_weights()
        self.move_bias = net.move_bias.detach().numpy().astype(np.float64)
        self.n_max = net.n_max

    @torch.no_grad()
    def free_states(self, rem1: torch.Tensor, rem2: torch.Tensor, norm: float,
                    iterations: int = 80) -> torch.Tensor:
        """``float32 (K, C)``: the scan's state of a free cell whose successors are all like
        it (the recurrence's fixed point, by iteration), at remaining steps ``rem1, rem2
        (K,)``: how the network sees an exit into open space (a cheap feature of the exit:
        its distance to the goal; no cell beyond the view is read)."""
        x = torch.stack([torch.zeros_like(rem1), rem1 / norm, rem2 / norm], dim=1)
        pre = torch.addmm(self.b_in, x, self.w_in)
        h = self.outside.expand(len(rem1), -1).contiguous()
        for _ in range(iterations):
            h = torch.tanh(torch.addmm(self.b_out, torch.relu(pre + torch.cat([h, h, h], 1)
                                                              @ self.w_rec_s), self.w_out_t))
        return h

    @torch.no_grad()
    def values(self, obs: WindowObservation, spec: WindowSpec, norm: float,
               dead: np.ndarray | None = None) -> np.ndarray:
        """``float64 (h + 1, w + 1)``: ``v(h)`` of the finest level's cells and exits;
        ``dead bool (h, w)``: finest cells the scan reads as collisions (the view's dead
        ends)."""
        c = self.outside.shape[0]
        states = None
        for k in range(len(obs.grids) - 1, -1, -1):
            g = obs.grids[k]
            f = obs.block[k]
            a, b = obs.corners[k]
            rem1, rem2 = obs.level_remaining(k)
            if spec.threshold is not None and k > 0:
                g = (g >= spec.threshold).astype(np.float32)
            if k == 0 and dead is not None:
                g = np.maximum(g, dead.astype(np.float32))
            h, w = g.shape
            if states is None:  # the coarsest level: open space beyond it
                cols = torch.arange(w + 1, dtype=torch.float32) * f
                rows = torch.arange(h + 1, dtype=torch.float32) * f
                bottom = self.free_states(torch.full((w + 1,), float(rem1 - h * f)),
                                          rem2 - cols, norm)
                right = self.free_states(rem1 - rows, torch.full((h + 1,), float(rem2 - w * f)),
                                         norm)
            else:
                # exits of this level: row h (cells f h) and column w, in the blocks of the
                # coarser level that hold them; past the matrix: outside
                ci, cj, rows, cols = _exit_blocks(obs, k)
                bottom = states[ci][torch.from_numpy(cols)]
                right = states[:, cj][torch.from_numpy(rows)]
            if h * f > rem1:  # this level reaches robot 1's end: its exit row is outside,
                bottom = self.outside.expand(w + 1, c)  # and so is the corner past the end
                right = right.clone()
                right[h] = self.outside
            if w * f > rem2:
                right = self.outside.expand(h + 1, c)
                bottom = bottom.clone()
                bottom[w] = self.outside
            coll = torch.from_numpy(np.ascontiguousarray(g))
            states = _window_states(coll, float(rem1), float(rem2), float(f), norm,
                                    self.w_in, self.b_in, self.w_rec_s, self.w_out_t,
                                    self.b_out, self.outside, bottom.contiguous(),
                                    right.contiguous())
        return (states @ self.w_val + self.b_val).numpy().astype(np.float64)


def plan_segment(scanner: WindowScanner, collision: np.ndarray, origin: tuple[int, int],
                 spec: WindowSpec, ctg: np.ndarray | None = None) -> tuple[list[int], int]:
    """The walker's moves from ``origin`` until the next view: up to ``spec.act`` greedy
    actions (0 right / robot 1, 1 down / robot 2, 2 both), stopping early at a move into a
    collision or onto the goal, and the shield's interventions. Reads ``collision`` only
    through :func:`window_observation` at ``origin`` (and ``ctg``, with the shield)."""
    n1, n2 = collision.shape
    norm = float(max(scanner.n_max, n1, n2))
    obs = window_observation(collision, origin, spec)
    dead = None
    if spec.marks:
        # the most cautious reading of the coarse levels under which the view shows a way
        for tau in spec.ladder:
            live = view_marks(obs, tau)
            if live[0, 0]:
                dead = ~live & (obs.grids[0] < 0.5)
                break
    vals = scanner.values(obs, spec, norm, dead if spec.dead_input else None).tolist()
    mask_rows = None
    if spec.mask and dead is not None:
        mask_rows = np.pad(dead, ((0, 1), (0, 1))).tolist()
    bias = scanner.move_bias.tolist()
    fine = obs.grids[0]
    i0, j0 = origin
    i, j = origin
    actions: list[int] = []
    interventions = 0
    for _ in range(spec.act):
        best, a = -np.inf, -1
        for b, (di, dj) in enumerate(_MOVES):
            ni, nj = i + di, j + dj
            if ni < n1 and nj < n2:  # a robot with no steps left cannot run
                q = vals[ni - i0][nj - j0] + bias[b]
                if mask_rows is not None and mask_rows[ni - i0][nj - j0]:
                    q -= 1e3
                if q > best:
                    best, a = q, b
        if ctg is not None:
            live_moves = [b for b, (di, dj) in enumerate(_MOVES)
                          if i + di < n1 and j + dj < n2 and ctg[i + di, j + dj] >= 0]
            if live_moves and a not in live_moves:
                a = max(live_moves, key=lambda b: vals[i + _MOVES[b][0] - i0][
                    j + _MOVES[b][1] - j0] + bias[b])
                interventions += 1
        actions.append(a)
        i, j = i + _MOVES[a][0], j + _MOVES[a][1]
        if fine[i - i0, j - j0] or (i == n1 - 1 and j == n2 - 1):
            break
    return actions, interventions


_MOVES = ((1, 0), (0, 1), (1, 1))


def window_walk(scanner: WindowScanner, collision: np.ndarray, spec: WindowSpec = SHIPPED_VIEW,
                *, ctg: np.ndarray | None = None, table: RewardTable = RewardTable()
                ) -> Episode:
    """One greedy episode from (0, 0) on ``collision`` (a collision ends it, reaching
    ``(n1 - 1, n2 - 1)`` wins), replanning every ``spec.act`` moves from a fresh view
    (:func:`plan_segment`: the walker reads the matrix only through the view). ``ctg``
    (``scheduler.cost_to_go_2d``, exact) turns on the shield: a move into a dead end or a
    collision is replaced by the best live one and counted (off by default)."""
    n1, n2 = collision.shape
    costs = table.move_costs().tolist()
    i = j = 0
    path = [(0, 0)]
    ret, outcome, interventions = 0.0, -1, 0
    while outcome < 0:
        actions, k = plan_segment(scanner, collision, (i, j), spec, ctg)
        interventions += k
        for a in actions:  # the environment: the outcome of each move
            i, j = i + _MOVES[a][0], j + _MOVES[a][1]
            path.append((i, j))
            if collision[i, j]:
                ret += table.collision
                outcome = OUTCOME_COLLISION
                break
            if i == n1 - 1 and j == n2 - 1:
                ret += table.goal
                outcome = OUTCOME_GOAL
                break
            ret += costs[a]
    arr = np.array(path, dtype=np.int64)
    # the environment's proximity charge (-0.1 per move ending next to a collision): reward
    # book-keeping from the path, after the episode; the walker never reads it
    ret += table.near_collision * _near_count(collision, arr[1:-1])
    return Episode(outcome == OUTCOME_GOAL, OUTCOME_NAMES[outcome], len(path) - 1, ret, arr,
                   interventions)


def run_window_episodes(policy, matrices: list[np.ndarray], *, shield: bool = False,
                        table: RewardTable = RewardTable()) -> list[Episode]:
    """Greedy windowed episodes of a scan policy (``policy.window``: its :class:`WindowSpec`)
    on matrices of any size."""
    from scheduler import cost_to_go_2d

    scanner = WindowScanner(policy.net)
    spec = policy.window if isinstance(policy.window, WindowSpec) else SHIPPED_VIEW
    return [window_walk(scanner, m, spec, ctg=cost_to_go_2d(m) if shield else None, table=table)
            for m in matrices]


def _near_count(collision: np.ndarray, cells: np.ndarray) -> int:
    """How many of ``cells (K, 2)`` have a collision in their 8-neighbourhood."""
    n1, n2 = collision.shape
    near = np.zeros(len(cells), dtype=bool)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            a, b = cells[:, 0] + di, cells[:, 1] + dj
            ok = (a >= 0) & (a < n1) & (b >= 0) & (b < n2)
            near[ok] |= np.asarray(collision[a[ok], b[ok]], dtype=bool)
    return int(near.sum())
