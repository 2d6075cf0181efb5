"""Offline-RL datasets in Minari format: expert episodes played through the gymnasium envs.

Two datasets, stored under ``<export>/minari`` (set ``MINARI_DATASETS_PATH`` to that folder and
``minari.load_dataset(id)`` loads them):

* ``fibresim/collision-control/expert-v0`` (kind ``source40``): the source's 40 x 40 x 2
  environment (``fibresim/CollisionControl-v0``) on windows of each geometry matrix that fit
  it: the whole matrix downscaled by block-OR (a cell collides when any cell of its block does,
  so a free downscaled path is conservative), and crops of 30-40 steps per axis anchored on the
  scenario's optimal path.
* ``fibresim/egocentric-collision/expert-v0`` (kind ``egocentric``): the egocentric environment
  (``fibresim/EgocentricCollision-v0``) on the full matrix.

Every episode is collected by stepping the environment with the actions of the exact optimum
(``scheduler.solve(..., algo="dp")``) of the matrix the environment plays; the environments
know no wait masks, so their optimum ignores them. Each episode's ``options`` name the scenario
(``scenario_id``, ``index``) and the window (``window = [i0, j0, rows, cols]`` in full-matrix
steps, ``scale`` the downscaling factor). Only two-robot scenarios have episodes.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from .errors import DatasetFileError
from .scenario_record import ScenarioRecord

MINARI_KINDS = ("source40", "egocentric")
MINARI_DATASET_IDS = {
    "source40": "fibresim/collision-control/expert-v0",
    "egocentric": "fibresim/egocentric-collision/expert-v0",
}
SOURCE_N_MAX = 40
CROP_RANGE = (30, 40)
CROPS_PER_SCENARIO = 2


@contextlib.contextmanager
def minari_datasets_path(path: str | os.PathLike) -> Iterator[Path]:
    """Point ``MINARI_DATASETS_PATH`` at ``path`` for the duration (restored afterwards)."""
    path = Path(path).resolve()
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield path
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def downscale_or(matrix: np.ndarray, factor: int) -> np.ndarray:
    """``bool (ceil(n1/f), ceil(n2/f))``: a cell is True when any cell of its f x f block is."""
    n1, n2 = matrix.shape
    m1, m2 = math.ceil(n1 / factor), math.ceil(n2 / factor)
    padded = np.zeros((m1 * factor, m2 * factor), dtype=np.bool_)
    padded[:n1, :n2] = matrix
    return padded.reshape(m1, factor, m2, factor).any(axis=(1, 3))


def optimal_actions(matrix: np.ndarray) -> np.ndarray | None:
    """Env actions (0 right = robot 0 runs, 1 down = robot 1 runs, 2 diagonal) of the optimum."""
    from scheduler import NoScheduleError, solve

    if matrix[0, 0] or matrix[-1, -1]:
        return None
    try:
        path = solve(matrix, algo="dp").path
    except NoScheduleError:
        return None
    return _actions_of_path(path)


def _actions_of_path(path: np.ndarray) -> np.ndarray:
    from scheduler.rl.rewards import MOVES

    delta = np.diff(np.asarray(path, dtype=np.int64), axis=0)
    code = {tuple(int(x) for x in m): a for a, m in enumerate(MOVES)}
    return np.array([code[(int(di), int(dj))] for di, dj in delta], dtype=np.int64)


def source_windows(record: ScenarioRecord, rng: np.random.Generator,
                   crops: int = CROPS_PER_SCENARIO) -> list[tuple[np.ndarray, dict]]:
    """Matrices of at most 40 x 40 cut from a two-robot scenario, each with its options.

    The whole matrix downscaled by block-OR (used when its optimum exists) and ``crops`` boxes
    of at most 30-40 steps per axis spanned by two states of the scenario's optimal path.
    """
    matrix = record.matrices[0]
    n1, n2 = matrix.shape
    out = []
    factor = max(1, math.ceil(max(n1, n2) / SOURCE_N_MAX))
    small = downscale_or(matrix, factor) if factor > 1 else matrix
    if small.shape[0] >= 2 and small.shape[1] >= 2:
        out.append((small, {"window": [0, 0, n1, n2], "scale": factor}))
    path = record.expert_path.astype(np.int64)
    for _ in range(crops):
        lo, hi = CROP_RANGE
        h_max, w_max = (int(x) for x in rng.integers(lo, hi + 1, size=2))
        start = int(rng.integers(len(path)))
        p = path[start]
        # the box from p to a later state q of the optimal path holds that path's segment, so
        # the crop always has a collision-free schedule; take the farthest q that fits
        span = path[start:] - p
        fits = np.flatnonzero((span[:, 0] < h_max) & (span[:, 1] < w_max))
        q = path[start + int(fits[-1])]
        h, w = int(q[0] - p[0] + 1), int(q[1] - p[1] + 1)
        if h < 2 or w < 2:
            continue
        crop = matrix[p[0]:p[0] + h, p[1]:p[1] + w]
        out.append((crop, {"window": [int(p[0]), int(p[1]), h, w], "scale": 1}))
    return out


def play_episode(env, matrix: np.ndarray, actions: np.ndarray, options: dict, episode_id: int):
    """Step ``env`` through ``actions`` on ``matrix``; an ``EpisodeBuffer`` (or None)."""
    from minari.data_collector.episode_buffer import EpisodeBuffer

    if hasattr(env, "observe_states"):
        return _play_batched(env, matrix, actions, options, episode_id)
    obs, info = env.reset(seed=episode_id, options={"matrix": matrix})
    observations = [obs]
    rewards, terms, truncs, positions = [], [], [], [info["position"]]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(int(a))
        observations.append(obs)
        rewards.append(reward)
        terms.append(terminated)
        truncs.append(truncated)
        positions.append(info["position"])
        if terminated or truncated:
            break
    if info["outcome"] != "goal" or len(rewards) != len(actions):
        raise DatasetFileError(  # the expert must reach the goal: anything else is a bug
            f"expert episode {episode_id} ({options}): ended with {info['outcome']!r} after "
            f"{len(rewards)} of {len(actions)} steps"
        )
    if isinstance(obs, dict):
        stacked = {k: np.stack([o[k] for o in observations]) for k in obs}
    else:
        stacked = np.stack(observations)
    return EpisodeBuffer(
        id=episode_id,
        seed=episode_id,
        options={k: v for k, v in options.items()},
        observations=stacked,
        actions=np.asarray(actions, dtype=np.int64),
        rewards=list(map(float, rewards)),
        terminations=terms,
        truncations=truncs,
        infos={"position": np.asarray(positions, dtype=np.int64)},
    )


def _play_batched(env, matrix: np.ndarray, actions: np.ndarray, options: dict,
                  episode_id: int):
    """What :func:`play_episode` gives for the egocentric environment, with the observations of the
    whole path made in one batched view instead of one per step (the same arrays: the
    environment's own step rule, rewards and observation function)."""
    from minari.data_collector.episode_buffer import EpisodeBuffer

    from scheduler.rl.local_env import OUTCOME_GOAL, local_step

    env.reset(seed=episode_id, options={"matrix": matrix})
    pos = np.zeros(2, dtype=np.int64)
    positions, rewards, outcome = [pos], [], 0
    for a in actions:
        pos, reward, outcome = local_step(matrix, pos, int(a), env.reward_table)
        positions.append(pos)
        rewards.append(float(reward))
        if outcome:
            break
    if outcome != OUTCOME_GOAL or len(rewards) != len(actions):
        raise DatasetFileError(  # the expert must reach the goal: anything else is a bug
            f"expert episode {episode_id} ({options}): ended with outcome {outcome} after "
            f"{len(rewards)} of {len(actions)} steps"
        )
    path = np.asarray(positions, dtype=np.int64)
    terms = [False] * (len(rewards) - 1) + [True]
    return EpisodeBuffer(
        id=episode_id,
        seed=episode_id,
        options={k: v for k, v in options.items()},
        observations=env.observe_states(path),
        actions=np.asarray(actions, dtype=np.int64),
        rewards=rewards,
        terminations=terms,
        truncations=[False] * len(rewards),
        infos={"position": path},
    )


def _episodes(kind: str, records: Sequence[ScenarioRecord], seed: int):
    from scheduler.rl import CollisionControlEnv, EgocentricCollisionEnv

    env = CollisionControlEnv(n_max=SOURCE_N_MAX) if kind == "source40" \
        else EgocentricCollisionEnv()
    buffers = []
    for record in records:
        if record.n_robots != 2:
            continue
        base = {"scenario_id": record.scenario_id, "index": record.index}
        if kind == "source40":
            rng = np.random.default_rng(np.random.SeedSequence([int(seed), record.index, 40]))
            windows = source_windows(record, rng)
        else:
            n1, n2 = record.matrices[0].shape
            windows = [(record.matrices[0], {"window": [0, 0, n1, n2], "scale": 1})]
        for matrix, extra in windows:
            actions = optimal_actions(matrix)
            if actions is None:
                continue
            buffers.append(play_episode(env, matrix, actions, {**base, **extra}, len(buffers)))
    return env, buffers


def write_minari(records: Sequence[ScenarioRecord], root: str | os.PathLike,
                 kinds: Sequence[str] = MINARI_KINDS, seed: int = 0) -> dict:
    """Write the Minari datasets of ``kinds`` under ``root`` (replacing older ones).

    Returns the manifest entry: ``{"path": "minari", "datasets": {id: {kind, episodes, steps}}}``.
    """
    import minari

    root, info = _datasets_root(root)
    if not kinds:
        return info
    root.mkdir(parents=True, exist_ok=True)
    for kind in kinds:
        dataset_id = MINARI_DATASET_IDS[kind]
        target = root / dataset_id
        env, buffers = _episodes(kind, records, seed)
        if not buffers:
            if target.exists():
                shutil.rmtree(target)
            info["datasets"][dataset_id] = {"kind": kind, "episodes": 0, "steps": 0}
            continue
        from scheduler.rl import ENV_ID, LOCAL_ENV_ID

        env_id = ENV_ID if kind == "source40" else LOCAL_ENV_ID
        episodes, steps = _build_into(minari, root, target, dataset_id, buffers, env, env_id,
                                      kind)
        info["datasets"][dataset_id] = {
            "kind": kind,
            "env_id": env_id,
            "episodes": episodes,
            "steps": steps,
        }
    return info




def _datasets_root(root) -> tuple[Path, dict]:
    """``root`` as a Path, and its empty manifest entry (filled per dataset kind)."""
    root = Path(root)
    return root, {"path": root.name, "datasets_path_env": "MINARI_DATASETS_PATH",
                  "datasets": {}}

def _build_into(minari, root: Path, target: Path, dataset_id: str, buffers, env, env_id: str,
                kind: str) -> tuple[int, int]:
    """Build one Minari dataset in a staging folder under ``root``, then rename it onto
    ``target``: a reader never sees a half-written dataset, and an interruption leaves the
    old one intact. Returns (episodes, steps)."""
    staging = Path(tempfile.mkdtemp(prefix=".minari-staging-", dir=root))
    try:
        with minari_datasets_path(staging), warnings.catch_warnings():
            # minari warns about unset optional metadata (permalink, author email, ...)
            warnings.simplefilter("ignore")
            dataset = _create(minari, dataset_id, buffers, env, env_id, kind)
            episodes, steps = int(dataset.total_episodes), int(dataset.total_steps)
        replace_dir(staging / dataset_id, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return episodes, steps

def replace_dir(built: Path, target: Path) -> None:
    """Move the finished folder ``built`` to ``target`` (renames only; an older ``target`` is
    moved aside first and deleted after)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    old = None
    if target.exists():
        old = target.with_name(f".{target.name}.old-{os.getpid()}")
        if old.exists():
            shutil.rmtree(old)
        os.replace(target, old)
    os.replace(built, target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _create(minari, dataset_id: str, buffers: list, env, env_id: str, kind: str):
    import gymnasium as gym

    return minari.create_dataset_from_buffers(
        dataset_id=dataset_id,
        buffer=buffers,
        env=gym.spec(env_id),
        observation_space=env.observation_space,
        action_space=env.action_space,
        algorithm_name="exact optimum: scheduler.solve(algo='dp')",
        author="fibresim sim export",
        description=__doc__.split("\n\n")[0] + f" Kind {kind!r}.",
        jpeg_encoding=False,
    )


def load_minari(root: str | os.PathLike, kind: str = "source40"):
    """``minari.load_dataset`` of one kind from an export's ``minari`` folder."""
    import minari

    with minari_datasets_path(root):
        try:
            return minari.load_dataset(MINARI_DATASET_IDS[kind])
        except (FileNotFoundError, ValueError) as exc:
            raise DatasetFileError(
                f"{root}: no Minari dataset {MINARI_DATASET_IDS[kind]} ({exc})"
            ) from None


def _buffer_arrays(buf, n: int) -> dict[str, np.ndarray]:
    import json

    out = {f"e{n}__actions": np.asarray(buf.actions, dtype=np.int64),
           f"e{n}__rewards": np.asarray(buf.rewards, dtype=np.float64),
           f"e{n}__terminations": np.asarray(buf.terminations, dtype=np.bool_),
           f"e{n}__truncations": np.asarray(buf.truncations, dtype=np.bool_),
           f"e{n}__position": np.asarray(buf.infos["position"], dtype=np.int64),
           f"e{n}__options": np.frombuffer(json.dumps(buf.options, sort_keys=True).encode(),
                                           dtype=np.uint8)}
    if isinstance(buf.observations, dict):
        for k, v in buf.observations.items():
            out[f"e{n}__obs__{k}"] = np.asarray(v)
    else:
        out[f"e{n}__obs"] = np.asarray(buf.observations)
    return out


def shard_episodes_path(folder: str | os.PathLike, shard: int, kind: str) -> Path:
    return Path(folder) / f"shard-{int(shard):05d}-{kind}.npz"


def scenario_episodes_path(folder: str | os.PathLike, scenario_id: str, kind: str) -> Path:
    """Where :func:`write_scenario_episodes` keeps one scenario's episodes of ``kind``."""
    return Path(folder) / f"{scenario_id}.episodes-{kind}.npz"


def _scenario_episode_arrays(record: ScenarioRecord, kind: str, seed: int) -> dict:
    """One scenario's expert episodes of ``kind`` as plain arrays: ``count`` and the
    ``e<n>__*`` arrays of :func:`_buffer_arrays` (episode ids are given when a shard's are
    gathered, so these arrays do not depend on where the scenario lies in its shard)."""
    _, buffers = _episodes(kind, [record], seed)
    arrays = {"count": np.array([len(buffers)], dtype=np.int64)}
    for n, buf in enumerate(buffers):
        arrays.update(_buffer_arrays(buf, n))
    return arrays


def _episodes_key(record: ScenarioRecord, kind: str, seed: int) -> np.ndarray:
    import json

    return np.frombuffer(json.dumps({"scenario_id": record.scenario_id, "index": record.index,
                                     "kind": kind, "seed": int(seed)},
                                    sort_keys=True).encode(), dtype=np.uint8)


def write_scenario_episodes(record: ScenarioRecord, folder: str | os.PathLike,
                            kinds: Sequence[str] = MINARI_KINDS, seed: int = 0) -> None:
    """One scenario's expert episodes, one ``.npz`` per kind in ``folder`` (the scenario task
    writes them beside its record, so the episodes of a shard are computed in parallel over
    all workers; :func:`write_shard_episodes` then only concatenates them)."""
    from robots.files import atomic_save_npz

    for kind in kinds:
        arrays = {"key": _episodes_key(record, kind, seed),
                  **_scenario_episode_arrays(record, kind, seed)}
        atomic_save_npz(scenario_episodes_path(folder, record.scenario_id, kind), arrays)


def _cached_episode_arrays(record: ScenarioRecord, folder: Path | None, kind: str,
                           seed: int) -> dict:
    """The arrays of :func:`_scenario_episode_arrays`, read from ``folder`` when a file of
    :func:`write_scenario_episodes` for this scenario, kind and seed is there and readable,
    else computed here."""
    from robots.errors import InputFileError
    from robots.files import load_npz

    if folder is not None:
        path = scenario_episodes_path(folder, record.scenario_id, kind)
        if path.is_file():
            try:
                arrays = load_npz(path, required=("key", "count"))
                if np.array_equal(arrays.pop("key"), _episodes_key(record, kind, seed)):
                    return arrays
            except InputFileError:
                pass  # damaged: computed again (the same arrays)
    return _scenario_episode_arrays(record, kind, seed)


def write_shard_episodes(records: Sequence[ScenarioRecord], folder: str | os.PathLike,
                         shard: int, kinds: Sequence[str] = MINARI_KINDS, seed: int = 0,
                         scenario_folder: str | os.PathLike | None = None) -> dict:
    """The expert episodes of one shard's scenario records, one ``.npz`` per kind (runs in a
    worker: the dp solves and environment steps are the costly part of the Minari datasets).

    ``scenario_folder``: where the scenario tasks left each scenario's episodes
    (:func:`write_scenario_episodes`); they are concatenated in record order, and only missing
    or damaged ones are computed here (the same file either way).
    Returns ``{kind: {"file", "episodes"}}``; :func:`gather_minari` assembles the datasets.
    """
    from robots.files import atomic_save_npz

    cache = None if scenario_folder is None else Path(scenario_folder)
    info = {}
    for kind in kinds:
        total = 0
        episodes: dict[str, np.ndarray] = {}
        for record in records:
            arrays = _cached_episode_arrays(record, cache, kind, seed)
            count = int(arrays.pop("count")[0])
            for n in range(count):
                p = f"e{n}__"
                for name, value in arrays.items():
                    if name.startswith(p):
                        episodes[f"e{total + n}__{name[len(p):]}"] = value
            total += count
        arrays = {"count": np.array([total], dtype=np.int64), **episodes}
        path = shard_episodes_path(folder, shard, kind)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_save_npz(path, arrays)
        info[kind] = {"file": path.name, "episodes": total}
    return info


def _load_shard_buffers(path: Path, first_id: int) -> list:
    import json

    from minari.data_collector.episode_buffer import EpisodeBuffer

    from robots.files import load_npz

    arrays = load_npz(path, required=("count",))
    out = []
    for n in range(int(arrays["count"][0])):
        p = f"e{n}__"
        obs_keys = sorted(k[len(p) + 5:] for k in arrays if k.startswith(p + "obs__"))
        obs = {k: arrays[p + "obs__" + k] for k in obs_keys} if obs_keys else arrays[p + "obs"]
        ep = first_id + n
        out.append(EpisodeBuffer(
            id=ep, seed=ep, options=json.loads(bytes(arrays[p + "options"]).decode()),
            observations=obs, actions=arrays[p + "actions"],
            rewards=[float(r) for r in arrays[p + "rewards"]],
            terminations=[bool(t) for t in arrays[p + "terminations"]],
            truncations=[bool(t) for t in arrays[p + "truncations"]],
            infos={"position": arrays[p + "position"]}))
    return out


class MinariGatherer:
    """The Minari datasets of ``kinds`` under ``root``, built from the shards' episode files
    while the export runs: :meth:`append` takes shard 0, 1, ... in order (episode ids
    renumbered from 0) into datasets in a staging folder under ``root``, :meth:`finish` renames
    them into place (a reader never sees a half-written dataset) and returns the manifest
    entry; :meth:`abort` drops the staging folder. The same datasets as
    :func:`write_minari` on all records."""

    def __init__(self, root: str | os.PathLike, folder: str | os.PathLike,
                 kinds: Sequence[str] = MINARI_KINDS) -> None:
        self.root, self.info = _datasets_root(root)
        self.folder = Path(folder)
        self.kinds = tuple(kinds)
        self.shards = 0
        self._episodes = dict.fromkeys(self.kinds, 0)
        self._datasets: dict[str, object] = {}
        self._staging: Path | None = None

    def append(self, shard: int) -> None:
        """Add the episodes of ``shard`` (the next one in order) to the datasets."""
        if shard != self.shards:
            raise DatasetFileError(f"Minari gather: shard {shard} given, {self.shards} expected")
        self.shards += 1
        self.append_files({kind: shard_episodes_path(self.folder, shard, kind)
                           for kind in self.kinds})

    def append_files(self, paths: dict) -> None:
        """Add the episodes of one episode file per kind (``{kind: path}``: a shard's, or one
        scenario's of :func:`write_scenario_episodes`), after those added before. Every file
        is read before anything is added, so an unreadable one
        (``robots.errors.InputFileError``) leaves the datasets as they were."""
        if not self.kinds:
            return
        import minari

        from scheduler.rl import ENV_ID, LOCAL_ENV_ID, CollisionControlEnv, EgocentricCollisionEnv

        loaded = {kind: _load_shard_buffers(Path(paths[kind]), self._episodes[kind])
                  for kind in self.kinds}
        if self._staging is None:
            self.root.mkdir(parents=True, exist_ok=True)
            self._staging = Path(tempfile.mkdtemp(prefix=".minari-staging-", dir=self.root))
        for kind in self.kinds:
            buffers = loaded[kind]
            if not buffers:
                continue
            self._episodes[kind] += len(buffers)
            dataset = self._datasets.get(kind)
            if dataset is not None:
                dataset.update_dataset_from_buffer(buffers)
                continue
            env = CollisionControlEnv(n_max=SOURCE_N_MAX) if kind == "source40" \
                else EgocentricCollisionEnv()
            env_id = ENV_ID if kind == "source40" else LOCAL_ENV_ID
            with minari_datasets_path(self._staging), warnings.catch_warnings():
                # minari warns about unset optional metadata (permalink, author email, ...)
                warnings.simplefilter("ignore")
                self._datasets[kind] = _create(minari, MINARI_DATASET_IDS[kind], buffers, env,
                                               env_id, kind)

    def finish(self) -> dict:
        """Rename the finished datasets into place; the manifest entry."""
        from scheduler.rl import ENV_ID, LOCAL_ENV_ID

        try:
            for kind in self.kinds:
                dataset_id = MINARI_DATASET_IDS[kind]
                target = self.root / dataset_id
                dataset = self._datasets.get(kind)
                if dataset is None:
                    if target.exists():
                        shutil.rmtree(target)
                    self.info["datasets"][dataset_id] = {"kind": kind, "episodes": 0,
                                                         "steps": 0}
                    continue
                episodes, steps = int(dataset.total_episodes), int(dataset.total_steps)
                replace_dir(self._staging / dataset_id, target)
                self.info["datasets"][dataset_id] = {
                    "kind": kind, "env_id": ENV_ID if kind == "source40" else LOCAL_ENV_ID,
                    "episodes": episodes, "steps": steps}
        finally:
            self.abort()
        return self.info

    def abort(self) -> None:
        """Drop the staging folder (the datasets in place are untouched)."""
        self._datasets.clear()
        if self._staging is not None:
            shutil.rmtree(self._staging, ignore_errors=True)
            self._staging = None


def gather_minari(root: str | os.PathLike, folder: str | os.PathLike, shards: Sequence[int],
                  kinds: Sequence[str] = MINARI_KINDS) -> dict:
    """The Minari datasets of ``kinds`` under ``root`` from the episode files of shards
    ``0 .. len(shards) - 1`` (all at once; :class:`MinariGatherer` does it as shards arrive).
    Returns the manifest entry."""
    gatherer = MinariGatherer(root, folder, kinds)
    try:
        for s in sorted(shards):
            gatherer.append(s)
    except BaseException:
        gatherer.abort()
        raise
    return gatherer.finish()
