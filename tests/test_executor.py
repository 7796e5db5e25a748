"""The executor: jobs in order, failures reported with their seed and replay command, and the
same outcomes from evaluate, reproduce_paper and the safety benchmark with one worker, two
worker processes and Ray tasks on a local head (started and stopped by the ``ray_head``
fixture of conftest.py)."""

from __future__ import annotations

import math

import pytest
from conftest import APPROACH_ID

import training  # noqa: F401  (hides triton from torch under OSMesa: see training/__init__)
from training import evaluate, executor
from training import reproduce_paper as rp
from training import safety_benchmark as sb
from training.rollout import finite_or_null

WHERE = ("one", "two", "ray")


def _where(name: str, ray_head: str) -> dict:
    return {
        "one": {"workers": 1},
        "two": {"workers": 2},
        "ray": {"workers": 1, "ray_address": ray_head},
    }[name]


def _square_or_fail(x: int) -> int:
    if x == 3:
        raise ValueError("three is not allowed")
    return x * x


@pytest.mark.parametrize("workers", [1, 2])
def test_results_come_in_job_order_and_failures_name_seed_and_replay(workers: int) -> None:
    jobs = [executor.Job((x,), seed=100 + x, replay=f"replay {x}") for x in range(6)]
    batch = executor.run_jobs(_square_or_fail, jobs, workers=workers, progress=False)
    assert not batch.interrupted
    assert batch.done == [0, 1, 4, 16, 25]
    (failure,) = batch.failures
    assert batch.results[3] is failure
    assert (failure.seed, failure.replay) == (103, "replay 3")
    assert "three is not allowed" in failure.describe() and "replay 3" in failure.describe()
    with pytest.raises(RuntimeError, match="seed 103"):
        batch.raise_failures()


def test_default_workers_are_the_usable_cores() -> None:
    assert 1 <= executor.default_workers()
    with pytest.raises(ValueError, match="workers"):
        list(executor.iter_jobs(_square_or_fail, [executor.Job((1,))], workers=0))


def test_ray_tasks_give_the_same_results(ray_head: str) -> None:
    # (A Ray worker imports the job's function by name: a library one, not this module's.)
    jobs = [executor.Job((x,), seed=x, replay=f"factorial {x}") for x in (3, -1, 4, 0)]
    batch = executor.run_jobs(math.factorial, jobs, ray_address=ray_head, progress=False)
    assert batch.done == [6, 24, 1]
    (failure,) = batch.failures
    assert batch.results[1] is failure and failure.seed == -1 and failure.replay == "factorial -1"
    assert "not defined for negative values" in failure.error


# ------------------------------------------------------------------------------- searches

CALLS: list[int] = []


def _counted_square(x: int) -> int:
    CALLS.append(x)
    return _square_or_fail(x)


def _first_above(limit: int):
    """A verdict: True as soon as one square is above ``limit``, False when all are in without;
    like a speed-search round, its value does not depend on the order the jobs finish in."""

    def verdict(results):
        done = [r for r in results if r is not None]
        if any(r > limit for r in done):
            return True, True
        return len(done) == len(results), False

    return verdict


def _search(start: int, stop_at: int):
    """Rounds of three consecutive numbers from ``start``, until a square above ``stop_at``;
    returns the rounds' values."""
    values = []
    x = start
    while True:
        jobs = [executor.Job((x + k,), seed=x + k, replay=f"square {x + k}") for k in range(3)]
        value = yield executor.Round(jobs, _first_above(stop_at))
        values.append(value)
        if value:
            return values
        x += 3


def _items():
    from functools import partial

    return [
        executor.Search(partial(_search, 4, 60), label="a"),
        executor.Job((2,), seed=2),
        executor.Search(partial(_search, 5, 30), label="b"),
        executor.Job((5,), seed=5),
    ]


@pytest.mark.parametrize("workers", [1, 2])
def test_searches_run_their_rounds_and_return_their_value(workers: int) -> None:
    batch = executor.run_jobs(_counted_square, _items(), workers=workers, progress=False)
    assert batch.results == [[False, True], 4, [True], 25]


def test_one_worker_stops_a_round_at_its_decision() -> None:
    # The sequential version: each round in job order, stopping at the first square above the
    # limit (search a: 4 5 6 | 7 8; search b: 5 6).
    CALLS.clear()
    executor.run_jobs(_counted_square, _items(), workers=1, progress=False)
    assert sorted(CALLS) == sorted([4, 5, 6, 7, 8, 5, 6, 2, 5])


def test_a_failing_round_job_fails_its_search_only() -> None:
    from functools import partial

    items = [executor.Search(partial(_search, 1, 100), label="c"), executor.Job((4,), seed=4)]
    for workers in (1, 2):
        batch = executor.run_jobs(_square_or_fail, items, workers=workers, progress=False)
        failure, sixteen = batch.results
        assert sixteen == 16
        assert isinstance(failure, executor.JobFailure) and failure.index == 0
        assert (failure.seed, failure.replay) == (3, "square 3") and "c" in failure.label


# ------------------------------------------------------------------------------- the scripts


def _outcomes(episodes) -> list[tuple]:
    return [(e.seed, e.success, e.collided, e.collisions, e.steps, e.ret) for e in episodes]


@pytest.fixture(scope="module")
def evaluated(ray_head):
    spec = evaluate.planner_spec("goal", APPROACH_ID)
    spec.config = {"env_kwargs": {"max_episode_steps": 80}}
    out = {}
    for name in WHERE:
        result = evaluate.evaluate_setting(
            spec, "rdcbf", episodes=3, seed=5, progress=False, **_where(name, ray_head)
        )
        out[name] = result
    return out


@pytest.mark.parametrize("name", ["two", "ray"])
def test_evaluate_gives_the_same_outcomes_anywhere(evaluated, name: str) -> None:
    one, other = evaluated["one"], evaluated[name]
    assert _outcomes(other.episodes) == _outcomes(one.episodes)
    m1, m2 = one.metrics(), other.metrics()
    for key in ("success_rate", "collision_episodes", "collisions", "steps", "return_mean"):
        assert m2[key] == m1[key], key
    assert other.shield_stats["steps"] == one.shield_stats["steps"]


def _paper(tmp_path, name: str, ray_head: str) -> dict:
    where = _where(name, ray_head)
    argv = [
        "--table", "both", "--latency", "off", "--seeds", "0", "1", "--runs", "2",
        "--max-steps", "30", "--max-speed", "0.4", "--tolerance", "0.25", "--grid", "0.2",
        "--methods-i", "apf", "rdcbf", "--methods-ii", "apf", "rdcbf", "--no-progress",
        "--out", str(tmp_path / name), "--workers", str(where["workers"]),
    ]  # fmt: skip
    if "ray_address" in where:
        argv += ["--ray-address", where["ray_address"]]
    return rp.main(argv)


OUTCOME_I = ("method", "latency", "max_safe_speed", "success_at_speed", "collisions_at_speed")
OUTCOME_II = ("method", "latency", "runs", "success_rate", "collision_rate", "timeout_rate")
OUTCOME_EPISODE = ("seed", "method", "success", "collided", "collisions", "steps", "return")


def _paper_outcomes(result: dict) -> tuple:
    return (
        [tuple(r[k] for k in OUTCOME_I) for r in result["table_i"]],
        [tuple(r[k] for k in OUTCOME_II) for r in result["table_ii"]],
        [
            tuple(e[k] for k in OUTCOME_EPISODE)
            for e in result["table_i_episodes"] + result["table_ii_episodes"]
        ],
        [(r["time_s"], r["length_m"]) for r in result["table_i"]],
    )


def test_reproduce_paper_gives_the_same_tables_anywhere(tmp_path, ray_head) -> None:
    one, two, ray = (_paper(tmp_path, name, ray_head) for name in WHERE)
    reference = _paper_outcomes(one)
    assert len(reference[0]) == 2 and len(reference[1]) == 2 and len(reference[2]) == 8
    for other in (two, ray):
        assert other["status"] == "complete"
        got = _paper_outcomes(other)
        assert got[:3] == reference[:3]
        for (t1, l1), (t2, l2) in zip(reference[3], got[3], strict=True):
            assert (math.isnan(t1) and math.isnan(t2)) or (t1, l1) == (t2, l2)


def _benchmark(tmp_path, name: str, ray_head: str) -> list[dict]:
    tasks = sb.build_tasks(["easy"], 2, sb.parse_variants(["none", "rdcbf"]), max_steps=40)
    _, records = sb.run_benchmark(
        tasks, tmp_path / name, progress=False, meta={}, **_where(name, ray_head)
    )
    # NaN (h_min unshielded) as None, so that equal records compare equal
    return [
        finite_or_null({k: v for k, v in r.items() if k not in sb.TIMING_FIELDS}) for r in records
    ]


def test_safety_benchmark_gives_the_same_records_anywhere(tmp_path, ray_head) -> None:
    one, two, ray = (_benchmark(tmp_path, name, ray_head) for name in WHERE)
    assert len(one) == 4 and not any(r["error"] for r in one)
    assert two == one
    assert ray == one
