"""Trained policies on disk, and ``policy_solve``: a schedule from a policy, optionally shielded.

A policy file is ``torch.save({"format", "version", "config" (json), "state_dict", "metrics"
(json)})`` and is read with ``torch.load(weights_only=True)`` (no pickle of code). The shipped
policies live in ``scheduler/policies/`` (``manifest.json`` says how each was trained).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from robots.files import atomic_write_bytes

from .config import DDQNConfig
from .errors import PolicyFileError, RLConfigError
from .local_view import ViewSpec
from .networks import GridQMap, ScanQNet, build_network, obs_to_torch

POLICY_FORMAT = "fibresim-rl-policy"
POLICY_VERSION = 1
POLICY_DIR = Path(__file__).resolve().parent.parent / "policies"
#: ``dqn``: the scan network on the source's 40 x 40 task; ``dqn-local`` (also ``dqn-window``):
#: the same network read on a receding window of a matrix of any size
#: (:mod:`scheduler.rl.window_walk`, no solver information, never the whole matrix);
#: ``dqn-scan``: the same network read on the whole matrix (:mod:`scheduler.rl.scan_walk`, no
#: solver information); ``dqn-local-marks``: the egocentric CNN whose view carries exact
#: whole-matrix reach marks (solver information: each cell's feasibility from a backward pass
#: over the matrix)
#: ``dqn-40.pt`` holds the fine-tuned 40 x 40 weights; ``dqn-scan.pt`` the same network's
#: previous weights, which the any-size readers keep (the fine-tune is for 30-40 matrices)
DEFAULT_POLICIES = {"dqn": "dqn-40.pt", "dqn-local": "dqn-scan.pt", "dqn-scan": "dqn-scan.pt",
                    "dqn-window": "dqn-scan.pt", "dqn-local-marks": "dqn-local.pt"}
#: shipped names whose scan policy is read on matrices of any size
ANY_SIZE_ALGOS = frozenset({"dqn-local", "dqn-scan", "dqn-window"})
#: shipped names whose scan policy is read through a window (:class:`WindowSpec` defaults)
WINDOW_ALGOS = frozenset({"dqn-local", "dqn-window"})


class Policy:
    """A Q-network in eval mode with its config; ``q_batch`` gives greedy Q-values."""

    def __init__(self, config: DDQNConfig, network: torch.nn.Module,
                 metrics: dict[str, Any] | None = None, path: str | None = None,
                 any_size: bool = False, window: Any = None) -> None:
        if any_size and config.network != "scan":
            raise RLConfigError(f"{path}: only a scan network reads matrices of any size "
                                f"(this one is {config.network!r})")
        self.config = config
        self.net = network.eval()
        self.metrics = metrics or {}
        self.path = path
        #: a scan network read on the whole matrix of any size (``scan_walk``), not padded
        self.any_size = any_size or window is not None
        #: a :class:`~scheduler.rl.window_walk.WindowSpec`: the scan read on a receding
        #: window instead of the whole matrix (``window_walk``); None: not windowed
        self.window = window
        #: the scan network's Q-maps from the compiled loop (False: the torch forward)
        self.fast_scan = True
        #: a scan network's Q-maps averaged over the grid and its transpose (False: one pass)
        self.symmetric = True

    @property
    def is_local(self) -> bool:
        """Reads matrices of any size (the egocentric CNN, or a scan read on the matrix)."""
        return self.config.network == "local" or self.any_size

    @property
    def view_spec(self) -> ViewSpec:
        return ViewSpec(self.config.window, tuple(self.config.scales),
                        tuple(self.config.relative_scales), self.config.exact_reach)

    @torch.no_grad()
    def q_batch(self, obs: object) -> np.ndarray:
        return self.net(obs_to_torch(obs)).numpy()

    @torch.no_grad()
    def q_maps(self, grids: np.ndarray) -> np.ndarray | None:
        """``float32 (B, 3, P, P)`` for a Q-map network, else None. A scan network runs its
        compiled inference loop (:mod:`scheduler.rl.scan_fast`, the same recurrence and
        weights, about 3x less CPU than the TorchScript scan) unless ``fast_scan`` is off,
        on the grid and on its transpose, and averages them (:func:`symmetric_q_maps`)
        unless ``symmetric`` is off."""
        if not isinstance(self.net, GridQMap):
            return None
        if self.symmetric and isinstance(self.net, ScanQNet):
            return symmetric_q_maps(self._one_pass, grids)
        return self._one_pass(grids)

    def _one_pass(self, grids: np.ndarray) -> np.ndarray:
        if self.fast_scan and isinstance(self.net, ScanQNet):
            from .scan_fast import scan_q_maps_fast

            return scan_q_maps_fast(self.net, grids)
        return self.net.q_map(torch.from_numpy(np.ascontiguousarray(grids))).numpy()


#: the action a move becomes when the robots swap roles: down <-> right, both stays
TRANSPOSED_ACTIONS = (1, 0, 2)


def symmetric_q_maps(q_maps, grids: np.ndarray) -> np.ndarray:
    """``float32 (B, 3, P, P)``: the mean of ``q_maps(grids)`` and the Q-maps of the transposed
    grids mapped back (the task's one symmetry: swapping the two robots transposes the matrix,
    turns "down" into "right" and keeps the goal corner). The result is equivariant exactly:
    the maps of ``grids`` transposed are these maps transposed, with down and right swapped.

    ``q_maps``: ``(B, P, P) -> (B, 3, P, P)``; ``grids (B, P, P)``.
    """
    grids = np.asarray(grids)
    q = q_maps(grids)
    q_t = q_maps(np.ascontiguousarray(np.swapaxes(grids, 1, 2)))
    return (np.float32(0.5) * (q + np.swapaxes(q_t, 2, 3)[:, list(TRANSPOSED_ACTIONS)])
            ).astype(np.float32)


def save_policy(path: str | Path, config: DDQNConfig, network: torch.nn.Module,
                metrics: dict[str, Any] | None = None) -> Path:
    """Write a policy file atomically."""
    import io

    buf = io.BytesIO()
    torch.save({
        "format": POLICY_FORMAT,
        "version": POLICY_VERSION,
        "config": json.dumps(config.to_dict(), sort_keys=True),
        "state_dict": {k: v.detach().clone() for k, v in network.state_dict().items()},
        "metrics": json.dumps(metrics or {}, sort_keys=True),
    }, buf)
    return atomic_write_bytes(path, buf.getvalue())


def torch_load_untrusted(path: str | Path, what: str) -> dict[str, Any]:
    """``torch.load(weights_only=True)`` with a clear :class:`PolicyFileError` on any failure."""
    path = Path(path)
    if not path.is_file():
        raise PolicyFileError(f"{path}: {what} file not found")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupt zip, truncated file, foreign pickle: all the same to us
        raise PolicyFileError(
            f"{path}: not a readable {what} file ({type(exc).__name__}: {str(exc)[:200]}); "
            "it is corrupt or was not written by `sim train`"
        ) from None
    if not isinstance(data, dict):
        raise PolicyFileError(f"{path}: not a {what} file (top level is {type(data).__name__})")
    return data


def load_policy(path: str | Path, any_size: bool = False, window: Any = None) -> Policy:
    """Load a policy file (or the best policy inside a training run directory);
    ``any_size``: a scan network read on whole matrices of any size (``dqn-local``);
    ``window``: a ``WindowSpec``, the scan read on a receding window (``dqn-window``)."""
    path = Path(path)
    if path.is_dir():
        path = path / "policy_best.pt"
    data = torch_load_untrusted(path, "policy")
    if data.get("format") != POLICY_FORMAT:
        raise PolicyFileError(
            f"{path}: format {data.get('format')!r} is not {POLICY_FORMAT!r} (a checkpoint? "
            "pass the run directory or its policy_best.pt)"
        )
    if data.get("version") != POLICY_VERSION:
        raise PolicyFileError(f"{path}: policy version {data.get('version')} unsupported")
    try:
        config = DDQNConfig.from_dict(json.loads(data["config"]), where=str(path))
        net = build_network(config)
        net.load_state_dict(data["state_dict"])
        metrics = json.loads(data.get("metrics", "{}"))
    except (KeyError, ValueError, RuntimeError, RLConfigError) as exc:
        raise PolicyFileError(f"{path}: policy file inconsistent ({exc})") from None
    if window is not None and config.network != "scan":
        raise RLConfigError(f"{path}: only a scan network reads a window (this one is "
                            f"{config.network!r})")
    return Policy(config, net, metrics, str(path), any_size=any_size, window=window)


def shipped_window(algo: str) -> Any:
    """The ``WindowSpec`` a shipped name reads through (None: not windowed)."""
    if algo not in WINDOW_ALGOS:
        return None
    from .window_walk import SHIPPED_VIEW

    return SHIPPED_VIEW


def load_shipped_policy(algo: str) -> Policy:
    """The shipped policy of ``algo`` (``dqn``, ``dqn-local``/``dqn-window``, ``dqn-scan``,
    ``dqn-local-marks``)."""
    return load_policy(default_policy_path(algo), any_size=algo in ANY_SIZE_ALGOS,
                       window=shipped_window(algo))


def default_policy_path(algo: str = "dqn") -> Path:
    """The shipped policy file for ``algo`` (``dqn``: 40 x 40; ``dqn-local``: the same file,
    read on any size; ``dqn-local-marks``: the egocentric CNN with exact reach marks)."""
    if algo not in DEFAULT_POLICIES:
        raise RLConfigError(f"algo {algo!r}: expected one of {sorted(DEFAULT_POLICIES)}")
    return POLICY_DIR / DEFAULT_POLICIES[algo]


_CACHE: dict[str, Policy] = {}


class single_thread:
    """Run torch on one CPU thread inside the block: for these small networks one thread is
    faster than several (no fork-join per layer) and leaves the other cores to the caller."""

    def __enter__(self) -> None:
        self._saved = torch.get_num_threads()
        torch.set_num_threads(1)

    def __exit__(self, *exc: object) -> None:
        torch.set_num_threads(self._saved)


def _cached_policy(path: Path, any_size: bool = False, window: Any = None) -> Policy:
    key = f"{path.resolve()}|{any_size}|{window}"
    if key not in _CACHE:
        _CACHE[key] = load_policy(path, any_size=any_size, window=window)
    return _CACHE[key]


def policy_solve(matrix: np.ndarray, algo: str = "dqn", shield: bool = False,
                 policy_path: str | Path | None = None) -> tuple[np.ndarray, dict[str, Any]]:
    """A schedule ``int64 (S, 2)`` from (0, 0) played greedily by a trained policy.

    ``algo="dqn"`` uses the 40 x 40 policy (matrices up to its ``n_max`` per axis),
    ``"dqn-local"`` (also ``"dqn-window"``) reads any size through a receding window (no
    solver information, never the whole matrix), ``"dqn-scan"`` reads any size: the shipped
    scan network on the whole matrix (no solver information); ``"dqn-local"`` given a
    ``policy_path`` to an egocentric policy plays that one (the shipped
    ``dqn-local-marks`` file's view holds exact reach marks: solver information).
    ``shield=True`` masks actions into a collision or a dead end (exactly, from
    ``scheduler.cost_to_go_2d``). ``info``: ``success`` (goal reached without collision),
    ``outcome``, ``steps``, ``episode_return``,
    ``shield_interventions``, ``inference_seconds`` and ``policy``. A failed episode returns the
    path up to the failure with ``success=False``; the caller decides. In the source's
    environment a move past a robot's last step is clipped and can leave the state unchanged:
    such repeats are dropped from the path (every returned move advances a robot) and counted
    in ``info["idle_steps"]``.
    """
    from scheduler._checks import as_collision_matrix

    from .rollout import run_grid_episodes, run_local_episodes
    from .scan_walk import run_scan_episodes

    m = as_collision_matrix(matrix)
    path = Path(policy_path) if policy_path is not None else default_policy_path(algo)
    policy = _cached_policy(path)
    if algo == "dqn-window" or (algo == "dqn-local" and not policy.is_local):
        if policy.config.network != "scan":
            raise RLConfigError(f"{path}: algo {algo!r} needs an egocentric or a scan policy "
                                f"(this one is {policy.config.network!r})")
        from .window_walk import SHIPPED_VIEW

        policy = _cached_policy(path, any_size=True, window=SHIPPED_VIEW)
    elif algo == "dqn-scan" and not policy.is_local:
        if policy.config.network != "scan":
            raise RLConfigError(f"{path}: algo 'dqn-scan' needs a scan policy (this one is "
                                f"{policy.config.network!r})")
        policy = _cached_policy(path, any_size=True)
    if not policy.is_local:
        p = policy.config.n_max
        if m.shape[0] > p or m.shape[1] > p:
            raise RLConfigError(
                f"matrix {m.shape}: the dqn policy reads at most {p} x {p}; use "
                "algo='dqn-local' (any size) or an exact solver"
            )
    with single_thread():
        t0 = time.perf_counter()
        if policy.window is not None:
            from .window_walk import run_window_episodes

            (ep,) = run_window_episodes(policy, [m], shield=shield)
        elif policy.any_size:
            (ep,) = run_scan_episodes(policy, [m], shield=shield)
        elif policy.is_local:
            (ep,) = run_local_episodes(policy, [m], shield=shield)
        else:
            (ep,) = run_grid_episodes(policy, [m], shield=shield)
        seconds = time.perf_counter() - t0
    keep = np.ones(len(ep.path), dtype=bool)
    keep[1:] = (np.diff(ep.path, axis=0) != 0).any(axis=1)
    return ep.path[keep], {
        "idle_steps": int((~keep).sum()),
        "success": ep.success,
        "outcome": ep.outcome,
        "steps": ep.steps,
        "episode_return": ep.episode_return,
        "shield_interventions": ep.interventions,
        "inference_seconds": seconds,
        "policy": str(path),
    }


def ship_policy(run_dir: str | Path, algo: str, evaluation: dict[str, Any],
                notes: str = "") -> Path:
    """Copy a run's best policy into ``scheduler/policies/`` and record it in ``manifest.json``.

    The manifest entry holds the file's sha256, the run's config, seed and command (from
    ``config.json``), its training wall time and best metrics (``summary.json``), and the
    held-out ``evaluation`` (from :func:`scheduler.rl.evaluation.evaluate_policy`).
    """
    from robots.files import atomic_write_json, sha256_file

    run = Path(run_dir)
    src = run / "policy_best.pt"
    load_policy(src)  # refuse to ship an unreadable file
    dst = default_policy_path(algo)
    atomic_write_bytes(dst, src.read_bytes())
    manifest_path = POLICY_DIR / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    run_cfg = json.loads((run / "config.json").read_text())
    summary = json.loads((run / "summary.json").read_text())
    manifest[algo] = {
        "file": dst.name,
        "sha256": sha256_file(dst),
        "bytes": dst.stat().st_size,
        "seed": run_cfg["seed"],
        "command": run_cfg.get("command"),
        "config": run_cfg["config"],
        "train_wall_s": summary["wall_s"],
        "best_during_training": summary["best"],
        "heldout_evaluation": evaluation,
        "notes": notes,
    }
    atomic_write_json(manifest_path, manifest)
    return dst
