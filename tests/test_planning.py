"""Job-level planning: composed matrices, the evaluator and the optimiser (``sim.planning``)."""

from __future__ import annotations

import hashlib
import itertools
import json
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st

import scheduler
from jobs.phases import APPROACH, LAYUP, RETRACT, TRANSIT
from jobs.pieces import Piece
from sim.planning.blockwise import BlockwiseEvaluator
from sim.planning.evaluate import (
    Plan,
    check_plan,
    compose,
    evaluate,
    piece_keys,
)
from sim.planning.optimise import (
    all_plans,
    anneal,
    branch_and_bound,
    default_plan,
    lower_bound,
    plan_work_bound,
)
from tests._scheduler_brute import bfs_makespan


class ArrayStore:
    """A store of synthetic pieces and blocks (arrays only, no geometry): courses on a line,
    pieces of a few dozen steps, blocks with collision blobs where two pieces are near."""

    def __init__(self, n_courses: int, seed: int = 0, overlap: int = 2, plies: int = 1):
        rng = np.random.default_rng(seed)
        self.seed = seed
        self.x = {j: 0.1 * (j - n_courses / 2 + 0.5) for j in range(n_courses)}
        self.length = {j: int(rng.integers(20, 40)) for j in range(n_courses)}
        half = n_courses // 2
        self.reach = {(0, j): j < half + overlap // 2 for j in range(n_courses)}
        self.reach.update({(1, j): j >= half - (overlap - overlap // 2)
                           for j in range(n_courses)})
        self.courses = {j: SimpleNamespace(ply_index=j % plies, index=j)
                        for j in range(n_courses)}
        unit = SimpleNamespace(vel_limit=np.full(7, 1e3), acc_limit=np.full(7, 1e5))
        self.units = [SimpleNamespace(name="robot0", **vars(unit)),
                      SimpleNamespace(name="robot1", **vars(unit))]
        self.cfg = SimpleNamespace(plies=tuple(range(plies)))
        xs = np.array([self.x[j] for j in range(n_courses)])
        self.tasks = SimpleNamespace(courses=[(j, self.courses[j]) for j in range(n_courses)],
                                     x_m=xs, zone=(np.arange(n_courses) >= half).astype(int),
                                     bounds_m=np.array([xs[0] - 0.05, 0.0, xs[-1] + 0.05]))
        self._pieces = [{}, {}]
        self._blocks = {}

    with_start = True

    def junction_ok(self, k, a, b):
        return True  # synthetic pieces: no joint limits

    def reachable(self, k, j):
        return self.reach[(k, j)]

    def job_piece(self, k, j, reverse=False, turn=0):
        return (self.piece(k, f"j{j}") if self.reach[(k, j)] and not (reverse or turn)
                else None)

    def job_keys(self, k, order, from_home=False):
        return [f"j{j}" for j in order]

    def _where(self, k, key):
        """Where on the line a piece works: (x start, x end)."""
        if key[0] == "j":
            x = self.x[int(key[1:])]
            return x, x
        if key[0] == "t":
            a, b = (int(v) for v in key[1:].split("-"))
            return self.x[a], self.x[b]
        if key[0] == "s":
            return (-1.0 if k == 0 else 1.0), self.x[int(key[1:])]
        x = self.x[int(key[1:])]
        return x, x + (-0.3 if k == 0 else 0.3)

    def piece(self, k, key):
        if key not in self._pieces[k]:
            x0, x1 = self._where(k, key)
            if key[0] == "j":
                n = self.length[int(key[1:])]
                phase = np.full(n, LAYUP, np.int8)
                phase[:4], phase[-4:] = APPROACH, RETRACT
                kind, job = "job", int(key[1:])
            else:
                n = 4 + int(round(40 * abs(x1 - x0)))
                phase = np.full(n, TRANSIT, np.int8)
                kind = {"t": "transit", "s": "start", "p": "park"}[key[0]]
                job = -1 if key[0] == "p" else int(key[1:].split("-")[-1])
            q = np.zeros((n, 7))
            q[:, 0] = np.linspace(x0, x1, n)
            self._pieces[k][key] = Piece(f"robot{k}", kind, job, q,
                                         np.broadcast_to(np.eye(4), (n, 4, 4)).copy(), phase)
        return self._pieces[k][key]

    def ensure(self, pairs):
        for a, b in pairs:
            self.unpacked(a, b)

    def unpacked(self, a, b):
        if (a, b) not in self._blocks:
            pa, pb = self.piece(0, a), self.piece(1, b)
            xa, xb = pa.q[:, 0], pb.q[:, 0]
            # the two units collide where unit 0 is within 0.15 of unit 1 or to its right
            near = xa[:, None] > xb[None, :] - 0.15
            digest = hashlib.sha256(f"{self.seed}:{a}:{b}".encode()).digest()
            noise = np.random.default_rng(int.from_bytes(digest[:8], "little"))
            m = near & (noise.random(near.shape) < 0.9)
            m[0, :] = m[-1, :] = m[:, 0] = m[:, -1] = False
            self._blocks[(a, b)] = m if m.any() else None
        return self._blocks[(a, b)]

    def block(self, a, b):
        m = self.unpacked(a, b)
        return None if m is None else np.packbits(m, axis=1)

    def status(self, a, b):
        return 0 if self.unpacked(a, b) is None else 1


class RandomBlockStore:
    """Pieces of random lengths with random layup runs (no waiting there) and random blocks:
    free, or random collision cells at a random density (the block-wise dp's adversary).
    ``lazy``: a colliding block stays unknown (``status`` -2) until ``ensure`` asks for it,
    as a geometry store's blocks do; ``computed`` lists the blocks asked for."""

    def __init__(self, seed: int, p_free: float, p_layup: float, density: float,
                 lazy: bool = False):
        self.rng = np.random.default_rng(seed)
        self.p_free, self.p_layup, self.density = p_free, p_layup, density
        self.lazy = lazy
        self.computed: set = set()
        self.courses = {j: SimpleNamespace(ply_index=0, index=j) for j in range(20)}
        self.cfg = SimpleNamespace(plies=(0,))
        self._pieces = [{}, {}]
        self._blocks = {}

    with_start = True

    def job_keys(self, k, order, from_home=False):
        return [f"j{j}" for j in order]

    def junction_ok(self, k, a, b):
        return True  # synthetic pieces: no joint limits

    def status(self, a, b):
        if self.unpacked(a, b) is None:
            return 0
        return -2 if self.lazy and (a, b) not in self.computed else 1

    def piece(self, k, key):
        if key not in self._pieces[k]:
            n = int(self.rng.integers(2, 14))
            phase = np.full(n, TRANSIT, np.int8)
            if self.rng.random() < self.p_layup:
                a = int(self.rng.integers(0, n))
                phase[a:int(self.rng.integers(a, n + 1))] = LAYUP
            self._pieces[k][key] = SimpleNamespace(n_steps=n, phase=phase, clean=True)
        return self._pieces[k][key]

    def ensure(self, pairs):
        for a, b in pairs:
            self.unpacked(a, b)
            self.computed.add((a, b))

    def unpacked(self, a, b):
        if (a, b) not in self._blocks:
            shape = (self.piece(0, a).n_steps, self.piece(1, b).n_steps)
            m = None
            if self.rng.random() >= self.p_free:
                m = self.rng.random(shape) < self.density
            self._blocks[(a, b)] = m if m is not None and m.any() else None
        return self._blocks[(a, b)]

    def block(self, a, b):
        m = self.unpacked(a, b)
        return None if m is None else np.packbits(m, axis=1)


def _dense_makespan(store, plan) -> int:
    """dp on the plan's composed matrix (-1: no schedule)."""
    c = compose(store, plan)
    s = scheduler.solve(c.matrix, algo="dp", can_wait=c.can_wait, allow_infeasible=True)
    return int(s.makespan_steps) if s.feasible else -1


def _independent_makespan(store, plan) -> int:
    """The plan's composed matrix solved by BFS (tests/_scheduler_brute), not by dp."""
    c = compose(store, plan)
    m = c.matrix
    return bfs_makespan(m.shape, lambda s: bool(m[s]), c.can_wait)


def test_piece_keys_chain_jobs_transits_and_park():
    """A unit's pieces are start (with ``start = home``), job, transit, job, ..., park in lay
    order, each job in the direction the store picks."""
    store = ArrayStore(6)
    assert piece_keys(store, 0, (3, 1, 2)) == ["s3", "j3", "t3-1", "j1", "t1-2", "j2", "p2"]
    store.with_start = False
    store.job_keys = lambda k, order, home: [f"j{j}r" if j == 1 else f"j{j}" for j in order]
    assert piece_keys(store, 0, (3, 1, 2)) == ["j3", "t3-1r", "j1r", "t1r-2", "j2", "p2"]
    assert piece_keys(store, 1, (1,), from_home=True) == ["s1r", "j1r", "p1r"]


def test_composed_steps_drop_shared_samples():
    """Consecutive pieces share one sample: the composed program has sum(n) - (S - 1) steps."""
    store = ArrayStore(6)
    plan = Plan(((0, 1, 2), (3, 4, 5)))
    c = compose(store, plan)
    for k in range(2):
        lengths = [store.piece(k, key).n_steps for key in piece_keys(store, k, plan.orders[k])]
        assert c.matrix.shape[k] == sum(lengths) - (len(lengths) - 1)


@pytest.mark.parametrize(("n_courses", "seed"), [(6, 0), (6, 1), (7, 2)])
def test_branch_and_bound_matches_exhaustive_enumeration(n_courses, seed):
    """The exact optimiser's makespan is the minimum over every plan, enumerated."""
    store = ArrayStore(n_courses, seed=seed, overlap=2)
    everything = list(all_plans(store))
    assert len(everything) > 20
    results = [evaluate(store, p) for p in everything]
    best = min(r.makespan_steps for r in results if r.feasible)
    result = branch_and_bound(store)
    assert result.makespan_steps == best
    assert result.exact_evaluations <= len(everything)
    assert _independent_makespan(store, result.plan) == best


def test_lower_bound_never_above_the_optimum():
    """The relaxation's bound is at most the exact optimum, and at least each plan's forced
    work."""
    for store_seed in range(3):
        store = ArrayStore(6, seed=store_seed)
        bound = lower_bound(store)
        result = branch_and_bound(store)
        assert 0 < bound.steps <= result.makespan_steps


def test_lower_bound_never_above_any_plans_work():
    """The relaxation (order relaxed to an assignment of successors) is never above the longer
    unit's work of any plan, with unit limits under which every synthetic transit (``4 + 40
    |dx|`` steps over ``dx``) is feasible yet a transit bound costs steps."""
    for store_seed in range(3):
        store = ArrayStore(6, seed=store_seed)
        for unit in store.units:  # 0.1 apart: bound 2 steps, synthetic transit 7 steps
            unit.vel_limit = np.full(7, 10.0)
            unit.acc_limit = np.full(7, 1e4)
        bound = lower_bound(store)
        works = [plan_work_bound(store, plan) for plan in all_plans(store)]
        assert bound.status == "OPTIMAL"
        assert 0 < bound.steps <= min(works)


def test_anneal_plan_valid_and_exact():
    """Annealing returns a valid plan (every course once, by a unit that reaches it) whose
    makespan equals an independent exact solve, never worse than the default plan, and the
    same plan again for the same seed and evaluation count."""
    store = ArrayStore(10, seed=3, overlap=4)
    start = default_plan(store)
    check_plan(store, start)
    result = anneal(store, start, budget_s=60.0, seed=0, max_jump=3, max_evaluations=300,
                    progress=False)
    again = anneal(store, start, budget_s=60.0, seed=0, max_jump=3, max_evaluations=300,
                   progress=False)
    assert again.plan == result.plan  # a run ended by its evaluation count is reproducible
    after = anneal(store, start, budget_s=60.0, seed=1, max_jump=3, max_evaluations=150,
                   solve_during_search=False, progress=False)
    check_plan(store, after.plan)
    assert after.makespan_steps == _independent_makespan(store, after.plan)
    assert after.makespan_steps <= evaluate(store, start).makespan_steps
    check_plan(store, result.plan)
    laid = sorted(j for o in result.plan.orders for j in o)
    assert laid == list(range(10))
    for k, order in enumerate(result.plan.orders):
        assert all(store.reachable(k, j) for j in order)
    assert result.makespan_steps == _independent_makespan(store, result.plan)
    assert result.makespan_steps <= evaluate(store, start).makespan_steps
    exact = scheduler.solve(compose(store, result.plan).matrix, algo="astar",
                            can_wait=compose(store, result.plan).can_wait)
    assert exact.makespan_steps == result.makespan_steps


@seed(13)
@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0, 1), st.floats(0, 1), st.floats(0, 0.4),
       st.integers(1, 5), st.integers(1, 5))
def test_blockwise_dp_equals_dense_dp(store_seed, p_free, p_layup, density, m0, m1):
    """The block-wise dp's makespan equals dp on the composed matrix (and both agree on
    infeasibility), over random pieces, wait masks and free / colliding blocks."""
    store = RandomBlockStore(store_seed, p_free, p_layup, density)
    plan = Plan((tuple(range(m0)), tuple(range(10, 10 + m1))))
    assert BlockwiseEvaluator(store).makespan(plan) == _dense_makespan(store, plan)


@seed(17)
@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0, 1), st.floats(0, 1), st.floats(0, 0.4),
       st.integers(1, 6), st.integers(1, 6))
def test_blockwise_dp_lazy_blocks_exact_and_bounded(store_seed, p_free, p_layup, density,
                                                    m0, m1):
    """With blocks computed only when a schedule within the bound can leave them, the
    makespan still equals the dense dp's; before any is computed, the optimistic and
    pessimistic passes bracket it."""
    store = RandomBlockStore(store_seed, p_free, p_layup, density, lazy=True)
    plan = Plan((tuple(range(m0)), tuple(range(10, 10 + m1))))
    evaluator = BlockwiseEvaluator(store)
    lower, upper = evaluator.bounds(plan)
    mk = evaluator.makespan(plan)
    dense = _dense_makespan(store, plan)
    assert mk == dense
    if dense >= 0:
        assert 0 <= lower <= dense and (upper < 0 or upper >= dense)
    else:
        assert upper < 0
    assert evaluator.bounds(plan) == (dense, dense)  # everything it needs is known now
    value, exact = evaluator.upper(plan)
    assert value == dense or (not exact and (value < 0 or value >= dense))


def test_blockwise_dp_equals_dense_dp_on_every_plan():
    """On every plan of two small instances the block-wise and the dense dp agree, and one
    evaluator reused over many plans gives the same as a fresh one."""
    for store_seed in (0, 1):
        store = ArrayStore(6, seed=store_seed, overlap=2)
        reused = BlockwiseEvaluator(store)
        plans = list(all_plans(store))
        for plan in plans[::3]:
            mk = reused.makespan(plan)
            assert mk == _dense_makespan(store, plan)
            assert mk == BlockwiseEvaluator(store).makespan(plan)


def test_ply_barriers_kept_by_composed_and_blockwise_dp():
    """With two plies, every plan's block-wise makespan equals dp on its composed matrix
    with the ply barriers of jobs.ply_barriers; the schedule keeps them, and they bind."""
    import jobs
    from sim.planning.evaluate import plan_barriers

    store = ArrayStore(6, seed=4, overlap=2, plies=2)
    free = ArrayStore(6, seed=4, overlap=2, plies=1)  # same blocks, one ply: no barriers
    evaluator = BlockwiseEvaluator(store)
    binding = 0
    for plan in list(all_plans(store))[::5]:
        c = compose(store, plan)
        sched = scheduler.solve(c.matrix, algo="dp", can_wait=c.can_wait,
                                allow_infeasible=True)
        mk = evaluator.makespan(plan)
        assert mk == (sched.makespan_steps if sched.feasible else -1)
        barriers = plan_barriers(store, plan)
        assert barriers
        if sched.feasible:
            assert jobs.broken_barriers(sched.path, barriers) == []
            unbarred = _dense_makespan(free, plan)
            assert mk >= unbarred
            binding += mk > unbarred
    assert binding > 0, "the barriers never bind: the test proves little"


def test_blockwise_dp_free_rectangles_every_mask_case():
    """All-free problems with each constant wait-mask case agree with the dense dp, and
    give max(n) - 1 when both units may wait everywhere."""
    for w0 in (False, True):
        for w1 in (False, True):
            store = RandomBlockStore(0, p_free=1.0, p_layup=0.0, density=0.0)
            for k, key_set in ((0, ("s0", "j0", "p0")), (1, ("s10", "j10", "p10"))):
                for key in key_set:
                    piece = store.piece(k, key)
                    wait = w0 if k == 0 else w1
                    piece.phase[:] = TRANSIT if wait else LAYUP
            plan = Plan(((0,), (10,)))
            mk = BlockwiseEvaluator(store).makespan(plan)
            assert mk == _dense_makespan(store, plan)
            n0, n1 = compose(store, plan).matrix.shape
            if w0 and w1:
                assert mk == max(n0, n1) - 1


def test_check_plan_refuses_missing_twice_and_unreachable():
    """A plan that skips or repeats a course, or gives one to a unit out of reach, is refused."""
    from robots.errors import ConfigError

    store = ArrayStore(6)
    with pytest.raises(ConfigError, match="missing"):
        check_plan(store, Plan(((0, 1), (3, 4, 5))))
    with pytest.raises(ConfigError, match="twice"):
        check_plan(store, Plan(((0, 1, 2, 2), (3, 4, 5))))
    with pytest.raises(ConfigError, match="cannot reach"):
        check_plan(store, Plan(((0, 1, 2, 5), (3, 4))))


def test_default_plan_is_zones_outside_in():
    """The default plan gives each course to its zone's unit, farthest from the boundary
    first."""
    store = ArrayStore(6)
    assert default_plan(store).orders == ((0, 1, 2), (5, 4, 3))


# ------------------------------------------------------------------ geometry (real cell)
@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A run directory (cell.toml + manifest.json) planned by ``sim plan`` on two short
    courses at the shared zone boundary."""
    import jobs
    import robots
    from sim.cli import main

    run = tmp_path_factory.mktemp("plan-run")
    robots.save_cell_toml(robots.preset_cell(2), run / "cell.toml")
    manifest = {"config": {"part": "wingcover"}, "job_config": jobs.JobConfig().to_dict(),
                "clearance_m": 0.01}
    (run / "manifest.json").write_text(json.dumps(manifest))
    argv = ["plan", str(run), "--courses", "2", "--course-length", "0.06", "--method",
            "exact", "--quiet", "--workers", "1", "--job", "park_lift_m=0.03",
            "--global-bound-s", "5"]
    assert main(argv) == 0
    return run


@pytest.fixture(scope="module")
def four_courses(tiny_run):
    """The piece store of four short courses (two per unit) on ``tiny_run``'s cell, built once
    for the tests that share it (their transit memos only add planned or bounded values)."""
    from sim.planning.run import PlanConfig, open_store

    config = PlanConfig(courses=4, course_length_m=0.06, workers=1,
                        job_options=(("park_lift_m", 0.03),))
    store, tmp = open_store(tiny_run, config, progress=False)
    yield store
    tmp.cleanup()


def test_sim_plan_writes_a_checked_plan(tiny_run):
    """``sim plan`` writes the plan, its programs and checksums; the plan lays each course
    once, its makespan is the exact dp solve and at most the default plan's."""
    from robots.files import sha256_file

    report = json.loads((tiny_run / "planning" / "plan.json").read_text())
    manifest = json.loads((tiny_run / "planning" / "manifest.json").read_text())
    for name, digest in manifest["files_sha256"].items():
        assert sha256_file(tiny_run / "planning" / name) == digest
    opt, default = report["optimised"], report["default"]
    laid = sorted(itertools.chain(*opt["orders"]))
    assert laid == sorted(itertools.chain(*default["orders"])) and len(laid) == 2
    assert opt["makespan_steps"] <= default["makespan_steps"]
    assert report["lower_bound"]["steps"] <= opt["makespan_steps"]
    assert 0 < report["global_bound"]["steps"] <= opt["makespan_steps"]
    assert (tiny_run / "planning" / "programs" / "robot0.npz").exists()


def test_composed_matrix_bit_identical_to_fresh(tiny_run):
    """The plan's matrix composed from the stored blocks equals a fresh collision matrix of
    the composed programs, bit for bit (and the store reloads from disk)."""
    import jobs
    import robots
    from sim.collision import collision_matrix
    from sim.planning.run import PlanConfig, open_store

    report = json.loads((tiny_run / "planning" / "plan.json").read_text())
    config = PlanConfig(courses=2, course_length_m=0.06, workers=1,
                        job_options=(("park_lift_m", 0.03),))
    store, tmp = open_store(tiny_run, config, progress=False)
    try:
        assert store.blocks, "the store was not reloaded from planning/"
        plan = Plan.from_json(report["optimised"])
        composed = compose(store, plan).matrix
        progs = [jobs.load_program(tiny_run / "planning" / "programs" / f"robot{k}.npz")
                 for k in range(2)]
        units = store.units
        fresh = collision_matrix(units[0].collision_links, robots.fk_links(units[0], progs[0].q),
                                 units[1].collision_links, robots.fk_links(units[1], progs[1].q),
                                 store.clearance_m, executor="serial", progress=False)
        assert composed.shape == fresh.shape
        assert np.array_equal(composed, fresh)
        assert fresh.any(), "pick courses that interact, or the test proves little"
    finally:
        tmp.cleanup()


# ------------------------------------------------------------- sim generate --job ...=optimised
def test_optimised_assignment_and_order_options():
    """``assignment=optimised`` needs ``order=optimised``; jobs.plan_programs refuses both
    (the planner in sim chooses them); the search's options do not change the store's
    digest, so a longer budget reuses the blocks."""
    import jobs
    from robots.errors import ConfigError
    from sim.planning.store import PieceStore

    with pytest.raises(ConfigError, match="order=optimised"):
        jobs.JobConfig(assignment="optimised")
    with pytest.raises(ConfigError, match="plan_budget_s"):
        jobs.JobConfig(order="optimised", plan_budget_s=0)
    cfg = jobs.JobConfig(assignment="optimised", order="optimised", plan_evaluations=10)
    with pytest.raises(ConfigError, match="job-level planner"):
        jobs.plan_programs(None, None, jobs.default_plybook(), cfg)

    def digest(cfg):
        fake = SimpleNamespace(cfg=cfg, links=[], clearance_m=0.01,
                               tasks=SimpleNamespace(courses=()))
        return PieceStore.digest(fake)

    base = jobs.JobConfig()
    assert digest(base) == digest(jobs.JobConfig(plan_budget_s=5.0, plan_evaluations=3))
    assert digest(base) != digest(jobs.JobConfig(speed_mps=0.2))


@pytest.mark.slow
def test_sim_generate_optimised_plan(tmp_path):
    """``sim generate --job assignment=optimised --job order=optimised`` writes the plan's
    programs (every course laid once), the pair matrix composed from the blocks, and a
    schedule whose makespan is the planner's exact block-wise makespan."""
    from sim.cli import main

    run = tmp_path / "run"
    argv = ["generate", "--robots", "2", "--no-record", "--workers", "2", "--out", str(run),
            "--quiet", "--job", "assignment=optimised", "--job", "order=optimised",
            "--job", "courses_per_unit=1", "--job", "plan_evaluations=30",
            "--job", "plan_budget_s=120", "--job", "plan_course_length_m=0.06",
            "--job", "park_lift_m=0.03"]
    assert main(argv) == 0
    plan = json.loads((run / "planning" / "plan.json").read_text())
    schedule = json.loads((run / "schedule.json").read_text())
    assert schedule["feasible"]
    assert schedule["makespan_steps"] == plan["optimised"]["makespan_steps"]
    laid = sorted(itertools.chain(*plan["optimised"]["orders"]))
    assert laid == sorted(itertools.chain(*plan["default"]["orders"])) and len(laid) == 2
    assert plan["optimised"]["makespan_steps"] <= plan["default"]["makespan_steps"]


def test_job_keys_round_trip_direction_and_turn():
    """Job piece keys carry the direction and the tool-roll turn, and parse back."""
    from sim.planning.store import job_key, key_job, key_way, park_key, transit_key

    for job, rev, turn in itertools.product((0, 7, 42), (False, True), (0, 1, -1)):
        key = job_key(job, rev, turn)
        assert key_job(key[1:]) == job and key_way(key[1:]) == (rev, turn)
    assert transit_key("j3ru", "j4") == "t3ru-4" and park_key("j5d") == "p5d"


def test_sweep_plans_lay_every_course_once_within_reach():
    """The sweep starts hand the busier unit's boundary courses over, every course laid once
    by a unit that reaches it, the receiving unit inside-out."""
    from sim.planning.optimise import sweep_plans

    store = ArrayStore(10, seed=3, overlap=4)
    start = default_plan(store)
    reach = {(k, j): store.reachable(k, j) for k in range(2) for j in range(10)}
    plans = sweep_plans(store, start, reach)
    assert len(plans) == 2  # the busier unit has 2 courses the other reaches
    for size, plan in enumerate(plans, start=1):
        check_plan(store, plan)
        moved = [len(set(plan.orders[k]) - set(start.orders[k])) for k in range(2)]
        assert sorted(moved) == [0, size]


def test_transit_bound_below_ruckig_time_optimal():
    """The jerk-limited transit bound is never above the time-optimal Ruckig move between
    the same rest poses of a real unit, and within one step of it (a tight bound)."""
    import tempfile

    import jobs
    import robots
    from jobs.motion import ruckig_transit
    from sim.planning.optimise import transit_bound_steps

    cfg = jobs.JobConfig()
    rng = np.random.default_rng(5)
    with tempfile.TemporaryDirectory() as d:
        unit = robots.build_cell(robots.preset_cell(2), d).units[0]
        for _ in range(60):
            q0 = unit.home_q + rng.normal(0, 1, 7) * rng.choice([0.001, 0.05, 1.0])
            q1 = q0 + rng.normal(0, 1, 7) * rng.choice([0.001, 0.05, 1.0, 3.0])
            steps = len(ruckig_transit(unit, q0, q1, cfg)) - 1
            bound = transit_bound_steps(unit, q0, q1, cfg.jerk_per_acc)
            assert steps - 1 <= bound <= steps
            assert transit_bound_steps(unit, q0, q1) <= bound


def test_composed_matrix_bit_identical_with_transits(four_courses):
    """Two short courses per unit: the default plan's programs (jobs in the directions the
    rule takes, transits between them, unit 1 from home where the first poses touch)
    composed from the pieces, and their matrix from the blocks, equal a fresh collision
    matrix bit for bit."""
    import robots
    from sim.collision import collision_matrix
    from sim.planning.evaluate import plan_keys, programs

    store = four_courses
    plan = default_plan(store)
    keys = plan_keys(store, plan)
    assert all(any(key[0] == "t" for key in ks) for ks in keys)
    composed = compose(store, plan, barriers=False).matrix
    progs = programs(store, plan)
    units = store.units
    fresh = collision_matrix(units[0].collision_links, robots.fk_links(units[0], progs[0].q),
                             units[1].collision_links, robots.fk_links(units[1], progs[1].q),
                             store.clearance_m, executor="serial", progress=False)
    assert composed.shape == fresh.shape
    assert np.array_equal(composed, fresh)
    assert fresh.any(), "pick courses that interact, or the test proves little"


# ------------------------------------------------- free ways (direction / roll) and the work model
def test_plan_ways_round_trip_and_refused_when_inconsistent():
    """A plan's ways name one job piece per course of its orders; to_json / from_json keep
    them; a way of another course is refused."""
    from robots.errors import ConfigError

    plan = Plan(((0, 1), (2,)), (("j0r", "j1u"), ("j2",)))
    assert Plan.from_json(plan.to_json()) == plan
    assert Plan.from_json(Plan(((0,), (1,))).to_json()).ways == ()
    with pytest.raises(ConfigError, match="one job piece key"):
        Plan(((0, 1), (2,)), (("j1", "j0"), ("j2",)))


def test_best_ways_is_the_least_work_over_every_way_sequence(four_courses):
    """Two courses per unit on the real cell: :func:`best_ways` gives the least work over
    every combination of directions and roll turns (enumerated, clean pieces and junctions
    only), and a plan with those ways composes the matrix of a fresh computation, bit for
    bit."""
    import robots
    from sim.collision import collision_matrix
    from sim.planning.costs import best_ways, ways, with_best_ways
    from sim.planning.evaluate import programs

    store = four_courses
    plan = default_plan(store)
    for k in range(2):
        order = plan.orders[k]
        every = []
        for combo in itertools.product(*(ways(store, k, j) for j in order)):
            keys = piece_keys(store, k, order, False, combo)
            if all(store.piece(k, key).clean for key in keys) and all(
                    store.junction_ok(k, a, b) for a, b in itertools.pairwise(keys)):
                every.append(sum(store.piece(k, key).n_steps - 1 for key in keys))
        assert len(every) > 1
        assert best_ways(store, k, order, False)[1] == min(every)
    free = with_best_ways(store, plan)
    check_plan(store, free)
    composed = compose(store, free, barriers=False).matrix
    progs = programs(store, free)
    units = store.units
    fresh = collision_matrix(units[0].collision_links, robots.fk_links(units[0], progs[0].q),
                             units[1].collision_links, robots.fk_links(units[1], progs[1].q),
                             store.clearance_m, executor="serial", progress=False)
    assert np.array_equal(composed, fresh)


def optimise_clean(store, plan) -> bool:
    from sim.planning.optimise import plan_clean

    return plan_clean(store, plan)


@pytest.mark.slow
def test_planned_bound_below_every_plan_and_its_plan_exact(four_courses, scale):
    """The work model's bounds (lazy, and global with far arcs valued) are never above the
    longer unit's work (full: the exact makespan, never below it) of any plan of three
    (full: four) short courses (every assignment and order, each with its best ways); its
    own plan is valid and its block-wise makespan equals the dense solve of its matrix."""
    from sim.planning.costs import global_bound, planned_bound, with_best_ways
    from sim.planning.evaluate import work_steps

    store = four_courses
    full = scale(False, True)
    wanted = sorted(store.courses)[:scale(3, 4)]
    bound = planned_bound(store, jobs=wanted, time_limit_s=10.0)
    assert bound.status == "OPTIMAL" and bound.plan is not None
    wide = global_bound(store, jobs=wanted, near=1, time_limit_s=10.0)  # far arcs valued too
    assert wide.status == "OPTIMAL" and wide.model_steps == 0
    exact = BlockwiseEvaluator(store)
    best = None
    for plan in all_plans(store, wanted):
        free = with_best_ways(store, plan)
        if not optimise_clean(store, free):
            continue
        mk = exact.makespan(free) if full else max(work_steps(store, free))
        if mk >= 0:
            assert max(bound.steps, wide.steps) <= mk
            best = mk if best is None else min(best, mk)
    assert best is not None
    check_plan(store, bound.plan, wanted)
    dense = evaluate(store, bound.plan)
    assert dense.makespan_steps == exact.makespan(bound.plan) >= bound.steps
    assert bound.steps <= bound.model_steps


@pytest.mark.slow
def test_transit_value_bound_never_above_the_planned_transit(tiny_run, scale):
    """Way pairs of two 0.3 m courses of each unit (small: the unturned ways; full: every
    roll turn too): a direct transit's value is exactly the planned piece; where the direct move
    touches, the lifted bound (two lifts plus the jerk-limited bound between them) is never
    above the transit the planner makes, nor above a real lifted transit (lift, Ruckig
    move, lift down) at any of the planner's heights."""
    from jobs import UnreachableCourseError
    from jobs.motion import cartesian_lift, ruckig_transit
    from jobs.obstacles import transit_collides
    from jobs.pieces import transit_piece
    from sim.planning.costs import LIFT_HEIGHTS_M, lifted_bound, transit_value, ways
    from sim.planning.run import PlanConfig, open_store

    # two 0.3 m courses: laid the same way twice, the direct move back touches the part
    config = PlanConfig(courses=2, course_length_m=0.3, workers=1,
                        job_options=(("park_lift_m", 0.03),))
    store, tmp = open_store(tiny_run, config, progress=False)
    lifted = checked = 0
    try:
        for k in range(2):
            unit, cfg = store.units[k], store.cfg
            for a, b in itertools.permutations(sorted(store.courses), 2):
                chosen = [[w for w in ways(store, k, j) if scale(w[-1] not in "ud", True)]
                          for j in (a, b)]
                for x, y in itertools.product(*chosen):
                    value, exact = transit_value(store, k, x, y)
                    q0, q1 = store.piece(k, x).q[-1], store.piece(k, y).q[0]
                    piece = transit_piece(unit, store.piece(k, x), store.piece(k, y), cfg,
                                          store.bodies)
                    if exact and value >= 0:
                        assert value == piece.n_steps - 1
                    bound = lifted_bound(unit, cfg, q0, q1)
                    if transit_collides(unit, ruckig_transit(unit, q0, q1, cfg), cfg,
                                        store.bodies):
                        assert not exact and value == bound
                        if piece.clean:  # the planner lifted it: the bound is below
                            assert 0 <= bound <= piece.n_steps - 1
                            checked += 1
                    for height in LIFT_HEIGHTS_M:
                        try:
                            up = cartesian_lift(unit, q0, height, cfg, 0, 0)
                            down = cartesian_lift(unit, q1, height, cfg, 0, 0)[::-1]
                        except UnreachableCourseError:
                            continue
                        path = np.concatenate([up, ruckig_transit(unit, up[-1], down[0],
                                                                  cfg)[1:], down[1:]])
                        assert 0 <= bound <= len(path) - 1
                        lifted += 1
    finally:
        tmp.cleanup()
    assert lifted and checked
