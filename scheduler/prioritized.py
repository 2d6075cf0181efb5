"""Prioritized planning: units planned one at a time against the fixed paths of the others.

A fast, strong (not exact) schedule for linked groups of 3-4 units of ~40 000 steps, where
the exact n-robot A* (:mod:`scheduler.astar_nd`) runs out of its budget. Boolean arrays
only.

In a priority order, unit i is planned against the already fixed paths ``s_j(t)`` of the
units it is linked to (pairs with a True cell). Its plan is a time-expanded reachability
over its own steps, one bitset per time step (bit s: unit i can be at its step s at time t):

    R_0 = {0},   R_{t+1} = ((R_t & may_wait) | shift(R_t)) & ~(OR_j B_j[s_j(t + 1)])

where ``B_j[s]`` is the set of unit i's steps that collide with partner j at its step s (a
row or a column of the pair matrix, bit-packed, stored only between its first and last True
word: the pairs of a ply are sparse near their diagonals) and ``may_wait`` the unit's wait
mask (the standstill-only variant narrows it to the steps at rest). After every partner has
finished (time ``T_p``) the masks are constant. The unit's finish is the first t at which
its last step is in ``R_t`` and stays free for good (after the last time a partner still
runs through it). Word loops in numba, over the words between the lowest and highest set
bit of ``R_t`` only. The path is traced back from the goal; ``R_t`` is stored every
``CHECKPOINT`` steps only and each segment recomputed from its checkpoint, so memory is
``(T / K + K) n_i / 8`` bytes, not ``T n_i / 8`` (80 000 x 40 000 bits would be 400 MB).

Every order of the group's units is tried (k! for k <= 4: orders that share a prefix share
its plans; a prefix already as long as the best schedule is cut), with two ways to trace
each plan (waits as late or as early as possible); the shortest joint schedule is kept. A
unit's plan is the earliest finish given the fixed units, so the joint makespan is the
largest finish; no order gives a lower bound (the caller compares with one). Each result is
checked against every pair before it is returned.
"""

from __future__ import annotations

import itertools
import time
from typing import NamedTuple

import numba
import numpy as np

from .ctg import (
    M_BBASE,
    M_GCOLS,
    M_N1,
    M_N2,
    M_OBASE,
    M_PA,
    M_PB,
    M_TILE,
    PairTables,
    pair_hit,
)

CHECKPOINT = 256  # time steps between stored reachability sets
TRACES = ("late", "early")  # waits as late as possible (move early), or as early


class PrioritizedResult(NamedTuple):
    """``path int64 (S, k)`` or None (no order gave a schedule); ``makespan`` (S - 1, or -1);
    ``order``: the priority order (robot indices) and ``trace`` ("late"/"early") of the best
    schedule; ``plans``: unit plans computed; ``seconds``: wall time."""

    path: np.ndarray | None
    makespan: int
    order: tuple[int, ...]
    trace: str
    plans: int
    seconds: float


# ---------------------------------------------------------------------------------------
# blocked rows: for unit u against partner v, B[s_v] = unit u's steps colliding with v at s_v


@numba.njit(cache=True, nogil=True)
def _extent(meta, offs, bits, p, unit_is_first, lo, hi):  # pragma: no cover - compiled
    """Per partner step s: ``lo[s]`` / ``hi[s]`` the smallest / largest unit step with a True
    cell of pair ``p`` (lo > hi where none). A tile not stored is True in every cell."""
    n1 = meta[p, M_N1]
    n2 = meta[p, M_N2]
    t = meta[p, M_TILE]
    gcols = meta[p, M_GCOLS]
    for r in range((n1 + t - 1) // t):
        for c in range(gcols):
            i0 = r * t
            j0 = c * t
            h = min(t, n1 - i0)
            w = min(t, n2 - j0)
            off = offs[meta[p, M_OBASE] + r * gcols + c]
            if off < 0:
                for i in range(i0, i0 + h):
                    for j in range(j0, j0 + w):
                        u, s = (i, j) if unit_is_first else (j, i)
                        lo[s] = min(lo[s], u)
                        hi[s] = max(hi[s], u)
                continue
            base = meta[p, M_BBASE] + off
            nb = (h * w + 7) >> 3
            q = 0
            while q < nb:
                if q + 8 <= nb:  # skip zero bytes eight at a time
                    z = True
                    for e in range(8):
                        if bits[base + q + e] != 0:
                            z = False
                            break
                    if z:
                        q += 8
                        continue
                byte = bits[base + q]
                if byte != 0:
                    for bit in range(8):
                        if (byte >> (7 - bit)) & 1:
                            idx = q * 8 + bit
                            i = i0 + idx // w
                            j = j0 + idx % w
                            u, s = (i, j) if unit_is_first else (j, i)
                            lo[s] = min(lo[s], u)
                            hi[s] = max(hi[s], u)
                q += 1


@numba.njit(cache=True, nogil=True)
def _fill(meta, offs, bits, p, unit_is_first, wlo, woff, words):  # pragma: no cover
    """Sets the bits of the rows laid out by :func:`_extent` (word ``wlo[s]`` at
    ``words[woff[s]]``)."""
    n1 = meta[p, M_N1]
    n2 = meta[p, M_N2]
    t = meta[p, M_TILE]
    gcols = meta[p, M_GCOLS]
    one = np.uint64(1)
    for r in range((n1 + t - 1) // t):
        for c in range(gcols):
            i0 = r * t
            j0 = c * t
            h = min(t, n1 - i0)
            w = min(t, n2 - j0)
            off = offs[meta[p, M_OBASE] + r * gcols + c]
            if off < 0:
                for i in range(i0, i0 + h):
                    for j in range(j0, j0 + w):
                        u, s = (i, j) if unit_is_first else (j, i)
                        k = woff[s] + (u >> 6) - wlo[s]
                        words[k] |= one << np.uint64(u & 63)
                continue
            base = meta[p, M_BBASE] + off
            nb = (h * w + 7) >> 3
            for q in range(nb):
                byte = bits[base + q]
                if byte == 0:
                    continue
                for bit in range(8):
                    if (byte >> (7 - bit)) & 1:
                        idx = q * 8 + bit
                        i = i0 + idx // w
                        j = j0 + idx % w
                        u, s = (i, j) if unit_is_first else (j, i)
                        k = woff[s] + (u >> 6) - wlo[s]
                        words[k] |= one << np.uint64(u & 63)


class BlockedRows(NamedTuple):
    """Unit u's steps that collide with partner v at each of v's steps, bit-packed:
    ``wlo int64 (n_v,)`` first word, ``whi int64 (n_v,)`` one past the last (equal: none),
    ``woff int64 (n_v,)`` where the row's words start in ``words uint64``."""

    wlo: np.ndarray
    whi: np.ndarray
    woff: np.ndarray
    words: np.ndarray

    @property
    def nbytes(self) -> int:
        return int(self.wlo.nbytes + self.whi.nbytes + self.woff.nbytes + self.words.nbytes)


def blocked_rows(tables: PairTables, p: int, unit: int) -> BlockedRows:
    """:class:`BlockedRows` of ``unit`` (one of pair ``p``'s robots) against the other."""
    first = unit == int(tables.meta[p, M_PA])
    n_v = int(tables.meta[p, M_N2 if first else M_N1])
    n_u = int(tables.meta[p, M_N1 if first else M_N2])
    lo = np.full(n_v, n_u, dtype=np.int64)
    hi = np.full(n_v, -1, dtype=np.int64)
    _extent(tables.meta, tables.offs, tables.bits, p, first, lo, hi)
    has = hi >= lo
    wlo = np.where(has, lo >> 6, 0).astype(np.int64)
    whi = np.where(has, (hi >> 6) + 1, 0).astype(np.int64)
    woff = np.concatenate([[0], np.cumsum(whi - wlo)[:-1]]).astype(np.int64)
    words = np.zeros(int((whi - wlo).sum()), dtype=np.uint64)
    _fill(tables.meta, tables.offs, tables.bits, p, first, wlo, woff, words)
    return BlockedRows(wlo, whi, woff, words)


# ---------------------------------------------------------------------------------------
# the time-expanded reachability of one unit


@numba.njit(cache=True, nogil=True, inline="always")
def _advance(R, lo, hi, nw, last_mask, wait_w, t1, psteps, rlo, rhi, roff, rwords, rbase,
             sbase):  # pragma: no cover - compiled
    """``R`` (words ``[lo, hi)`` may be nonzero) from time t1 - 1 to t1, in place:
    returns the new ``(lo, hi)`` (lo == hi: empty)."""
    if lo >= hi:
        return lo, hi
    nhi = min(hi + 1, nw)
    if nhi > hi:
        R[hi] = R[hi - 1] >> np.uint64(63)
    for w in range(hi - 1, lo, -1):
        R[w] = (R[w] & wait_w[w]) | (R[w] << np.uint64(1)) | (R[w - 1] >> np.uint64(63))
    R[lo] = (R[lo] & wait_w[lo]) | (R[lo] << np.uint64(1))
    R[nw - 1] &= last_mask
    hi = nhi
    for q in range(psteps.shape[0]):
        s = psteps[q, t1]
        k = rbase[q] + s
        a = max(lo, rlo[k])
        b = min(hi, rhi[k])
        base = sbase[q] + roff[k] - rlo[k]
        for w in range(a, b):
            R[w] &= ~rwords[base + w]
    while lo < hi and R[lo] == 0:
        lo += 1
    while hi > lo and R[hi - 1] == 0:
        hi -= 1
    return lo, hi


@numba.njit(cache=True, nogil=True, inline="always")
def _has(R, lo, hi, s):  # pragma: no cover - compiled
    w = s >> 6
    return lo <= w < hi and (R[w] >> np.uint64(s & 63)) & np.uint64(1) == 1


@numba.njit(cache=True, nogil=True)
def _plan_unit(n, wait_w, psteps, t_partners, rlo, rhi, roff, rwords, rbase, sbase,
               late, K):  # pragma: no cover - compiled
    """The earliest-finishing path ``int64 (T + 1,)`` of one unit of ``n`` steps against the
    partners' steps ``psteps int64 (P, L)`` (constant from ``t_partners`` on), or an empty
    array when it has none. ``late``: among the paths of that finish, trace the one that
    moves as early as possible (waits late) or else as late as possible."""
    nw = (n + 63) >> 6
    last_mask = np.uint64(0xFFFFFFFFFFFFFFFF) >> np.uint64(nw * 64 - n)
    P = psteps.shape[0]
    L = psteps.shape[1]
    g = n - 1
    gw = g >> 6
    gbit = np.uint64(1) << np.uint64(g & 63)
    empty = np.zeros(0, dtype=np.int64)
    # the last time the goal step is blocked by a partner (static from t_partners on)
    tau = -1
    for t in range(min(L, t_partners + 1)):
        for q in range(P):
            k = rbase[q] + psteps[q, t]
            if rlo[k] <= gw < rhi[k] and (
                    rwords[sbase[q] + roff[k] + gw - rlo[k]] & gbit) != 0:
                tau = t
                break
    if tau >= t_partners >= 0:
        return empty  # the goal collides with a partner's final step
    t_lim = max(t_partners, 0) + n + 1
    if t_lim >= L:
        t_lim = L - 1
    n_ck = t_lim // K + 2
    ck = np.zeros((n_ck, nw), dtype=np.uint64)
    ck_lo = np.zeros(n_ck, dtype=np.int64)
    ck_hi = np.zeros(n_ck, dtype=np.int64)
    R = np.zeros(nw, dtype=np.uint64)
    R[0] = np.uint64(1)
    lo, hi = 0, 1
    for q in range(P):  # the start
        k = rbase[q] + psteps[q, 0]
        if rlo[k] == 0 and rhi[k] > 0 and (rwords[sbase[q] + roff[k]] & np.uint64(1)) != 0:
            lo = hi = 0
    t = 0
    finish = -1
    while True:
        if t % K == 0:
            c = t // K
            ck_lo[c] = lo
            ck_hi[c] = hi
            for w in range(lo, hi):
                ck[c, w] = R[w]
        if lo >= hi:
            break
        if t > tau and _has(R, lo, hi, g):
            finish = t
            break
        if t >= t_lim:
            break
        lo, hi = _advance(R, lo, hi, nw, last_mask, wait_w, t + 1, psteps, rlo, rhi, roff,
                          rwords, rbase, sbase)
        t += 1
    if finish < 0:
        return empty
    # trace back, segment by segment, from the checkpoints
    path = np.empty(finish + 1, dtype=np.int64)
    path[finish] = g
    s = g
    seg = np.zeros((K, nw), dtype=np.uint64)
    seg_lo = np.zeros(K, dtype=np.int64)
    seg_hi = np.zeros(K, dtype=np.int64)
    t = finish
    while t > 0:
        c = (t - 1) // K
        t0 = c * K
        lo = ck_lo[c]
        hi = ck_hi[c]
        for w in range(nw):
            R[w] = 0
        for w in range(lo, hi):
            R[w] = ck[c, w]
        top = min(t - 1, t0 + K - 1)
        for u in range(t0, top + 1):  # seg row u - t0 holds R_u
            if u > t0:
                lo, hi = _advance(R, lo, hi, nw, last_mask, wait_w, u, psteps, rlo, rhi,
                                  roff, rwords, rbase, sbase)
            seg_lo[u - t0] = lo
            seg_hi[u - t0] = hi
            for w in range(lo, hi):
                seg[u - t0, w] = R[w]
        while t > t0:
            row = t - 1 - t0
            slo = seg_lo[row]
            shi = seg_hi[row]
            can_wait = (wait_w[s >> 6] >> np.uint64(s & 63)) & np.uint64(1) == 1
            stay = can_wait and _has(seg[row], slo, shi, s)
            move = s > 0 and _has(seg[row], slo, shi, s - 1)
            if late:  # waits as late as possible: stay where the unit can
                if not stay:
                    s -= 1
            elif move:
                s -= 1
            path[t - 1] = s
            t -= 1
    return path


# ---------------------------------------------------------------------------------------


def _words(mask: np.ndarray) -> np.ndarray:
    """``uint64 (ceil(n / 64),)``: bit s of the mask at bit s & 63 of word s >> 6."""
    m = np.asarray(mask, dtype=np.bool_)
    pad = np.zeros(-(-m.size // 64) * 64, dtype=np.bool_)
    pad[:m.size] = m
    return np.packbits(pad.reshape(-1, 64)[:, ::-1], axis=1).view(">u8").ravel().astype(
        np.uint64)


_HOME = np.zeros(1, dtype=np.int64)


class UnitPlanner:
    """The bit-packed pairs and blocked rows of one group, shared by every order."""

    def __init__(self, step_counts, pair_matrices, waits, checkpoint: int = CHECKPOINT):
        self.checkpoint = int(checkpoint)
        self.counts = [int(n) for n in step_counts]
        masks = []
        for mask in waits:
            w = np.array(mask, dtype=np.bool_)
            w[-1] = True  # a finished unit waits at its last step
            masks.append(w)
        self.tables = PairTables(step_counts, pair_matrices, masks, cost_to_go=False)
        self.wait_words = [_words(w) for w in masks]
        self.partners: dict[int, list[tuple[int, int]]] = {r: [] for r in range(len(
            self.counts))}
        for p in range(self.tables.n_pairs):
            a, b = int(self.tables.meta[p, M_PA]), int(self.tables.meta[p, M_PB])
            self.partners[a].append((b, p))
            self.partners[b].append((a, p))
        self._rows: dict[tuple[int, int], BlockedRows] = {}
        self.plans = 0

    def rows(self, unit: int, p: int) -> BlockedRows:
        key = (unit, p)
        if key not in self._rows:
            self._rows[key] = blocked_rows(self.tables, p, unit)
        return self._rows[key]

    def plan(self, unit: int, fixed: dict[int, np.ndarray], late: bool,
             homes: bool = False) -> np.ndarray | None:
        """Unit ``unit``'s earliest-finishing path ``int64 (T + 1,)`` against the ``fixed``
        paths of its linked partners, or None. The units not yet fixed are ignored, or, with
        ``homes``, kept clear of at their step 0 all along (so that they can still start)."""
        n = self.counts[unit]
        if homes:
            fixed = {v: fixed.get(v, _HOME) for v, _ in self.partners[unit]}
        linked = [(v, p) for v, p in self.partners[unit] if v in fixed]
        if not linked:
            return np.arange(n, dtype=np.int64)
        self.plans += 1
        t_p = max(len(fixed[v]) - 1 for v, _ in linked)
        L = t_p + n + 2
        psteps = np.empty((len(linked), L), dtype=np.int64)
        parts = [self.rows(unit, p) for _, p in linked]
        for q, (v, _) in enumerate(linked):
            f = fixed[v]
            psteps[q, :len(f)] = f
            psteps[q, len(f):] = f[-1]
        sizes = [len(r.wlo) for r in parts]
        rbase = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        wsizes = [len(r.words) for r in parts]
        sbase = np.concatenate([[0], np.cumsum(wsizes)[:-1]]).astype(np.int64)
        cat = (np.concatenate if len(parts) > 1 else (lambda xs: xs[0]))
        path = _plan_unit(n, self.wait_words[unit], psteps, t_p,
                          cat([r.wlo for r in parts]), cat([r.whi for r in parts]),
                          cat([r.woff for r in parts]), cat([r.words for r in parts]),
                          rbase, sbase, late, self.checkpoint)
        return path if path.size else None


@numba.njit(cache=True, nogil=True)
def _first_problem(path, meta, offs, bits, waits, wait_off):  # pragma: no cover - compiled
    """The first move index whose state collides or whose wait is not allowed, or -1."""
    for t in range(path.shape[0]):
        for p in range(meta.shape[0]):
            if pair_hit(meta, offs, bits, p, path[t, meta[p, M_PA]], path[t, meta[p, M_PB]]):
                return t
        if t > 0:
            for r in range(path.shape[1]):
                d = path[t, r] - path[t - 1, r]
                if d < 0 or d > 1 or (d == 0 and not waits[wait_off[r] + path[t, r]]):
                    return t
    return -1


def joint_path(step_counts, plans: dict[int, np.ndarray]) -> np.ndarray:
    """The units' paths as one joint path ``int64 (S, k)`` (a finished unit waits at its last
    step), without the moves in which no unit advances."""
    k = len(step_counts)
    length = max(len(p) for p in plans.values())
    out = np.empty((length, k), dtype=np.int64)
    for r in range(k):
        p = plans[r]
        out[:len(p), r] = p
        out[len(p):, r] = p[-1]
    keep = np.ones(length, dtype=bool)
    keep[1:] = (np.diff(out, axis=0) != 0).any(axis=1)
    return out[keep]


def prioritized(step_counts, pair_matrices, waits, orders=None, traces=TRACES,
                upper: int | None = None, lower: int | None = None,
                checkpoint: int = CHECKPOINT) -> PrioritizedResult:
    """The shortest schedule prioritized planning finds over ``orders`` (default every
    order of the units) and ``traces``. ``pair_matrices``: ``{(a, b): bool (n_a, n_b)}``
    dense or :class:`scheduler.TiledMatrix`; ``waits``: per-unit wait masks (the last step
    always allows waiting). ``upper``: only schedules shorter than this count; ``lower``: a
    lower bound on the optimum (the search stops at a schedule that meets it). Where no
    order gives a schedule, every order is tried again with the units not yet planned kept
    clear of at their step 0. ``checkpoint``: time steps between stored reachability sets
    (the same schedule for any value; memory and time trade)."""
    t0 = time.perf_counter()
    counts = [int(n) for n in step_counts]
    k = len(counts)
    planner = UnitPlanner(counts, pair_matrices, waits, checkpoint)
    orders = list(itertools.permutations(range(k))) if orders is None else [
        tuple(int(r) for r in o) for o in orders]
    best: tuple[int, np.ndarray, tuple[int, ...], str] | None = None
    bound = np.inf if upper is None else int(upper)
    floor = -1 if lower is None else int(lower)
    passes = [(t, False) for t in traces]
    done = False
    while passes and not done:
        trace, homes = passes.pop(0)
        late = trace == "late"
        memo: dict[tuple[int, ...], dict[int, np.ndarray] | None] = {(): {}}
        for order in orders:
            fixed: dict[int, np.ndarray] | None = {}
            for m in range(1, k + 1):
                key = order[:m]
                if key not in memo:
                    prev = memo[order[:m - 1]]
                    nxt = None
                    if prev is not None:
                        path = planner.plan(order[m - 1], prev, late, homes)
                        if path is not None and len(path) - 1 < bound:
                            nxt = dict(prev)
                            nxt[order[m - 1]] = path
                    memo[key] = nxt
                fixed = memo[key]
                if fixed is None:
                    break
            if fixed is None:
                continue
            path = joint_path(counts, fixed)
            makespan = len(path) - 1
            if makespan < bound:
                bound = makespan
                best = (makespan, path, tuple(order), trace + (", homes kept clear"
                                                               if homes else ""))
                if makespan <= floor:
                    done = True
                    break
        if not passes and best is None and not homes:
            passes = [(t, True) for t in traces]
    if best is not None:  # checked against every pair and wait mask (a bug otherwise)
        tb = planner.tables
        bad = _first_problem(best[1], tb.meta[:tb.n_pairs], tb.offs, tb.bits, tb.waits,
                             tb.wait_off)
        if bad >= 0:  # pragma: no cover - would be a planner bug
            raise RuntimeError(f"prioritized planning, order {list(best[2])}: state {bad} "
                               f"{best[1][bad].tolist()} collides or waits where it may not")
    seconds = time.perf_counter() - t0
    if best is None:
        return PrioritizedResult(None, -1, (), "", planner.plans, seconds)
    makespan, path, order, trace = best
    return PrioritizedResult(path, makespan, order, trace, planner.plans, seconds)
