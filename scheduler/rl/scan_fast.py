"""The scan network's inference pass as one compiled loop (numba): the shipped ``dqn``'s path.

:class:`~scheduler.rl.networks.ScanQNet` computes its per-cell states anti-diagonal by
anti-diagonal in TorchScript, about 80 small batched matrix products per 40 x 40 grid, whose
per-op overhead is most of an episode's CPU (about 5 of 7-8 ms). At inference nothing needs a
diagonal order: a cell depends only on ``(i+1, j)``, ``(i, j+1)`` and ``(i+1, j+1)``, so a
plain reverse row-major loop over the cells, keeping two rows of states, computes the same
recurrence

    h(i, j) = tanh(W2 relu(W1 [x(i, j), h(i+1, j), h(i, j+1), h(i+1, j+1)] + b1) + b2)

with the same float32 weights (the sums run in another order, so values agree to float32
rounding, not bit for bit; ``tests/test_rl_networks.py`` checks the Q-maps against the torch
forward and that the greedy actions are the same). Training keeps the torch scan (it needs
gradients).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _scan_value_kernel(coll, w_in, b_in, w_rec, w_out, b_out, outside, w_val, b_val,
                       norm):  # pragma: no cover - compiled
    """``float32 (n1 + 1, n2 + 1)``: ``v(h)`` of every cell of ``coll bool (n1, n2)``, the
    outside value on row ``n1`` and column ``n2``.

    ``w_in (3, H)``, ``b_in (H,)``: the cell input layer (collision bit, remaining steps of
    each robot / ``norm``); ``w_rec (3C, H)``: W1's successor columns ``[down | right |
    both]``; ``w_out (H, C)``, ``b_out (C,)``: W2; ``outside (C,)``; ``w_val (C,)``, ``b_val``.
    """
    n1, n2 = coll.shape
    hd = w_in.shape[1]
    c = outside.shape[0]
    v_out = np.float32(b_val)
    for k in range(c):
        v_out += outside[k] * w_val[k]
    vals = np.full((n1 + 1, n2 + 1), v_out, dtype=np.float32)
    below = np.empty((n2 + 1, c), dtype=np.float32)  # row i + 1 (column n2: outside)
    row = np.empty((n2 + 1, c), dtype=np.float32)  # row i
    for j in range(n2 + 1):
        below[j] = outside
    row[n2] = outside
    u = np.empty(hd, dtype=np.float32)
    acc = np.empty(c, dtype=np.float32)
    for i in range(n1 - 1, -1, -1):
        rem_i = np.float32((n1 - 1 - i) / norm)
        for j in range(n2 - 1, -1, -1):
            rem_j = np.float32((n2 - 1 - j) / norm)
            x0 = np.float32(1.0) if coll[i, j] else np.float32(0.0)
            for k in range(hd):
                u[k] = b_in[k] + x0 * w_in[0, k] + rem_i * w_in[1, k] + rem_j * w_in[2, k]
            for m in range(c):
                hdn = below[j, m]
                hrt = row[j + 1, m]
                hbo = below[j + 1, m]
                for k in range(hd):
                    u[k] += hdn * w_rec[m, k] + hrt * w_rec[c + m, k] + hbo * w_rec[2 * c + m, k]
            for m in range(c):
                acc[m] = b_out[m]
            for k in range(hd):
                uk = u[k]
                if uk > 0:
                    for m in range(c):
                        acc[m] += uk * w_out[k, m]
            v = np.float32(b_val)
            for m in range(c):
                hm = np.float32(np.tanh(acc[m]))
                row[j, m] = hm
                v += hm * w_val[m]
            vals[i, j] = v
        below, row = row, below
        row[n2] = outside
    return vals


def scan_weights(net) -> tuple:
    """The scan network's weights as contiguous float32 arrays, in the kernel's layout
    (:meth:`~scheduler.rl.networks.ScanQNet.inference_weights`)."""
    *arrays, b_val = net.inference_weights()
    return (*(np.ascontiguousarray(t.numpy(), dtype=np.float32) for t in arrays), b_val)


def scan_value_map_fast(net, collision: np.ndarray, norm: float | None = None,
                        weights: tuple | None = None) -> np.ndarray:
    """``float32 (n1 + 1, n2 + 1)``: the scan network's value of every cell of ``collision``
    (any size; remaining steps divided by ``norm``, default ``max(n_max, n1, n2)``), the
    outside value on row ``n1`` and column ``n2``."""
    m = np.ascontiguousarray(collision, dtype=np.bool_)
    if norm is None:
        norm = float(max(net.n_max, *m.shape))
    w = scan_weights(net) if weights is None else weights
    return _scan_value_kernel(m, *w[:7], np.float32(w[7]), float(norm))


def scan_q_maps_fast(net, grids: np.ndarray) -> np.ndarray:
    """``float32 (B, 3, P, P)``: :meth:`ScanQNet.q_map` of padded ``(B, P, P)`` grids."""
    grids = np.asarray(grids)
    b, p = grids.shape[0], net.n_max
    w = scan_weights(net)
    bias = net.move_bias.detach().numpy().astype(np.float32)
    out = np.empty((b, 3, p, p), dtype=np.float32)
    for k in range(b):
        vals = scan_value_map_fast(net, grids[k], float(p), w)
        out[k, 0] = vals[1:, :p] + bias[0]  # down: (i + 1, j)
        out[k, 1] = vals[:p, 1:] + bias[1]  # right: (i, j + 1)
        out[k, 2] = vals[1:, 1:] + bias[2]  # both: (i + 1, j + 1)
    return out
