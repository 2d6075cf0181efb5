"""Seeded scenario distributions: which cell and job variations an export draws.

A :class:`ScenarioDistribution` says what may vary (part, ply angles, course assignment and
order, layup speed, clearance, unit placement along the rail, arm model); :func:`draw_scenario`
turns ``(distribution, seed, index)`` into one concrete :class:`Scenario`. Scenario ``i`` depends
only on the seed and ``i`` (its own ``SeedSequence``), so exporting more scenarios later extends
a dataset instead of reshuffling it. Continuous values are rounded (speeds to 1 mm/s, lengths to
1 mm) so the canonical JSON of a scenario, and therefore its hash, identifies it exactly:
two draws with the same hash are the same scenario and are exported once.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robots.clock import DT_S

from .errors import ExportConfigError

PARTS = ("wingcover", "fuselage", "coupon")
ARM_MODELS = ("ur10", "ur5")
# the job planner's names (jobs.config.ASSIGNMENTS / ORDERS)
COURSE_ASSIGNMENTS = ("zones", "balanced")
COURSE_ORDERS = ("outside_in", "inside_out", "shuffle")
STARTS = ("first_course", "home")
ENDS = ("park", "home", "stay")


@dataclass(frozen=True)
class ScenarioDistribution:
    """What an export may vary, and within which bounds (units in the names).

    Ranges are ``(low, high)`` inclusive; tuples of names are drawn uniformly. ``plies`` is the
    range of the number of plies, their angles drawn from ``ply_angles_deg``. ``rail_inset_m``
    moves each unit's home along its rail towards the part centre (negative: away). ``starts``
    / ``ends``: where the programs start (at the first course, or at home) and end.
    ``courses_per_robot`` caps the courses each robot lays (None: the whole ply), which bounds
    the step counts; they are taken every ``course_stride`` courses from the zone boundary.
    ``step_stride`` k > 1 keeps every k-th program step (and the last): the matrices are then
    the exact sub-matrices of the 4 ms ones on a ``4k`` ms grid, for small, coarse datasets.
    ``clearances_per_layout`` k > 1: scenarios ``k L .. k L + k - 1`` share the cell and job
    of draw ``L`` (everything but the clearance, which each draws on its own), so their
    programs are planned once and reused (:func:`layout_id`); k = 1 (default): every field
    drawn per scenario.
    """

    robots: int = 2
    parts: tuple[str, ...] = PARTS
    arm_models: tuple[str, ...] = ARM_MODELS
    ply_angles_deg: tuple[float, ...] = (0.0, 45.0, -45.0, 90.0)
    plies: tuple[int, int] = (1, 1)
    course_assignments: tuple[str, ...] = COURSE_ASSIGNMENTS
    course_orders: tuple[str, ...] = COURSE_ORDERS
    course_strides: tuple[int, ...] = (3, 5)
    layup_speed_m_s: tuple[float, float] = (0.1, 0.3)
    clearance_m: tuple[float, float] = (0.005, 0.03)
    rail_inset_m: tuple[float, float] = (-0.25, 0.25)
    starts: tuple[str, ...] = ("first_course", "home")
    ends: tuple[str, ...] = ("park",)
    courses_per_robot: int | None = 2
    step_stride: int = 1
    clearances_per_layout: int = 1

    def __post_init__(self) -> None:
        where = "scenario distribution"
        if not 2 <= self.robots <= 4:
            raise ExportConfigError(f"{where}: robots = {self.robots}; presets exist for 2-4")
        _check_choices(where, "parts", self.parts, None)
        bad_parts = [p for p in self.parts if p not in PARTS and not Path(p).is_file()]
        if bad_parts:
            raise ExportConfigError(f"{where}: parts {bad_parts} are neither one of "
                                    f"{list(PARTS)} nor a mesh file")
        _check_choices(where, "arm_models", self.arm_models, ARM_MODELS)
        _check_choices(where, "course_assignments", self.course_assignments,
                       COURSE_ASSIGNMENTS)
        _check_choices(where, "course_orders", self.course_orders, COURSE_ORDERS)
        _check_choices(where, "starts", self.starts, STARTS)
        _check_choices(where, "ends", self.ends, ENDS)
        if not self.ply_angles_deg:
            raise ExportConfigError(f"{where}: ply_angles_deg is empty")
        for name, lo_min in (("plies", 1), ("layup_speed_m_s", 1e-3), ("clearance_m", 0.0),
                             ("rail_inset_m", None)):
            lo, hi = getattr(self, name)
            if lo > hi or (lo_min is not None and lo < lo_min):
                raise ExportConfigError(
                    f"{where}: {name} = ({lo}, {hi}) must be an ordered range"
                    + (f" with low >= {lo_min}" if lo_min is not None else "")
                )
        if not self.course_strides or min(self.course_strides) < 1:
            raise ExportConfigError(f"{where}: course_strides {self.course_strides} must be "
                                    "positive integers")
        if self.step_stride < 1:
            raise ExportConfigError(f"{where}: step_stride = {self.step_stride} must be >= 1")
        if self.clearances_per_layout < 1:
            raise ExportConfigError(f"{where}: clearances_per_layout = "
                                    f"{self.clearances_per_layout} must be >= 1")
        if self.courses_per_robot is not None and self.courses_per_robot < 1:
            raise ExportConfigError(f"{where}: courses_per_robot = {self.courses_per_robot} "
                                    "must be >= 1 (or unset for whole plies)")

    def to_json(self) -> dict:
        """Plain JSON form (saved in the dataset manifest; ``clearances_per_layout`` only when
        it is not 1, so older manifests and export folders keep their settings)."""
        d = json.loads(json.dumps(dataclasses.asdict(self)))
        if d["clearances_per_layout"] == 1:
            d.pop("clearances_per_layout")
        return d


def _check_choices(where: str, name: str, values: tuple, allowed: tuple | None) -> None:
    if not values:
        raise ExportConfigError(f"{where}: {name} is empty")
    if allowed is not None:
        bad = [v for v in values if v not in allowed]
        if bad:
            raise ExportConfigError(f"{where}: {name} {bad} not in {list(allowed)}")


def load_distribution(path: str | Path, overrides: dict | None = None) -> ScenarioDistribution:
    """A distribution from a TOML file (keys = field names, optionally under a
    ``[distribution]`` table), then ``overrides`` applied."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ExportConfigError(f"{path}: unreadable distribution file ({exc})") from None
    data = data.get("distribution", data)
    fields = {f.name: f for f in dataclasses.fields(ScenarioDistribution)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ExportConfigError(f"{path}: unknown key(s) {unknown}; known: {sorted(fields)}")
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    kwargs.update(overrides or {})
    try:
        return ScenarioDistribution(**kwargs)
    except TypeError as exc:
        raise ExportConfigError(f"{path}: {exc}") from None


@dataclass(frozen=True)
class Scenario:
    """One concrete cell + job variation (per-unit tuples have one entry per robot)."""

    robots: int
    part: str
    arm_models: tuple[str, ...]
    ply_angles_deg: tuple[float, ...]
    course_assignment: str
    course_order: str
    course_stride: int
    shuffle_seed: int
    layup_speed_m_s: float
    clearance_m: float
    rail_insets_m: tuple[float, ...]
    start: str
    end: str
    courses_per_robot: int | None
    step_stride: int

    @property
    def dt_s(self) -> float:
        """Time between two steps of the exported matrices [s]."""
        return DT_S * self.step_stride

    def to_json(self) -> dict:
        """Canonical JSON form (the hash input and the ``config_json`` column)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @property
    def scenario_id(self) -> str:
        """sha256 hex of the canonical JSON: equal for identical scenarios."""
        return scenario_hash(self)


def layout_id(scenario: Scenario) -> str:
    """sha256 hex of the scenario without its clearance: equal for scenarios whose cell and
    programs are the same (only the collision check's clearance differs)."""
    d = scenario.to_json()
    d.pop("clearance_m")
    text = json.dumps(d, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def scenario_hash(scenario: Scenario) -> str:
    """sha256 hex of the scenario's canonical JSON (sorted keys, no spaces)."""
    text = json.dumps(scenario.to_json(), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _uniform(rng: np.random.Generator, lo_hi: tuple[float, float], step: float) -> float:
    lo, hi = lo_hi
    # draw on the grid of `step` so the value is exact in JSON and draws can repeat
    n = int(round((hi - lo) / step))
    return round(lo + step * int(rng.integers(0, n + 1)), 6)


def draw_scenario(distribution: ScenarioDistribution, seed: int, index: int) -> Scenario:
    """Scenario ``index`` of the distribution under ``seed`` (independent of other indices;
    with ``clearances_per_layout`` k > 1, the layout of draw ``index // k`` with a clearance
    of its own)."""
    k = distribution.clearances_per_layout
    if k == 1:
        return _draw(distribution, seed, index)
    layout = _draw(distribution, seed, index // k)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index), 1]))
    return dataclasses.replace(layout, clearance_m=_uniform(rng, distribution.clearance_m,
                                                            0.001))


def _draw(distribution: ScenarioDistribution, seed: int, index: int) -> Scenario:
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index)]))
    d = distribution
    k = d.robots
    part = str(d.parts[int(rng.integers(len(d.parts)))])
    arms = tuple(str(d.arm_models[int(rng.integers(len(d.arm_models)))]) for _ in range(k))
    n_plies = int(rng.integers(d.plies[0], d.plies[1] + 1))
    angles = tuple(float(d.ply_angles_deg[int(rng.integers(len(d.ply_angles_deg)))])
                   for _ in range(n_plies))
    assignment = str(d.course_assignments[int(rng.integers(len(d.course_assignments)))])
    order = str(d.course_orders[int(rng.integers(len(d.course_orders)))])
    stride = int(d.course_strides[int(rng.integers(len(d.course_strides)))])
    # the shuffle seed only matters for shuffled orders; 0 otherwise so equal jobs hash equal
    shuffle_seed = int(rng.integers(1, 2**31)) if order == "shuffle" else 0
    speed = _uniform(rng, d.layup_speed_m_s, 0.001)
    clearance = _uniform(rng, d.clearance_m, 0.001)
    insets = tuple(_uniform(rng, d.rail_inset_m, 0.001) for _ in range(k))
    start = str(d.starts[int(rng.integers(len(d.starts)))])
    end = str(d.ends[int(rng.integers(len(d.ends)))])
    return Scenario(
        robots=k, part=part, arm_models=arms, ply_angles_deg=angles,
        course_assignment=assignment, course_order=order, course_stride=stride,
        shuffle_seed=shuffle_seed,
        layup_speed_m_s=speed, clearance_m=clearance, rail_insets_m=insets, start=start,
        end=end,
        courses_per_robot=d.courses_per_robot, step_stride=d.step_stride,
    )


def iter_distinct(distribution: ScenarioDistribution, seed: int, max_draws: int,
                  counter: dict | None = None) -> Iterator[tuple[int, Scenario]]:
    """Distinct draws ``(index, scenario)`` in index order among the first ``max_draws``;
    ``counter["duplicates"]`` (when given) counts the repeats skipped."""
    seen: set[str] = set()
    for index in range(max_draws):
        scenario = draw_scenario(distribution, seed, index)
        sid = scenario.scenario_id
        if sid in seen:
            if counter is not None:
                counter["duplicates"] = counter.get("duplicates", 0) + 1
            continue
        seen.add(sid)
        yield index, scenario


def default_max_draws(count: int) -> int:
    """How many draws an export of ``count`` scenarios may make (duplicates, rejections)."""
    return 20 * count + 100


def unique_scenarios(distribution: ScenarioDistribution, seed: int, count: int,
                     max_draws: int | None = None) -> list[tuple[int, Scenario]]:
    """The first ``count`` distinct scenarios ``(index, scenario)``; duplicates are skipped.

    Raises :class:`ExportConfigError` when ``max_draws`` (default ``20 * count + 100``) draws do
    not give ``count`` distinct scenarios (the distribution is too narrow).
    """
    if count < 0:
        raise ExportConfigError(f"--count {count}: must be >= 0")
    limit = max_draws if max_draws is not None else default_max_draws(count)
    out = list(itertools.islice(iter_distinct(distribution, seed, limit), count))
    if len(out) < count:
        raise ExportConfigError(
            f"scenario distribution: only {len(out)} distinct scenarios in {limit} draws "
            f"(asked for {count}); widen the distribution (more parts, ranges, angles)"
        )
    return out
