"""The shipped scan network on a matrix of any size: ``dqn-local`` without solver information.

:class:`~scheduler.rl.networks.ScanQNet` (the shipped ``dqn``) computes a learned state per
cell from the goal corner backwards, one anti-diagonal at a time, from the cell's collision
bit and its remaining steps only. Nothing in that recurrence is tied to 40 x 40: here it runs
on the matrix itself (``n1 x n2``, any size, no padding), inference only, keeping just the two
diagonals it needs and writing the learned value ``v(h)`` of every cell. A greedy walk then
reads ``Q(s, a) = v(s') + b_a``: the same network, the same weights, the same decision rule as
on 40 x 40.

**What it sees:** the collision matrix and each cell's remaining steps (normalised by the
longer side, at least 40 as in training). No exact solver runs, no reach marks, no mask from
the optimum: moves past a robot's last step are not offered (that robot has no steps left, as
its remaining-steps input says), everything else is the network's choice. The scan reads the
whole remaining matrix, which is what a cell's future depends on; it costs O(n1 n2) network
cells, one pass per episode.
"""

from __future__ import annotations

import numpy as np
import torch

from .networks import ScanQNet
from .rewards import OUTCOME_COLLISION, OUTCOME_GOAL, RewardTable
from .rollout import OUTCOME_NAMES, Episode


@torch.jit.script
def _scan_values(coll: torch.Tensor, w_in: torch.Tensor, b_in: torch.Tensor,
                 w_rec_s: torch.Tensor, w_out_t: torch.Tensor, b_out: torch.Tensor,
                 outside: torch.Tensor, w_val: torch.Tensor, b_val: float, norm: float
                 ) -> torch.Tensor:
    """``float32 (n1 + 1, n2 + 1)``: ``v(h)`` of every cell of ``coll (n1, n2)`` and the
    outside value on the last row and column (the moves past a robot's last step).

    The recurrence of :func:`scheduler.rl.networks._scan_forward` on a rectangle: diagonal
    ``d = i + j`` from the goal down to 0, each cell's successors ``[down | right | both]``
    read from the two later diagonals, padded with the outside state at both ends.
    """
    n1 = coll.shape[0]
    n2 = coll.shape[1]
    c = outside.shape[0]
    one = outside.reshape(1, c)
    v_out = float((outside * w_val).sum()) + b_val
    vals = torch.full([(n1 + 1) * (n2 + 1)], v_out, dtype=torch.float32)
    e1 = torch.cat([one, one], dim=0)
    e2 = e1
    lo1 = n1
    lo2 = n1
    for d in range(n1 + n2 - 2, -1, -1):
        lo = max(0, d - n2 + 1)
        hi = min(d, n1 - 1)
        n = hi - lo + 1
        i = torch.arange(lo, hi + 1)
        j = d - i
        x = torch.stack([coll[i, j], (n1 - 1 - i).to(torch.float32) / norm,
                         (n2 - 1 - j).to(torch.float32) / norm], dim=1)
        o_r = lo - lo1 + 1
        o_b = lo - lo2 + 2
        z = torch.cat([e1[o_r + 1:o_r + 1 + n], e1[o_r:o_r + n], e2[o_b:o_b + n]], dim=1)
        u = torch.relu(torch.addmm(b_in, x, w_in) + z @ w_rec_s)
        h = torch.tanh(torch.addmm(b_out, u, w_out_t))
        vals[i * (n2 + 1) + j] = h @ w_val + b_val
        e2 = e1
        lo2 = lo1
        e1 = torch.cat([one, h, one], dim=0)
        lo1 = lo
    return vals.reshape(n1 + 1, n2 + 1)


@torch.no_grad()
def scan_value_map(net: ScanQNet, collision: np.ndarray) -> np.ndarray:
    """``float32 (n1 + 1, n2 + 1)``: the scan network's value of every cell of a matrix of any
    size, the outside value on row ``n1`` and column ``n2``. On a matrix up to the network's
    ``n_max`` this equals the padded 40 x 40 pass of :meth:`ScanQNet.q_map`."""
    coll = torch.from_numpy(np.ascontiguousarray(collision, dtype=np.float32))
    norm = float(max(net.n_max, *collision.shape))
    return _scan_values(coll, *net.inference_weights(), norm).numpy()


def scan_walk(net: ScanQNet, collision: np.ndarray, *, ctg: np.ndarray | None = None,
              table: RewardTable = RewardTable()) -> Episode:
    """One greedy episode from (0, 0) on ``collision`` (egocentric dynamics: a collision ends
    it, reaching ``(n1 - 1, n2 - 1)`` wins). ``ctg`` (``scheduler.cost_to_go_2d``) turns on
    the shield: a move into a dead end or a collision is replaced by the best live one and
    counted."""
    m = np.asarray(collision, dtype=np.bool_)
    n1, n2 = m.shape
    vals = scan_value_map(net, m).tolist()
    bias = net.move_bias.detach().numpy().astype(np.float64).tolist()
    grid = m.tolist()
    costs = table.move_costs().tolist()
    moves = ((1, 0), (0, 1), (1, 1))
    i = j = 0
    path = [(0, 0)]
    ret, interventions, outcome = 0.0, 0, -1
    for _ in range(n1 + n2):
        best, a = -np.inf, -1
        for b, (di, dj) in enumerate(moves):
            ni, nj = i + di, j + dj
            if ni < n1 and nj < n2:  # a robot with no steps left cannot run
                q = vals[ni][nj] + bias[b]
                if q > best:
                    best, a = q, b
        if ctg is not None:
            live = [b for b, (di, dj) in enumerate(moves)
                    if i + di < n1 and j + dj < n2 and ctg[i + di, j + dj] >= 0]
            if live and a not in live:
                a = max(live, key=lambda b: vals[i + moves[b][0]][j + moves[b][1]] + bias[b])
                interventions += 1
        i, j = i + moves[a][0], j + moves[a][1]
        path.append((i, j))
        if grid[i][j]:
            ret += table.collision
            outcome = OUTCOME_COLLISION
            break
        if i == n1 - 1 and j == n2 - 1:
            ret += table.goal
            outcome = OUTCOME_GOAL
            break
        near = any(grid[a_][b_] for a_ in range(max(i - 1, 0), min(i + 2, n1))
                   for b_ in range(max(j - 1, 0), min(j + 2, n2)))
        ret += costs[a] + (table.near_collision if near else 0.0)
    return Episode(outcome == OUTCOME_GOAL, OUTCOME_NAMES[outcome], len(path) - 1, ret,
                   np.array(path, dtype=np.int64), interventions)


def run_scan_episodes(policy, matrices: list[np.ndarray], *, shield: bool = False,
                      table: RewardTable = RewardTable()) -> list[Episode]:
    """Greedy episodes of a scan policy on matrices of any size (one scan per matrix)."""
    from scheduler import cost_to_go_2d

    return [scan_walk(policy.net, m, ctg=cost_to_go_2d(m) if shield else None, table=table)
            for m in matrices]
