"""One executor for batches of independent jobs (episodes, speed searches, training runs).

:func:`run_jobs` runs ``fn(*job.args)`` for every :class:`Job` in one of three places:

* in this process (``workers=1``);
* in a local pool of ``workers`` 'spawn' processes (the default is the usable cores,
  :func:`default_workers`);
* as Ray tasks on a cluster, when ``ray_address`` is given or ``RAY_ADDRESS`` is set
  (``ray start --head`` on one machine, ``ray start --address=HEAD:PORT`` on the others).

Each job is independent and seeded by its arguments, so the results are the same wherever they
ran; they come back in the jobs' order (:attr:`Batch.results`), whatever order they finished in.
One progress bar counts the jobs of every worker. A job that raises is not retried and does not
stop the others: it becomes a :class:`JobFailure` with its seed, its error and the command that
replays it alone. Ctrl-C stops the workers at once; the :class:`Batch` returned then says
``interrupted`` and holds every result that had finished, so the caller writes them before it
exits.

A batch may also hold :class:`Search` items: adaptive jobs (a speed search, say) that run in
this process as a sequence of rounds, each round a list of :class:`Job` s for the same ``fn``,
decided from its results (possibly before all of them are in: the round's remaining jobs are
then dropped, or their results ignored if they had started). Round jobs go before the plain
jobs, so a search's sequential chain does not wait behind the batch, and the plain jobs fill the
workers meanwhile. With one worker the jobs run in queue order (each search's round in its job
order, stopping at the round's decision), so a search does exactly the work its sequential
version does.

``fn`` must be importable by name (a module-level function), as must its arguments' types.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import traceback
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Generator, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "RAY_ADDRESS_ENV",
    "Batch",
    "Job",
    "JobFailure",
    "Round",
    "Search",
    "add_executor_arguments",
    "check_workers",
    "connect_ray",
    "default_workers",
    "iter_jobs",
    "resolve_ray_address",
    "run_jobs",
]

#: The environment variable Ray itself reads for the cluster's address.
RAY_ADDRESS_ENV = "RAY_ADDRESS"


def default_workers() -> int:
    """The cores this process may run on (its CPU affinity), at least 1."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class Job:
    """One unit of work: ``args`` for the batch's function.

    Attributes:
        args: Positional arguments (picklable).
        seed: The seed it runs with, for failure reports (None when it has none).
        replay: The command line that reruns this job alone, for failure reports.
        label: A short description for failure reports (method, variant, ...).
    """

    args: tuple[Any, ...]
    seed: int | None = None
    replay: str = ""
    label: str = ""


@dataclass
class Round:
    """One round of a :class:`Search`: its jobs and the rule that decides it.

    Attributes:
        jobs: The round's jobs (at least one).
        verdict: ``verdict(results) -> (decided, value)``, called as results arrive;
            ``results[k]`` is job ``k``'s result, or None while it has not finished. ``value``
            (once decided) is sent into the search's generator.
    """

    jobs: list[Job]
    verdict: Callable[[list[Any]], tuple[bool, Any]]


@dataclass(frozen=True)
class Search:
    """An adaptive item of a batch, run in the calling process.

    Attributes:
        start: A zero-argument callable returning a generator that yields :class:`Round` s,
            receives each round's decided value, and returns the search's result.
        label: A short description for failure reports.
    """

    start: Callable[[], Generator[Round, Any, Any]]
    label: str = ""


@dataclass
class JobFailure:
    """What a job that raised leaves in :attr:`Batch.results`."""

    index: int
    seed: int | None
    label: str
    replay: str
    error: str
    traceback: str = field(default="", repr=False)

    def describe(self) -> str:
        """One line: which job, its seed, the error and the replay command."""
        what = f"job {self.index}" + (f" ({self.label})" if self.label else "")
        seed = f", seed {self.seed}" if self.seed is not None else ""
        replay = f"; replay: {self.replay}" if self.replay else ""
        return f"{what}{seed} failed: {self.error}{replay}"


@dataclass
class Batch:
    """The outcome of :func:`run_jobs`: one entry per job, in the jobs' order (None when the
    job had not finished, after an interruption)."""

    results: list[Any]
    interrupted: bool = False

    @property
    def failures(self) -> list[JobFailure]:
        """The jobs that raised."""
        return [r for r in self.results if isinstance(r, JobFailure)]

    @property
    def done(self) -> list[Any]:
        """The results of the jobs that finished without raising, in the jobs' order."""
        return [r for r in self.results if r is not None and not isinstance(r, JobFailure)]

    def raise_failures(self) -> None:
        """Raise a RuntimeError listing every failure (with its replay command), if any."""
        failures = self.failures
        if failures:
            raise RuntimeError(
                f"{len(failures)} job(s) failed:\n" + "\n".join(f.describe() for f in failures)
            )


def _failure(index: int, job: Job, err: BaseException) -> JobFailure:
    return JobFailure(
        index=index,
        seed=job.seed,
        label=job.label,
        replay=job.replay,
        error=f"{type(err).__name__}: {err}".replace("\n", " "),
        traceback="".join(traceback.format_exception(err)),
    )


def _ignore_sigint() -> None:
    """Worker initializer: Ctrl-C is the parent's to handle (it stops the workers)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def resolve_ray_address(ray_address: str | None) -> str | None:
    """``ray_address``, else ``$RAY_ADDRESS``, else None (no Ray)."""
    address = ray_address if ray_address else os.environ.get(RAY_ADDRESS_ENV)
    return address or None


def iter_jobs(
    fn: Callable[..., Any],
    jobs: Sequence[Job | Search],
    *,
    workers: int | None = None,
    ray_address: str | None = None,
) -> Iterator[tuple[int, Any]]:
    """``(index, result or JobFailure)`` as items finish (in order with one local worker and
    no searches)."""
    address = resolve_ray_address(ray_address)
    searches = any(isinstance(j, Search) for j in jobs)
    if address is not None:
        backend: _Backend = _RayBackend(fn, address)
    else:
        n = default_workers() if workers is None else int(workers)
        if n < 1:
            raise ValueError(f"workers must be >= 1, got {workers!r}")
        if n == 1 or (len(jobs) <= 1 and not searches):
            backend = _SerialBackend(fn)
        else:
            backend = _PoolBackend(fn, n if searches else min(n, len(jobs)))
    try:
        yield from _schedule(jobs, backend)
    except BaseException:  # Ctrl-C, a crash, or the consumer closing the generator
        backend.close(cancel=True)
        raise
    backend.close(cancel=False)


# ------------------------------------------------------------------------------- backends


class _Backend(ABC):
    """Where jobs run: ``submit`` starts one under a key, ``next_done`` blocks for a finished
    one; ``capacity`` is how many the scheduler keeps in flight."""

    capacity = 1

    @abstractmethod
    def submit(self, key: Any, job: Job) -> None:
        """Start ``job`` (or queue it) under ``key``."""

    @abstractmethod
    def next_done(self) -> tuple[Any, Any]:
        """``(key, result or the exception it raised)`` of a finished job."""

    @abstractmethod
    def close(self, cancel: bool) -> None:
        """Release the workers (``cancel``: stop what runs at once)."""


class _SerialBackend(_Backend):
    """This process: a submitted job runs when its result is asked for, in submission order."""

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.fn = fn
        self.queue: deque[tuple[Any, Job]] = deque()

    def submit(self, key: Any, job: Job) -> None:
        self.queue.append((key, job))

    def next_done(self) -> tuple[Any, Any]:
        key, job = self.queue.popleft()
        try:
            return key, self.fn(*job.args)
        except Exception as err:
            return key, err

    def close(self, cancel: bool) -> None:
        self.queue.clear()  # nothing runs between calls: the queued jobs are all there is


class _PoolBackend(_Backend):
    """A pool of 'spawn' processes; two jobs per worker in flight so none idles between jobs."""

    def __init__(self, fn: Callable[..., Any], n: int) -> None:
        self.fn = fn
        self.capacity = 2 * n
        self.pool = ProcessPoolExecutor(
            max_workers=n,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_ignore_sigint,
        )
        self.futures: dict[Any, Any] = {}

    def submit(self, key: Any, job: Job) -> None:
        self.futures[self.pool.submit(self.fn, *job.args)] = key

    def next_done(self) -> tuple[Any, Any]:
        done, _ = wait(self.futures, return_when=FIRST_COMPLETED)
        future = min(done, key=lambda f: self.futures[f])
        key = self.futures.pop(future)
        try:
            return key, future.result()
        except Exception as err:  # the job raised, or its worker died (BrokenProcessPool)
            return key, err

    def close(self, cancel: bool) -> None:
        if not cancel:
            self.pool.shutdown(wait=True)
            return
        # Stop at once: the workers (started here) would otherwise finish their jobs.
        started = list((getattr(self.pool, "_processes", None) or {}).values())
        self.pool.shutdown(wait=False, cancel_futures=True)
        for process in started:
            process.terminate()


class _RayBackend(_Backend):
    """Ray tasks on the cluster at ``address``; as many in flight as the cluster has CPUs."""

    def __init__(self, fn: Callable[..., Any], address: str) -> None:
        self.ray = connect_ray(address)
        self.task = self.ray.remote(num_cpus=1, max_retries=0)(_ray_call)
        self.fn_ref = self.ray.put(fn)
        cpus = int(self.ray.cluster_resources().get("CPU", 1))
        self.capacity = max(2, 2 * cpus)
        self.refs: dict[Any, Any] = {}

    def submit(self, key: Any, job: Job) -> None:
        self.refs[self.task.remote(self.fn_ref, job.args)] = key

    def next_done(self) -> tuple[Any, Any]:
        ready, _ = self.ray.wait(list(self.refs), num_returns=1)
        ref = ready[0]
        key = self.refs.pop(ref)
        try:
            return key, self.ray.get(ref)
        except Exception as err:  # RayTaskError wraps the job's exception
            return key, getattr(err, "cause", None) or err

    def close(self, cancel: bool) -> None:
        if cancel:
            for ref in self.refs:
                self.ray.cancel(ref, force=True)


# ------------------------------------------------------------------------------ scheduler


@dataclass
class _Running:
    """A search's state: its generator and its current round."""

    generator: Generator[Round, Any, Any]
    round: Round
    number: int = 0
    results: list[Any] = field(default_factory=list)


def _schedule(items: Sequence[Job | Search], backend: _Backend) -> Iterator[tuple[int, Any]]:
    """Run ``items`` on ``backend``: searches' round jobs first, plain jobs after them."""
    plain: deque[tuple[Any, Job]] = deque()
    rounds: deque[tuple[Any, Job]] = deque()
    running: dict[int, _Running] = {}
    finished: list[tuple[int, Any]] = []

    def advance(index: int, value: Any, first: bool = False) -> None:
        """Send ``value`` into search ``index``; queue its next round or record its end."""
        item = items[index]
        try:
            if first:
                assert isinstance(item, Search)
                gen = item.start()
                nxt = next(gen)
                state = _Running(gen, nxt)
                running[index] = state
            else:
                state = running[index]
                nxt = state.generator.send(value)
                state.round, state.number = nxt, state.number + 1
        except StopIteration as stop:
            running.pop(index, None)
            finished.append((index, stop.value))
            return
        except Exception as err:
            running.pop(index, None)
            finished.append((index, _failure(index, Job((), label=items[index].label), err)))
            return
        if not state.round.jobs:
            raise ValueError(f"search {index} yielded a round without jobs")
        state.results = [None] * len(state.round.jobs)
        for k, job in enumerate(state.round.jobs):
            rounds.append(((index, state.number, k), job))

    for index, item in enumerate(items):
        if isinstance(item, Search):
            advance(index, None, first=True)
        else:
            plain.append(((index, -1, 0), item))
    in_flight = 0
    while True:
        yield from finished
        finished.clear()
        while in_flight < backend.capacity and (rounds or plain):
            key, job = (rounds or plain).popleft()
            backend.submit(key, job)
            in_flight += 1
        if in_flight == 0:
            return
        (index, number, k), result = backend.next_done()
        in_flight -= 1
        if number < 0:  # a plain job
            job = items[index]
            assert isinstance(job, Job)
            if isinstance(result, Exception):
                result = _failure(index, job, result)
            finished.append((index, result))
            continue
        state = running.get(index)
        if state is None or state.number != number:
            continue  # its round was decided while this job ran
        if isinstance(result, Exception):
            job = state.round.jobs[k]
            search = items[index]
            label = f"{search.label}: {job.label}" if job.label else search.label
            running.pop(index)
            _drop(rounds, index)
            state.generator.close()
            failure = Job(job.args, seed=job.seed, replay=job.replay, label=label)
            finished.append((index, _failure(index, failure, result)))
            continue
        state.results[k] = result
        decided, value = state.round.verdict(state.results)
        if decided:
            _drop(rounds, index)
            advance(index, value)


def _drop(queue: deque[tuple[Any, Job]], index: int) -> None:
    """Remove the queued round jobs of search ``index``."""
    kept = [(key, job) for key, job in queue if key[0] != index]
    queue.clear()
    queue.extend(kept)


def _ray_call(fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
    """What a Ray task runs: the job, under the driver's headless rendering settings."""
    return fn(*args)


def connect_ray(address: str) -> Any:
    """Connect this process to the Ray cluster at ``address`` (once); returns the module."""
    try:
        import ray
    except ImportError as err:  # the `ray` extra of pyproject.toml
        raise RuntimeError(
            "--ray-address needs Ray: pip install -e '.[ray]' (make test installs it)"
        ) from err
    if not ray.is_initialized():
        # The driver's training/ goes to the workers (a cluster's nodes have safe_env installed
        # but may run another checkout); so do the rendering settings.
        env_vars = {k: os.environ[k] for k in ("MUJOCO_GL", "PYOPENGL_PLATFORM") if k in os.environ}
        ray.init(
            address=address,
            runtime_env={
                "py_modules": [str(Path(__file__).resolve().parent)],
                "env_vars": env_vars,
            },
            log_to_driver=False,
        )
    return ray


def run_jobs(
    fn: Callable[..., Any],
    jobs: Sequence[Job | Search],
    *,
    workers: int | None = None,
    ray_address: str | None = None,
    desc: str = "jobs",
    progress: bool = True,
    on_result: Callable[[int, Any], None] | None = None,
    postfix: Callable[[Sequence[Any]], dict[str, Any]] | None = None,
) -> Batch:
    """Run every job (see the module docstring) under one progress bar.

    Args:
        fn: A module-level function; job ``k`` runs ``fn(*jobs[k].args)``.
        jobs: The jobs (and :class:`Search` items, whose results are their generators'
            return values).
        workers: Local processes (default :func:`default_workers`; 1: this process).
        ray_address: A Ray cluster's address (default ``$RAY_ADDRESS``; none: local).
        desc: The progress bar's label.
        progress: Show the progress bar.
        on_result: Called with ``(index, result)`` as each job finishes (e.g. to append it to a
            log); failures are passed too.
        postfix: Fields for the bar from the finished results (e.g. collisions so far).

    Returns:
        The results in the jobs' order; ``interrupted`` after Ctrl-C (the unfinished ones None).
    """
    from tqdm.auto import tqdm

    results: list[Any] = [None] * len(jobs)
    finished: list[Any] = []
    batch = Batch(results)
    bar = tqdm(total=len(jobs), desc=desc, disable=not progress, unit="job", dynamic_ncols=True)
    stream = iter_jobs(fn, jobs, workers=workers, ray_address=ray_address)
    try:
        for index, result in stream:
            results[index] = result
            if isinstance(result, JobFailure):
                bar.write(result.describe())
            else:
                finished.append(result)
            if on_result is not None:
                on_result(index, result)
            bar.update()
            if postfix is not None:
                bar.set_postfix(postfix(finished))
    except KeyboardInterrupt:
        batch.interrupted = True
    finally:
        stream.close()
        bar.close()
    return batch


def add_executor_arguments(parser: Any) -> None:
    """``--workers N`` and ``--ray-address ADDR`` on an argparse parser."""
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help=f"local worker processes (default: the usable cores, {default_workers()} here)",
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help=f"run the jobs as Ray tasks on this cluster (default: ${RAY_ADDRESS_ENV}, else local)",
    )


def check_workers(workers: int | None) -> None:
    """Raise a ValueError for a worker count below 1."""
    if workers is not None and workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
