"""Q-networks (torch): the source's CNN, a lean CNN, a fully convolutional Q-map, the local net.

All take a batch of observations as the environment gives them (``uint8 (B, P, P, 2)`` for the
source environment; ``{"window": uint8 (B, S, k, k), "goal": float32 (B, 5)}`` for the
egocentric one) and return ``float32 (B, 3)`` Q-values.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from .config import DDQNConfig


def _grid_input(obs: torch.Tensor) -> torch.Tensor:
    """``uint8 (B, P, P, 2)`` -> ``float32 (B, 2, P, P)`` (the source's cast-and-normalise)."""
    return obs.permute(0, 3, 1, 2).to(torch.float32)


class SourceQNet(nn.Module):
    """The source's Q-network (thesis Fig. 3.7): conv 32 4x4/2, conv 64 2x2/1, dense 256, 3."""

    def __init__(self, n_max: int = 40) -> None:
        super().__init__()
        s1 = (n_max - 4) // 2 + 1
        s2 = s1 - 1
        self.features = nn.Sequential(
            nn.Conv2d(2, 32, 4, stride=2), nn.ReLU(), nn.Conv2d(32, 64, 2, stride=1), nn.ReLU(),
            nn.Flatten(),
        )
        self.head = nn.Sequential(nn.Linear(64 * s2 * s2, 256), nn.ReLU(), nn.Linear(256, 3))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(_grid_input(obs)))


class LeanQNet(nn.Module):
    """Leaner CNN (SPEC.md): conv 32 4x4/2, conv 64 3x3/2, dense 128, 3 (0.68 M parameters)."""

    def __init__(self, n_max: int = 40) -> None:
        super().__init__()
        s1 = (n_max - 4) // 2 + 1
        s2 = (s1 - 3) // 2 + 1
        self.features = nn.Sequential(
            nn.Conv2d(2, 32, 4, stride=2), nn.ReLU(), nn.Conv2d(32, 64, 3, stride=2), nn.ReLU(),
            nn.Flatten(),
        )
        self.head = nn.Sequential(nn.Linear(64 * s2 * s2, 128), nn.ReLU(), nn.Linear(128, 3))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(_grid_input(obs)))


class GridQMap(nn.Module):
    """A Q-network that maps a whole collision grid to a Q-map ``(B, 3, P, P)`` in one pass.

    ``forward`` reads the map at the observation's position channel, so a Q-map network plays
    the source's environment like any other network, while an episode (and the Q-values of
    every state of a matrix, for training) costs one ``q_map`` call.
    """

    def q_map(self, collision: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        qmap = self.q_map(obs[..., 0])
        onehot = obs[..., 1].to(torch.float32)[:, None]
        return (qmap * onehot).sum(dim=(2, 3))


class QMapNet(GridQMap):
    """Fully convolutional Q-network: a Q-map ``(B, 3, P, P)`` read at the position channel.

    The map depends on the collision channel (plus two fixed channels: the remaining steps of
    each robot to the goal corner) but not on the position, so one pass serves a whole episode
    and every state of a matrix at once. Dilated 3x3 convolutions give a receptive field of 35
    cells, i.e. nearly the whole 40 x 40 grid.
    """

    def __init__(self, n_max: int = 40, channels: int = 32,
                 dilations: tuple[int, ...] = (1, 1, 2, 4, 8, 1)) -> None:
        super().__init__()
        r = torch.arange(n_max, dtype=torch.float32)
        rem = (n_max - 1 - r) / n_max
        coords = torch.stack([rem[:, None].expand(n_max, n_max), rem[None, :].expand(n_max, n_max)])
        self.register_buffer("coords", coords, persistent=False)
        layers: list[nn.Module] = []
        c_in = 3
        for d in dilations:
            layers += [nn.Conv2d(c_in, channels, 3, padding=d, dilation=d), nn.ReLU()]
            c_in = channels
        layers.append(nn.Conv2d(channels, 3, 1))
        self.body = nn.Sequential(*layers)

    def q_map(self, collision: torch.Tensor) -> torch.Tensor:
        """``(B, P, P)`` collision grid (any dtype) -> ``float32 (B, 3, P, P)`` Q-values."""
        x = collision.to(torch.float32)[:, None]
        x = torch.cat([x, self.coords[None].expand(len(x), -1, -1, -1)], dim=1)
        return self.body(x)


@torch.jit.script
def _scan_forward(pre: torch.Tensor, outside: torch.Tensor, w_rec_s: torch.Tensor,
                  w_out_t: torch.Tensor, b_out: torch.Tensor, p: int, keep: bool
                  ) -> tuple[torch.Tensor, list[torch.Tensor], list[torch.Tensor],
                             list[torch.Tensor]]:
    """The scan of :class:`ScanQNet`: ``pre (B, P*P, H)`` -> states ``(B, P*P, C)``, cells in
    anti-diagonal-major order (diagonal d = i + j ascending, then i ascending).

    ``w_rec_s (3C, H)``: the W1 columns of ``[down | right | both]`` stacked along the input;
    ``w_out_t (H, C)``, ``b_out (C,)``: W2 and b2. Each diagonal holds only its own cells; a
    diagonal's states are kept with one outside state at each end, so the three successors
    of a cell are three slices. With ``keep``, each diagonal's input ``z``, hidden ``u`` and
    state ``h`` are returned for :func:`_scan_backward`. TorchScript: about 1000 small ops
    per pass, whose Python overhead would otherwise dominate.
    """
    b = pre.shape[0]
    hd = pre.shape[2]
    c = outside.shape[0]
    one = outside.expand(b, 1, c)
    w_rec_b = w_rec_s.expand(b, 3 * c, hd)
    w_out_b = w_out_t.expand(b, hd, c)
    # e1, e2: diagonals d+1, d+2 over indices lo - 1 .. hi + 1 (both ends outside)
    e1 = torch.cat([one, one], dim=1)
    e2 = e1
    lo1 = p
    lo2 = p
    start = p * p
    diags: list[torch.Tensor] = []
    zs: list[torch.Tensor] = []
    us: list[torch.Tensor] = []
    for k in range(2 * p - 1):
        d = 2 * p - 2 - k
        lo = max(0, d - p + 1)
        n = min(d, p - 1) - lo + 1
        start -= n
        o_r = lo - lo1 + 1  # (i, j+1): diagonal d+1, index i; (i+1, j): index i+1
        o_b = lo - lo2 + 2  # (i+1, j+1): diagonal d+2, index i+1
        z = torch.cat([e1[:, o_r + 1:o_r + 1 + n], e1[:, o_r:o_r + n], e2[:, o_b:o_b + n]], dim=2)
        u = torch.relu(torch.baddbmm(pre[:, start:start + n], z, w_rec_b))
        h = torch.tanh(torch.baddbmm(b_out.expand(b, n, c), u, w_out_b))
        diags.append(h)
        if keep:
            zs.append(z)
            us.append(u)
        e2 = e1
        lo2 = lo1
        e1 = torch.cat([one, h, one], dim=1)
        lo1 = lo
    hs = diags.copy()
    diags.reverse()
    return torch.cat(diags, dim=1), zs, us, hs


@torch.jit.script
def _scan_backward(grad: torch.Tensor, zs: list[torch.Tensor], us: list[torch.Tensor],
                   hs: list[torch.Tensor], w_rec_s: torch.Tensor, w_out_t: torch.Tensor,
                   p: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor,
                                    torch.Tensor]:
    """Gradients of :func:`_scan_forward`'s states (``grad (B, P*P, C)``) with respect to
    ``(pre, outside, w_rec_s, w_out_t, b_out)``: the diagonals in reverse, each passing its
    state's gradient to the slices of the two diagonals it read (one scripted loop instead of
    some 1000 autograd nodes)."""
    b = grad.shape[0]
    c = grad.shape[2]
    hd = w_out_t.shape[0]
    n_diag = 2 * p - 1
    g_pre = torch.zeros(b, p * p, hd, dtype=grad.dtype)
    g_out = torch.zeros(c, dtype=grad.dtype)
    g_ws = torch.zeros_like(w_rec_s)
    g_wo = torch.zeros_like(w_out_t)
    g_bo = torch.zeros(c, dtype=grad.dtype)
    # gradient of each extended diagonal [outside, h, outside]; index 0 and 1: the two
    # all-outside diagonals before the first
    ge: list[torch.Tensor] = [torch.zeros(b, 2, c, dtype=grad.dtype),
                              torch.zeros(b, 2, c, dtype=grad.dtype)]
    los: list[int] = [p, p]
    starts: list[int] = []
    start = p * p
    for k in range(n_diag):
        d = 2 * p - 2 - k
        lo = max(0, d - p + 1)
        n = min(d, p - 1) - lo + 1
        start -= n
        starts.append(start)
        los.append(lo)
        ge.append(torch.zeros(b, n + 2, c, dtype=grad.dtype))
    w_s_t = w_rec_s.t()
    w_o_tt = w_out_t.t()
    for k in range(n_diag - 1, -1, -1):
        h = hs[k]
        u = us[k]
        z = zs[k]
        n = h.shape[1]
        start = starts[k]
        gek = ge[k + 2]
        gh = grad[:, start:start + n] + gek[:, 1:n + 1]
        g_out += gek[:, 0].sum(0) + gek[:, n + 1].sum(0)
        ga2 = gh * (1.0 - h * h)
        g_bo += ga2.sum((0, 1))
        g_wo += torch.mm(u.reshape(-1, hd).t(), ga2.reshape(-1, c))
        ga1 = torch.matmul(ga2, w_o_tt) * (u > 0).to(grad.dtype)
        g_pre[:, start:start + n] = ga1
        g_ws += torch.mm(z.reshape(-1, 3 * c).t(), ga1.reshape(-1, hd))
        gz = torch.matmul(ga1, w_s_t)
        lo = los[k + 2]
        o_r = lo - los[k + 1] + 1
        o_b = lo - los[k] + 2
        e1g = ge[k + 1]
        e2g = ge[k]
        e1g[:, o_r + 1:o_r + 1 + n] += gz[:, :, :c]
        e1g[:, o_r:o_r + n] += gz[:, :, c:2 * c]
        e2g[:, o_b:o_b + n] += gz[:, :, 2 * c:]
    g_out += ge[0].sum((0, 1)) + ge[1].sum((0, 1))
    return g_pre, g_out, g_ws, g_wo, g_bo


class _Scan(torch.autograd.Function):
    """The scan with its hand-written backward (:func:`_scan_backward`)."""

    @staticmethod
    def forward(ctx, pre, outside, w_rec_s, w_out_t, b_out, p: int):
        h, zs, us, hs = _scan_forward(pre, outside, w_rec_s, w_out_t, b_out, p, True)
        ctx.saved = (zs, us, hs, w_rec_s, w_out_t, p)
        return h

    @staticmethod
    def backward(ctx, grad):
        zs, us, hs, w_rec_s, w_out_t, p = ctx.saved
        g = _scan_backward(grad.contiguous(), zs, us, hs, w_rec_s, w_out_t, p)
        return (*g, None)


def successor_weights(w_rec: torch.Tensor, hidden: int) -> torch.Tensor:
    """``(3C, H)``: the successors' Linear weight ``w_rec (3H, C)`` as the scans read it, the
    blocks of a cell's successors ``[down | right | both]`` stacked by rows."""
    return torch.cat([w_rec[:hidden].t(), w_rec[hidden:2 * hidden].t(),
                      w_rec[2 * hidden:].t()], dim=0)


class ScanWeights(NamedTuple):
    """The scan network's weights laid out for the inference scans (detached, contiguous
    float32): ``w_in (3, H)``, ``b_in (H,)``, ``w_rec_s (3C, H)``
    (:func:`successor_weights`), ``w_out_t (H, C)``, ``b_out (C,)``, ``outside (C,)``,
    ``w_val (C,)``, ``b_val``."""

    w_in: torch.Tensor
    b_in: torch.Tensor
    w_rec_s: torch.Tensor
    w_out_t: torch.Tensor
    b_out: torch.Tensor
    outside: torch.Tensor
    w_val: torch.Tensor
    b_val: float


def scan_states(pre: torch.Tensor, outside: torch.Tensor, w_rec: torch.Tensor,
                w_out: torch.Tensor, b_out: torch.Tensor, p: int,
                manual_backward: bool = True) -> torch.Tensor:
    """The scan's states ``(B, P*P, C)`` from the layers' weights (``w_rec (3H, C)`` of the
    successors' Linear, ``w_out (C, H)``, ``b_out (C,)``): with a gradient wanted, the
    hand-written backward (``manual_backward``, about half the CPU of a training iteration)
    or autograd through the scripted forward; the same forward ops either way."""
    w_rec_s = successor_weights(w_rec, pre.shape[2])
    w_out_t = w_out.t()
    if manual_backward and torch.is_grad_enabled() and any(
            t.requires_grad for t in (pre, outside, w_rec, w_out, b_out)):
        return _Scan.apply(pre, outside, w_rec_s, w_out_t, b_out, p)
    return _scan_forward(pre, outside, w_rec_s, w_out_t, b_out, p, False)[0]


class ScanQNet(GridQMap):
    """A learned recurrent scan from the goal corner: the Q-map of every cell in one pass.

    A robot pair only moves forward (i+1, j+1 or both), so what a cell's future holds is in its
    lower-right quadrant. This network carries a learned state ``h (C,)`` per cell, computed
    anti-diagonal by anti-diagonal from the goal corner backwards (``2P - 1`` steps, a
    two-dimensional RNN in the manner of multi-dimensional RNNs / value-iteration networks):

        h(i, j) = tanh(W2 relu(W1 [x(i, j), h(i+1, j), h(i, j+1), h(i+1, j+1)] + b1) + b2)

    where ``x`` is the cell's collision bit and its two remaining-step coordinates, and cells
    beyond the grid hold a learned ``outside`` state. A learned linear value ``v(h)`` is read
    at every cell and ``Q(s, a) = v(h(s')) + b_a`` with ``s'`` the cell that ``a`` moves to (a
    move past the grid's edge reads the outside state), the form ``r(a) + V(s')`` of a
    deterministic Bellman backup. All weights are learned (random initialisation, trained on
    expert labels and Double DQN like the other networks); nothing of the exact solver runs at
    inference: the network sees only the observation (the collision grid). The structure (what
    a cell may depend on) is the prior, as a convolution's locality is for a CNN. ``aux(h)``
    gives two read-outs used only as training targets (a feasibility logit and the remaining
    makespan / P).
    """

    #: gradients by the scan's hand-written backward (False: autograd, the baseline)
    manual_backward = True

    def __init__(self, n_max: int = 40, channels: int = 16, hidden: int = 32) -> None:
        super().__init__()
        p = n_max
        self.n_max = p
        self.channels = channels
        r = torch.arange(p, dtype=torch.float32)
        rem = (p - 1 - r) / p
        coords = torch.stack([rem[:, None].expand(p, p), rem[None, :].expand(p, p)])
        self.register_buffer("coords", coords.reshape(2, p * p), persistent=False)
        # cells in anti-diagonal-major order (d = i + j, then i) and back
        order = [i * p + (d - i) for d in range(2 * p - 1)
                 for i in range(max(0, d - p + 1), min(d, p - 1) + 1)]
        order_t = torch.tensor(order, dtype=torch.int64)
        inverse = torch.empty_like(order_t)
        inverse[order_t] = torch.arange(p * p)
        self.register_buffer("diag_order", order_t, persistent=False)
        self.register_buffer("diag_inverse", inverse, persistent=False)
        self.hidden = hidden
        self.inp = nn.Linear(3, hidden)
        # the successors' parts of W1 as one matrix: [down | right | both] (C, 3H)
        self.rec = nn.Linear(channels, 3 * hidden, bias=False)
        self.out = nn.Linear(hidden, channels)
        self.outside = nn.Parameter(torch.zeros(channels))
        self.value = nn.Linear(channels, 1)
        self.move_bias = nn.Parameter(torch.zeros(3))
        self.aux_head = nn.Linear(channels, 2)

    @torch.no_grad()
    def inference_weights(self) -> ScanWeights:
        """The weights in the layout of the inference scans (``scan_walk``, ``window_walk``,
        ``scan_fast``)."""
        def flat(t: torch.Tensor) -> torch.Tensor:
            return t.detach().contiguous().clone()

        return ScanWeights(flat(self.inp.weight.t()), flat(self.inp.bias),
                           flat(successor_weights(self.rec.weight, self.hidden)),
                           flat(self.out.weight.t()), flat(self.out.bias), flat(self.outside),
                           flat(self.value.weight[0]), float(self.value.bias[0]))

    def states(self, collision: torch.Tensor) -> torch.Tensor:
        """``(B, P, P)`` collision grid -> ``float32 (B, P, P, C)`` per-cell scan states."""
        p = self.n_max
        b = collision.shape[0]
        x = torch.cat([collision.to(torch.float32).reshape(b, 1, p * p),
                       self.coords[None].expand(b, -1, -1)], dim=1)  # (B, 3, P*P)
        pre = self.inp(x[:, :, self.diag_order].permute(0, 2, 1))  # (B, P*P, H)
        h = scan_states(pre, self.outside, self.rec.weight, self.out.weight, self.out.bias, p,
                        self.manual_backward)
        return h[:, self.diag_inverse].reshape(b, p, p, self.channels)

    def _q_from_states(self, h: torch.Tensor) -> torch.Tensor:
        p = self.n_max
        v = self.value(h)[..., 0]  # (B, P, P)
        v_out = self.value(self.outside)[0]
        vp = torch.nn.functional.pad(v, (0, 1, 0, 1), value=0.0)
        edge = torch.zeros(p + 1, p + 1, dtype=torch.bool)
        edge[p, :] = True
        edge[:, p] = True
        vp = torch.where(edge, v_out, vp)
        q = torch.stack([vp[:, 1:, :p], vp[:, :p, 1:], vp[:, 1:, 1:]], dim=1)  # MOVES order
        return q + self.move_bias[None, :, None, None]

    def q_map(self, collision: torch.Tensor) -> torch.Tensor:
        return self._q_from_states(self.states(collision))

    def q_and_aux(self, collision: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(Q-map (B, 3, P, P), aux (B, 2, P, P))`` from one scan (training only)."""
        h = self.states(collision)
        return self._q_from_states(h), self.aux_head(h).permute(0, 3, 1, 2)


class LocalQNet(nn.Module):
    """Egocentric Q-network: CNN over the multi-scale window, goal features, dense 256, 3."""

    def __init__(self, n_scales: int = 5, window: int = 16, n_goal: int = 5) -> None:
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(2 * n_scales, 32, 3, padding=1), nn.ReLU(),
            nn.Conv2d(32, 64, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(64, 64, 3, stride=2, padding=1), nn.ReLU(),
            nn.Flatten(),
        )
        s = (window + 1) // 2
        s = (s + 1) // 2
        self.head = nn.Sequential(nn.Linear(64 * s * s + n_goal, 256), nn.ReLU(),
                                  nn.Linear(256, 3))

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        x = obs["window"].to(torch.float32)
        x = x * (1.0 / 255.0)  # collision fractions, reach marks
        return self.head(torch.cat([self.features(x), obs["goal"].to(torch.float32)], dim=1))


@torch.no_grad()
def widen_scan(src: ScanQNet, hidden: int) -> ScanQNet:
    """A scan network with ``hidden`` hidden units whose outputs equal ``src``'s (narrower):
    the old units keep their weights, the new ones get fresh input and recurrent weights
    (the caller seeds torch) and zero output weights, so they start silent and learn."""
    h0 = src.hidden
    if hidden < h0:
        raise ValueError(f"widen_scan: {hidden} hidden units < the source's {h0}")
    net = ScanQNet(src.n_max, src.channels, hidden)
    net.inp.weight[:h0] = src.inp.weight
    net.inp.bias[:h0] = src.inp.bias
    for b in range(3):  # [down | right | both] blocks of W1's successor columns
        net.rec.weight[b * hidden:b * hidden + h0] = src.rec.weight[b * h0:(b + 1) * h0]
    net.out.weight.zero_()
    net.out.weight[:, :h0] = src.out.weight
    net.out.bias.copy_(src.out.bias)
    for name in ("outside", "move_bias"):
        getattr(net, name).copy_(getattr(src, name))
    net.value.load_state_dict(src.value.state_dict())
    net.aux_head.load_state_dict(src.aux_head.state_dict())
    return net


def build_network(config: DDQNConfig) -> nn.Module:
    """The Q-network named by ``config.network`` (weights seeded by the caller)."""
    if config.network == "source":
        return SourceQNet(config.n_max)
    if config.network == "lean":
        return LeanQNet(config.n_max)
    if config.network == "qmap":
        return QMapNet(config.n_max)
    if config.network == "scan":
        return ScanQNet(config.n_max, hidden=config.scan_hidden)
    return LocalQNet(len(config.scales) + len(config.relative_scales), config.window)


def obs_to_torch(obs: object) -> object:
    """numpy observation batch (array or dict of arrays) -> torch tensors (no copy if possible)."""
    if isinstance(obs, dict):
        return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in obs.items()}
    return torch.from_numpy(np.ascontiguousarray(obs))


def count_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())
