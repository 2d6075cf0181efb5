"""The source's collision-control environment and the egocentric one: rewards, layout, data."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given
from hypothesis import strategies as st

from robots.files import atomic_save_npy, atomic_save_npz
from scheduler import rl
from scheduler.rl import CollisionControlEnv, EgocentricCollisionEnv, MatrixDatasetError
from scheduler.rl.local_view import MatrixView, ViewSpec

RIGHT, DOWN, DIAG = 0, 1, 2

# 4 x 4, one collision at (1, 2); padded to 5 x 5 the matrix starts at (1, 1)
HAND = np.array(
    [[0, 0, 0, 0],
     [0, 0, 1, 0],
     [0, 0, 0, 0],
     [0, 0, 0, 0]], dtype=bool)


def _env(**kw) -> CollisionControlEnv:
    return CollisionControlEnv(n_max=5, n_min=3, **kw)


def test_reward_table_hand_made_collision_and_proximity():
    """Diagonal next to a collision costs -0.01 - 0.1; moving into it costs -1 and ends."""
    env = _env()
    env.reset(seed=0, options={"matrix": HAND})
    _, r, term, trunc, info = env.step(DIAG)  # (0,0) -> (1,1): (1,2) is a neighbour
    assert r == pytest.approx(-0.11) and not term and not trunc
    assert info["position"] == (1, 1)
    _, r, term, _, info = env.step(DOWN)  # (1,1) -> (1,2): collision
    assert r == -1.0 and term and info["outcome"] == "collision"


def test_reward_table_hand_made_straight_goal_and_clipping():
    """Straight -0.02 far from collisions, +1 at the goal, clipped moves cost a step."""
    env = _env(max_steps=6)
    env.reset(seed=0, options={"matrix": HAND})
    _, r, *_ = env.step(RIGHT)  # (0,0) -> (1,0): neighbours (0..2, 0..1) are free
    assert r == pytest.approx(-0.02)
    _, r, *_ = env.step(RIGHT)  # (2,0)
    _, r, *_ = env.step(RIGHT)  # (3,0): last row of robot 1
    assert r == pytest.approx(-0.02)
    _, r, term, _, info = env.step(RIGHT)  # robot 1 has finished: clipped, stays at (3,0)
    assert info["position"] == (3, 0) and r == pytest.approx(-0.02) and not term
    _, r, term, trunc, info = env.step(DIAG)  # diagonal clipped to (3,1)
    assert info["position"] == (3, 1) and not term and not trunc
    _, r, term, trunc, _ = env.step(DOWN)  # 6th step: (3,2), time limit
    assert trunc and not term
    env.reset(options={"matrix": HAND})
    for a in (DIAG, RIGHT, RIGHT):
        _, r, term, *_ = env.step(a)
    assert not term  # at (3, 1)
    env.step(DOWN)
    _, r, term, _, info = env.step(DOWN)  # (3, 3) = goal
    assert r == 1.0 and term and info["outcome"] == "goal"


def test_observation_layout_zero_padded_top_left():
    """Channel 0 holds the matrix bottom-right, channel 1 a one-hot at the first cell."""
    env = CollisionControlEnv()
    obs, info = env.reset(seed=3)
    n1, n2 = info["n1"], info["n2"]
    assert obs.shape == (40, 40, 2) and obs.dtype == np.uint8
    assert not obs[: 40 - n1, :, 0].any() and not obs[:, : 40 - n2, 0].any()
    np.testing.assert_array_equal(obs[40 - n1 :, 40 - n2 :, 0], env.matrix)
    assert obs[..., 1].sum() == 1 and obs[40 - n1, 40 - n2, 1] == 1
    assert 30 <= n1 <= 40 and 30 <= n2 <= 40


def test_check_env_and_registration():
    """Both environments pass gymnasium's checker and are made by id."""
    check_env(gym.make(rl.ENV_ID).unwrapped, skip_render_check=True)
    check_env(gym.make(rl.LOCAL_ENV_ID, matrices=[np.zeros((50, 45), bool)]).unwrapped,
              skip_render_check=True)


@given(st.integers(0, 10_000))
def test_following_expert_labels_is_optimal(seed):
    """Playing any labelled optimal action reaches the goal in exactly the dp makespan."""
    env = CollisionControlEnv(expert_labels=True)
    _, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(80):
        a = int(rng.choice(np.flatnonzero(info["optimal_actions"])))
        _, _, term, _, info = env.step(a)
        if term:
            break
    assert info["outcome"] == "goal" and info["steps"] == info["optimal_steps"]


def test_dataset_sources(tmp_path):
    """Matrices come from a list, an .npz, a folder of .npy; bad ones give clear errors."""
    mats = [np.zeros((33, 35), bool), np.eye(31, dtype=bool)]
    mats[1][0, 0] = mats[1][-1, -1] = False
    atomic_save_npz(tmp_path / "d.npz", {"a": mats[0], "b": mats[1]})
    (tmp_path / "dir").mkdir()
    for k, m in enumerate(mats):
        atomic_save_npy(tmp_path / "dir" / f"{k}.npy", m)
    for src in (mats, tmp_path / "d.npz", tmp_path / "dir"):
        env = CollisionControlEnv(matrices=src)
        seen = {env.reset(seed=s)[1]["n1"] for s in range(20)}
        assert seen == {33, 31}
    with pytest.raises(MatrixDatasetError, match="does not fit"):
        CollisionControlEnv(matrices=[np.zeros((41, 30), bool)])
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(MatrixDatasetError.__mro__[1], match="not a readable"):
        CollisionControlEnv(matrices=tmp_path / "bad.npz")
    with pytest.raises(MatrixDatasetError, match="start or goal"):
        CollisionControlEnv(matrices=[np.ones((35, 35), bool)])


def test_egocentric_view_known_answer():
    """Scale 1 is the exact forward window; beyond the border reads as collision (255)."""
    m = np.zeros((6, 5), bool)
    m[2, 3] = True
    view = MatrixView(m, ViewSpec(window=4, scales=(1, 2)))
    window, goal = view.observe(np.array([[1, 2]]))
    fine = window[0, 0]
    assert fine[1, 1] == 255 and fine[0, 0] == 0  # (2, 3) relative (1, 1)
    assert (fine[:, 3] == 255).all()  # column 5 is outside the 5 columns
    assert fine[0, 2] == 0
    coarse = window[0, 1]  # 2 x 2 blocks: block (0,0) = rows 1-2, cols 2-3 holds 1 of 4
    assert coarse[0, 0] == round(255 / 4)
    assert coarse[3, 3] == 255
    np.testing.assert_allclose(goal[0, 4], (4 - 2) / 4)


def test_egocentric_env_border_is_a_wall():
    """Leaving the matrix is a collision in the egocentric environment."""
    env = EgocentricCollisionEnv(matrices=[np.zeros((3, 8), bool)])
    env.reset(seed=0)
    env.step(RIGHT)
    env.step(RIGHT)  # (2, 0): last row of robot 1
    _, r, term, _, info = env.step(RIGHT)
    assert term and r == -1.0 and info["outcome"] == "collision"


def test_egocentric_reach_marks_known_answer():
    """Reach marks: the dead cell before a wall reads 0; blocks give their reachable share."""
    m = np.zeros((6, 5), bool)
    m[2, 3] = m[3, 2] = m[3, 3] = True  # (2, 2) can only move into collisions: a dead end
    view = MatrixView(m, ViewSpec(window=4, scales=(1, 2), relative=()))
    window, _ = view.observe(np.array([[1, 1]]))
    fine, coarse = window[0, 2], window[0, 3]
    assert fine[1, 1] == 0 and fine[0, 0] == 255 and fine[1, 2] == 0
    assert coarse[0, 0] == round(3 * 255 // 4)  # rows 1-2, cols 1-2: (2, 2) is dead
    assert coarse[2, 1] == 255  # the goal's block
    assert (coarse[3] == 0).all()  # beyond the matrix


@given(st.integers(0, 500))
def test_egocentric_scale1_reach_matches_cost_to_go_inside_the_region(seed):
    """Where the exact region holds the whole rest of the matrix, reach = a schedule exists."""
    from scheduler import cost_to_go_2d, reallike_matrix

    m = reallike_matrix(np.random.default_rng(seed), 40, 36)
    view = MatrixView(m, ViewSpec(window=16, scales=(1,), relative=()))
    ctg = cost_to_go_2d(m)
    rng = np.random.default_rng(seed)
    # free cells from which the 16 x 16 window reaches the goal: every example checks some
    free = np.argwhere(~m[26:, 22:]) + np.array([26, 22])
    assert len(free) > 0
    pos = free[rng.integers(len(free), size=5)]
    window, _ = view.observe(pos)
    for p, w in zip(pos, window, strict=True):
        h, wd = m.shape[0] - p[0], m.shape[1] - p[1]
        np.testing.assert_array_equal(
            w[1, :h, :wd] == 255, ctg[p[0]:, p[1]:] >= 0)


@given(st.integers(0, 10_000))
def test_whole_matrix_reach_fast_path_equals_region_kernel(seed):
    """exact_reach >= 1 reads the marks from one whole-matrix pass: same bytes as per state."""
    from scheduler import reallike_matrix

    rng = np.random.default_rng(seed)
    m = reallike_matrix(rng, int(rng.integers(70, 200)), int(rng.integers(70, 200)))
    fast = MatrixView(m, ViewSpec(window=16, scales=(1, 4), relative=(1 / 32, 1 / 8),
                                  exact_reach=1.0))
    slow = MatrixView(m, ViewSpec(window=16, scales=(1, 4), relative=(1 / 32, 1 / 8),
                                  exact_reach=1.0))
    slow._reach_integral = None  # force the per-state region kernel
    pos = np.stack([rng.integers(0, m.shape[0], 20), rng.integers(0, m.shape[1], 20)], axis=1)
    a, ga = fast.observe(pos)
    b, gb = slow.observe(pos)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ga, gb)


def _region_reach_reference(m: np.ndarray, p, side: int) -> np.ndarray:
    """Marks of the ``side x side`` region ahead of ``p`` by their definition: free and a
    monotone free path to the goal or out of the region while inside the matrix."""
    n1, n2 = m.shape
    h, w = min(side, n1 - p[0]), min(side, n2 - p[1])
    reach = np.zeros((h, w), dtype=bool)
    for a in range(h - 1, -1, -1):
        for c in range(w - 1, -1, -1):
            i, j = p[0] + a, p[1] + c
            if m[i, j]:
                continue
            ok = (i, j) == (n1 - 1, n2 - 1)
            for da, dc in ((1, 0), (0, 1), (1, 1)):
                if i + da < n1 and j + dc < n2:
                    ok |= a + da >= h or c + dc >= w or bool(reach[a + da, c + dc])
            reach[a, c] = ok
    return reach


@given(st.integers(0, 10_000))
def test_region_reach_kernel_marks_what_the_definition_marks(seed):
    """Scale 1 of the per-state exact region (region wider than the window) is the definition's."""
    rng = np.random.default_rng(seed)
    m = rng.random((int(rng.integers(20, 90)), int(rng.integers(20, 90)))) < rng.uniform(0.05, 0.5)
    side = int(rng.integers(8, 40))
    view = MatrixView(m, ViewSpec(window=8, scales=(1,), relative=(), exact_reach=0.0))
    view._reach_side = side  # a region narrower than the matrix: its far edge is open
    view._reach_integral = None  # the per-state region kernel, not the whole-matrix pass
    pos = np.stack([rng.integers(0, m.shape[0], 12), rng.integers(0, m.shape[1], 12)], axis=1)
    window, _ = view.observe(pos)
    for p, wv in zip(pos, window, strict=True):
        ref = _region_reach_reference(m, p, side)[:8, :8]
        np.testing.assert_array_equal(wv[1, :ref.shape[0], :ref.shape[1]] == 255, ref)
