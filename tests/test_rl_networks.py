"""The scan Q-network: what each cell's Q-values may depend on, its Q-map form, a tiny run."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from scheduler.rl.config import DDQNConfig
from scheduler.rl.networks import ScanQNet, build_network
from scheduler.rl.policy import load_policy, policy_solve
from sim.cli import main


def _support(net: ScanQNet, i: int, j: int, a: int) -> np.ndarray:
    """``bool (P, P)``: input cells whose collision bit moves Q(i, j, a) (autograd)."""
    x = torch.zeros(1, net.n_max, net.n_max, requires_grad=True)
    net.q_map(x)[0, a, i, j].backward()
    return (x.grad[0].abs() > 0).numpy()


@pytest.mark.parametrize(("i", "j", "a"), [(10, 10, 0), (10, 10, 1), (10, 10, 2), (0, 25, 2),
                                           (38, 3, 0)])
def test_scan_q_reads_exactly_the_future_of_the_move(i, j, a):
    """Q(i, j, a) depends on every cell of the quadrant from the cell `a` moves to, on no other
    cell (moves are monotone; the scan runs backwards from the goal corner)."""
    torch.manual_seed(0)
    net = ScanQNet(n_max=40)
    di, dj = ((1, 0), (0, 1), (1, 1))[a]
    want = np.zeros((40, 40), dtype=bool)
    want[i + di:, j + dj:] = True
    assert (_support(net, i, j, a) == want).all()


def test_scan_states_match_the_recurrence_cell_by_cell():
    """The batched anti-diagonal scan equals the docstring's recurrence evaluated cell by cell
    (outside the grid: the learned outside state)."""
    torch.manual_seed(2)
    p = 7
    net = ScanQNet(n_max=p, channels=5, hidden=6)
    for prm in net.parameters():
        torch.nn.init.normal_(prm, std=0.5)
    grid = torch.from_numpy(np.random.default_rng(1).random((2, p, p)) < 0.4)
    with torch.no_grad():
        got = net.states(grid)
        hd = net.hidden
        w = net.rec.weight
        for b in range(2):
            h = {}
            def state(i, j, h=h):
                return h[(i, j)] if i < p and j < p else net.outside
            for d in range(2 * p - 2, -1, -1):
                for i in range(max(0, d - p + 1), min(d, p - 1) + 1):
                    j = d - i
                    rem = torch.tensor([(p - 1 - i) / p, (p - 1 - j) / p])
                    x = torch.cat([grid[b, i, j].float()[None], rem])
                    u = torch.relu(net.inp(x) + w[:hd] @ state(i + 1, j)
                                   + w[hd:2 * hd] @ state(i, j + 1)
                                   + w[2 * hd:] @ state(i + 1, j + 1))
                    h[(i, j)] = torch.tanh(net.out(u))
                    assert torch.allclose(got[b, i, j], h[(i, j)], atol=1e-5)
        v = net.value(got)[..., 0]
        q = net.q_map(grid)
        assert torch.allclose(q[:, 2, 2, 3], v[:, 3, 4] + net.move_bias[2], atol=1e-5)
        assert torch.allclose(q[:, 0, p - 1, 3], net.value(net.outside)[0] + net.move_bias[0],
                              atol=1e-5)


def test_scan_forward_reads_the_q_map_at_the_position():
    """forward(obs) equals q_map(grid) read at the position channel (one pass per episode)."""
    torch.manual_seed(1)
    net = build_network(DDQNConfig(network="scan"))
    grid = torch.from_numpy(np.random.default_rng(0).random((3, 40, 40)) < 0.3)
    pos = [(0, 0), (17, 5), (39, 38)]
    obs = torch.zeros(3, 40, 40, 2, dtype=torch.uint8)
    obs[..., 0] = grid
    for b, (i, j) in enumerate(pos):
        obs[b, i, j, 1] = 1
    with torch.no_grad():
        qmap = net.q_map(grid)
        q = net(obs)
    for b, (i, j) in enumerate(pos):
        assert torch.allclose(q[b], qmap[b, :, i, j])


def _tiny_scan_args(out, pretrain_steps: int) -> list[str]:
    return ["train", "--network", "scan", "--matrix-family", "families",
            "--pretrain-steps", str(pretrain_steps), "--pretrain-batch", "2",
            "--aux-weight", "1", "--dagger-weight", "5", "--iterations", "20",
            "--initial-collect-steps", "20", "--batch-size", "16", "--replay-capacity", "200",
            "--margin-weight", "1", "--eval-interval", "2", "--eval-episodes", "3",
            "--checkpoint-interval", "10", "--out", str(out), "--quiet"]


def test_scan_tiny_pretraining_run(tmp_path, capsys):
    """`sim train --network scan --aux-weight 1` pre-trains, saves and plays a policy; fewer
    pre-training steps on resume end pre-training where the run is."""
    from scheduler import source_random_matrix

    out = tmp_path / "scan"
    assert main(_tiny_scan_args(out, 4)) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["pretrain_steps"] == 4 and summary["iterations"] == 20
    assert main(_tiny_scan_args(out, 2)) == 0
    assert json.loads(capsys.readouterr().out)["pretrain_steps"] == 4
    policy = load_policy(out)
    assert isinstance(policy.net, ScanQNet)
    m = source_random_matrix(np.random.default_rng(0))
    path, info = policy_solve(m, policy_path=out / "policy_last.pt", shield=True)
    assert info["success"] and path[-1].tolist() == [m.shape[0] - 1, m.shape[1] - 1]


def test_scan_hand_written_backward_is_the_gradient():
    """The scan's hand-written backward passes gradcheck and equals autograd on ScanQNet."""
    from scheduler.rl.networks import ScanQNet, scan_states

    torch.manual_seed(0)
    p, b, c, h = 5, 2, 3, 4
    args = (torch.randn(b, p * p, h, dtype=torch.float64), torch.randn(c, dtype=torch.float64),
            torch.randn(3 * h, c, dtype=torch.float64), torch.randn(c, h, dtype=torch.float64),
            torch.randn(c, dtype=torch.float64))
    args = tuple(a.requires_grad_() for a in args)
    assert torch.autograd.gradcheck(lambda *a: scan_states(*a, p), args)
    net = ScanQNet(n_max=12)
    grid = torch.from_numpy(np.random.default_rng(0).random((3, 12, 12)) < 0.3)
    grads = []
    for manual in (True, False):
        net.zero_grad()
        net.manual_backward = manual
        q, aux = net.q_and_aux(grid)
        ((q * torch.linspace(-1, 1, q.numel()).reshape(q.shape)).sum() + aux.square().sum()
         ).backward()
        grads.append([prm.grad.clone() for prm in net.parameters()])
    for g_manual, g_auto in zip(*grads, strict=True):
        torch.testing.assert_close(g_manual, g_auto, rtol=1e-4, atol=1e-5)


def test_scan_fast_inference_equals_the_torch_forward():
    """The compiled inference loop (scheduler.rl.scan_fast) gives the torch scan's Q-maps to
    float32 rounding and the same greedy action in every cell, for random and shipped weights."""
    from scheduler.rl.families import heldout_family
    from scheduler.rl.rewards import pad_matrix
    from scheduler.rl.scan_fast import scan_q_maps_fast

    torch.manual_seed(5)
    nets = [ScanQNet(n_max=40), load_policy("scheduler/policies/dqn-40.pt").net]
    mats = heldout_family("random-walk-7").matrices(3) + heldout_family("detour-walls").matrices(3)
    grids = np.stack([pad_matrix(m, 40) for m in mats])
    for net in nets:
        with torch.no_grad():
            ref = net.q_map(torch.from_numpy(grids)).numpy()
        fast = scan_q_maps_fast(net, grids)
        assert fast.shape == ref.shape and fast.dtype == np.float32
        np.testing.assert_allclose(fast, ref, rtol=0, atol=2e-5)
        top2 = np.sort(ref, axis=1)
        clear = top2[:, 2] - top2[:, 1] > 1e-4  # cells without a float32 near-tie
        assert (fast.argmax(1) == ref.argmax(1))[clear].all()


def test_scan_fast_value_map_any_size_equals_the_torch_scan():
    """On a rectangle larger than n_max, the compiled value map equals scan_walk's TorchScript
    one (remaining steps normalised by the longer side)."""
    from scheduler.rl.scan_fast import scan_value_map_fast
    from scheduler.rl.scan_walk import scan_value_map

    torch.manual_seed(6)
    net = ScanQNet(n_max=40)
    m = np.random.default_rng(0).random((53, 71)) < 0.2
    np.testing.assert_allclose(scan_value_map_fast(net, m), scan_value_map(net, m),
                               rtol=0, atol=2e-5)


def test_policy_q_maps_use_the_fast_scan_and_can_switch_it_off():
    """Policy.q_maps of a scan network: the compiled loop by default, the torch forward with
    fast_scan off; both play the same episodes."""
    from scheduler.rl.families import heldout_family
    from scheduler.rl.rollout import run_grid_episodes

    policy = load_policy("scheduler/policies/dqn-40.pt")
    mats = heldout_family("random-walk-7").matrices(5)
    fast = run_grid_episodes(policy, mats)
    policy.fast_scan = False
    slow = run_grid_episodes(policy, mats)
    for a, b in zip(fast, slow, strict=True):
        assert a.success == b.success and np.array_equal(a.path, b.path)


def test_widen_scan_keeps_the_outputs_and_the_new_units_learn():
    """widen_scan: a wider scan network with the same Q-maps and aux read-outs; the new units'
    output weights get a gradient (they start silent, not dead)."""
    from scheduler.rl.networks import widen_scan

    torch.manual_seed(7)
    src = ScanQNet(n_max=12, channels=5, hidden=6)
    wide = widen_scan(src, 10)
    g = torch.from_numpy(np.random.default_rng(1).random((2, 12, 12)) < 0.2)
    q0, a0 = src.q_and_aux(g)
    q1, a1 = wide.q_and_aux(g)
    assert wide.hidden == 10
    torch.testing.assert_close(q1, q0, rtol=0, atol=1e-6)
    torch.testing.assert_close(a1, a0, rtol=0, atol=1e-6)
    q1.sum().backward()
    assert wide.out.weight.grad[:, 6:].abs().sum() > 0
    with pytest.raises(ValueError):
        widen_scan(wide, 8)
