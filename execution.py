"""Where learning tasks run: in this process, on a process pool or on a Dask cluster; and a grid of runs on
one pool, every run's generations interleaved, with the results of running them one after another.

Start reading at `evolve_grid` (and `evolve`, one run): each run's loop, `evolution.evolution` (which
stores every robot and generation: the experiment is there), runs in a thread of its own in turn with the
others (`InTurn`), and the robots its `learn_all` asks for are handed to the workers. `keep_busy` is the one
loop that hands tasks to workers, `run_jobs` a fixed list of them (the studies), and `executor_for` makes the
`Workers` they run on; results never depend on which.
"""
from __future__ import annotations

import numeric_platform  # noqa: F401  before numpy: pins the numeric platform (a no-op once numpy is loaded)

import contextlib
import math
import multiprocessing
import os
import queue
import re
import signal
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

import evolution
from evolution import Config, Individual, LearnAll, Learned, LearningTask, format_duration, learn, say
from database import ResultsStore

MAX_WORKERS = 1024  # learning processes of one machine (--workers)
SCHEDULER_ADDRESS = re.compile(r"((tcp|tls|ws|wss|ucx)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):([0-9]{1,5})")
SCHEDULER_TIMEOUT = 30.0  # s to reach a --scheduler before giving up (Dask's own default)
PARENT_CHECK = 1.0  # s between a pool worker's checks that the process that started it is still there
WORKER_STOP_WAIT = 10.0  # s to wait for stopped pool workers to be gone
CAPACITY_CHECK = 10.0  # s between looks at how many workers a Dask cluster has, when no task ends
BATCH_PROGRESS = 20  # jobs in a batch from which run_jobs reports progress within it
BATCH_PROGRESS_PERIOD = 600.0  # s: a batch's progress line at least this often (a study's tenth can take hours)
IN_FLIGHT = 2  # learning tasks kept in flight per worker, so that one is queued whenever a worker frees up
GRID_PROGRESS_PERIOD = 120.0  # s between grid progress lines (one is also printed whenever a run ends)


### The grid on one pool: every run's generations interleaved

Runner = Callable[[LearnAll], "list[Individual] | None"]  # one run: runner(learn_all) runs its evolution loop


def evolve(config: Config, store: ResultsStore, workers: Workers | None = None, log=say) -> list[Individual]:
    """Run (or resume) one run of the experiment, committing to `store` as it goes; returns the last population."""
    return evolve_grid([(config, lambda learn_all: evolution.evolution(config, store, learn_all, log))],
                       workers, log)[0]


def evolve_grid(runs: list[tuple[Config, Runner]], workers: Workers | None = None,
                log=say) -> list[list[Individual] | None]:
    """Run the grid's runs (each a Config and the Runner of its loop, not started) sharing one pool of workers:
    up to IN_FLIGHT tasks per worker in flight, the earliest started run's first; a run is started only when the
    started ones have nothing left to hand out, and a run's next generation is made as soon as its last robot is
    learned. Each run's loop stores its robots as they come and commits each generation as it ends, so results
    are those of running the runs one after another. Returns each run's last population (None: none ran)."""
    grid = Grid([InTurn(runner) for _, runner in runs], GridProgress([config for config, _ in runs], log))
    try:
        keep_busy(grid.jobs, workers, grid.learned, IN_FLIGHT)
    finally:  # a stop or an error: every started run is stopped where it waits (its file closed, if it opened it)
        for index in grid.queued:
            grid.runs[index].stop()
    return grid.populations


class Stopped(BaseException):
    """Raised inside a run's loop, where it waits for a robot, when the grid stops (like GeneratorExit)."""


class InTurn:
    """One run's loop in a thread of its own that runs only in turn with the caller: `start()` and `send(learned)`
    return when the loop waits again, with the tasks of a new generation (a list), [] (it waits for more robots
    of the current one) or its end (Ended). So the runs of a grid take turns in one thread's order, exactly as if
    that thread ran them, and each run's file is written by one thread at a time."""

    def __init__(self, runner: Runner):
        self.runner, self.running = runner, False
        self.to_run, self.from_run = queue.SimpleQueue(), queue.SimpleQueue()

    def start(self):
        self.running = True
        threading.Thread(target=self._loop, daemon=True).start()
        return self._turn()

    def send(self, learned: Learned):
        self.to_run.put(learned)
        return self._turn()

    def stop(self) -> None:
        """Stop the loop where it waits, and wait until it has (a no-op once it ended)."""
        if self.running:
            self.to_run.put(None)
        while self.running:  # a turn cut short by an interruption of the caller answers first
            self._turn()

    def _turn(self):
        kind, value = self.from_run.get()
        if kind == "tasks":
            return value
        self.running = False
        if kind == "raised":
            raise value
        return Ended(value)

    def _loop(self) -> None:  # in the run's thread
        try:
            self.from_run.put(("ended", self.runner(self._learn_all)))
        except Stopped:
            self.from_run.put(("ended", None))
        except BaseException as error:  # noqa: BLE001 (raised in the caller's thread, where it belongs)
            self.from_run.put(("raised", error))

    def _learn_all(self, tasks: list[LearningTask], keep: Callable[[Learned], None]) -> None:
        self.from_run.put(("tasks", list(tasks)))
        for n in range(len(tasks), 0, -1):
            learned = self.to_run.get()
            if learned is None:
                raise Stopped
            keep(learned)
            if n > 1:
                self.from_run.put(("tasks", []))


@dataclass(frozen=True)
class Ended:
    """A run's loop returned: its last population (None: it stopped, or had nothing to run)."""
    population: list[Individual] | None


@dataclass
class Grid:
    """The grid's state, changed only by `jobs` (which hands out tasks, starting runs) and `learned`."""
    runs: list[InTurn]  # each run's loop, by index in the grid
    progress: GridProgress
    started: int = 0  # runs started so far: runs[started] is the next to start
    queued: dict[int, list[LearningTask]] = field(default_factory=dict)  # run -> tasks not handed out yet, for
    # every started run that has not ended, in the order they started
    populations: list[list[Individual] | None] = field(init=False)  # run -> its last population, once it ended

    def __post_init__(self):
        self.populations = [None] * len(self.runs)

    def jobs(self, free: int) -> list[tuple[tuple[int, int], Callable, LearningTask]]:
        """Up to `free` (key, learn, task) jobs, the earliest started run's first; a run starts when no started
        one has any task left to hand out."""
        jobs = []
        while len(jobs) < free:
            index = next((i for i, tasks in self.queued.items() if tasks), None)
            if index is None:
                if self.started == len(self.runs):
                    break
                index, self.started = self.started, self.started + 1
                self.queued[index] = []
                self.turn(index, self.runs[index].start())  # its first generation's tasks, or its end
                continue
            task = self.queued[index].pop(0)
            jobs.append(((index, task.id), learn, task))
        return jobs

    def learned(self, key: tuple[int, int], result: Learned) -> None:
        """Hand a learned robot to its run, which stores it; the last of a generation commits the generation
        and makes the next."""
        index, _ = key
        self.progress.robot_done(index)
        self.turn(index, self.runs[index].send(result))

    def turn(self, index: int, made) -> None:
        """What run `index` did in its turn: queue the tasks of a new generation, or note its end."""
        if isinstance(made, Ended):
            self.populations[index] = made.population
            del self.queued[index]
            self.progress.run_done(index)
        elif made:
            self.progress.batch(index, made)
            self.queued[index] += made


class GridProgress:
    """One line about the whole grid every GRID_PROGRESS_PERIOD and whenever a run ends:
    `grid 3/12 runs done  gen 40.0/500 (mean)  robots 1234/5000  7.1 robots/min  eta 2h10m`."""

    def __init__(self, configs: list[Config], log):
        self.configs, self.log = configs, log
        self.robots = [0] * len(configs)       # stored, per run (known once the run has started)
        self.generations = [0] * len(configs)  # complete, per run
        self.finished = self.learned = 0       # runs ended; robots learned by this command
        self.started = self.printed = time.perf_counter()

    def batch(self, index: int, tasks: list[LearningTask]) -> None:
        """A run's generation has `tasks` left to learn: the robots stored before them, and its complete ones."""
        config, generation = self.configs[index], tasks[0].generation
        self.robots[index] = config.population + generation * config.offspring - len(tasks)
        self.generations[index] = max(generation - 1, 0)

    def robot_done(self, index: int) -> None:
        self.robots[index] += 1
        self.learned += 1
        if time.perf_counter() - self.printed >= GRID_PROGRESS_PERIOD:
            self.line()

    def run_done(self, index: int) -> None:
        config = self.configs[index]
        self.robots[index], self.generations[index] = config.robots, config.generations
        self.finished += 1
        self.line()

    def line(self) -> None:
        self.printed = now = time.perf_counter()
        if not self.log:
            return
        total, done = sum(c.robots for c in self.configs), sum(self.robots)
        rate = self.learned / (now - self.started) * 60  # robots/min
        if self.learned:
            pace = f"{rate:.1f} robots/min  eta {format_duration((total - done) / rate * 60)}"
        else:  # nothing learned by this command yet: no rate to project from
            pace = "nothing left to learn" if done == total else "no robot learned yet: no eta"
        self.log(f"grid {self.finished}/{len(self.configs)} runs done  gen {np.mean(self.generations):.1f}/"
                 f"{max(c.generations for c in self.configs)} (mean)  robots {done}/{total}  {pace}")


### Running tasks: in this process, on a process pool or on a Dask cluster

@dataclass(frozen=True)
class Workers:
    """Where tasks run: `executor` (None: in this process, one at a time) and `capacity()`, how many tasks it
    runs at once (a Dask cluster's workers may come and go)."""
    executor: Executor | None = None
    capacity: Callable[[], int] = lambda: 1


IN_PROCESS = Workers()


def executor_for(workers: int, scheduler: str | None = None):
    """A context manager giving the Workers of this process (workers 1), of a process pool of `workers`, or of
    a Dask scheduler: run_jobs sees no difference, and results do not depend on which. ValueError for a request
    that cannot be met, before anything starts (a scheduler that cannot be reached: OSError on entering)."""
    if scheduler:
        match = SCHEDULER_ADDRESS.fullmatch(scheduler)
        if not match or not 1 <= int(match.group(4)) <= 65535:
            raise ValueError(f"--scheduler {scheduler!r}: expected tcp://HOST:PORT (or tls://, ws://, wss://, "
                             f"ucx://; PORT 1..65535)")
        try:
            from distributed import Client
        except ImportError:
            raise ValueError("--scheduler needs the optional extra: pip install distributed") from None
        return _dask_executor(_dask_client(Client, scheduler))
    check_workers(workers)
    if workers == 1:
        return contextlib.nullcontext(IN_PROCESS)
    return _process_pool(workers)


def check_workers(workers: int) -> None:
    """ValueError unless 1 <= workers <= MAX_WORKERS: the learning processes --workers may ask for."""
    if not 1 <= workers <= MAX_WORKERS:
        raise ValueError(f"--workers must be in 1..{MAX_WORKERS}, not {workers}")


def _dask_client(Client, scheduler: str):
    """A client of the scheduler once it and the workers connected so far can import this package (tasks are
    pickled by reference to its modules): ValueError otherwise. A worker that joins later without it leaves
    the cluster at its first task (its log says ModuleNotFoundError)."""
    try:
        client = Client(scheduler, timeout=SCHEDULER_TIMEOUT)
    except OSError as error:  # also TimeoutError
        raise ConnectionError(f"--scheduler {scheduler}: cannot reach the scheduler ({error})") from None
    for where, probe in (("scheduler", client.run_on_scheduler), ("workers", client.run)):
        try:
            probe(exec, f"import {evolution.__name__}")  # where the learning task's function lives
        except ImportError as error:
            client.close()
            raise ValueError(f"the Dask {where} at {scheduler} cannot import this package ({error}): start the "
                             f"scheduler and the workers with PYTHONPATH={os.path.dirname(os.path.abspath(__file__))}"
                             ) from None
    try:  # a worker loads numpy before it imports this package, so only its environment can pin it
        for worker, described in client.run(numeric_platform.describe).items():
            numeric_platform.check_same(f"the Dask worker {worker}", described)
    except ValueError:
        client.close()
        raise
    return client


@contextlib.contextmanager
def _dask_executor(client):
    with client:
        yield Workers(client.get_executor(pure=False), lambda: max(1, sum(client.nthreads().values())))


@contextlib.contextmanager
def _process_pool(workers: int):
    """A spawn process pool whose workers never outlive the run: on an error or an interruption (Ctrl-C,
    SIGTERM, SIGHUP) they are killed at once (their unfinished robots are learned again by the rerun), and
    each exits by itself when the main process is gone (SIGKILL included)."""
    before = set(multiprocessing.active_children())
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_start, initargs=(os.getpid(),))
    try:
        yield Workers(pool, lambda: workers)
    except BaseException:
        # the pool's workers: the processes started since it was made (nothing else here starts any meanwhile)
        processes = [p for p in multiprocessing.active_children() if p not in before]
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.kill()
        for process in processes:
            process.join(WORKER_STOP_WAIT)
        raise
    pool.shutdown()


def _worker_start(parent: int) -> None:
    """In each pool worker: the stop signals are the main process's to handle (it kills the workers), and a
    thread ends the worker when its parent is gone."""
    for name in ("SIGINT", "SIGTERM", "SIGHUP"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), signal.SIG_IGN)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_CHECK)
        os._exit(1)
    threading.Thread(target=watch, daemon=True).start()


def run_jobs(jobs: list[tuple[object, Callable, object]], workers: Workers | None,
             on_result: Callable[[object, object], None], progress: Callable[[int, int], None] | None = None) -> None:
    """Run every (key, function, task) job, all handed to the workers at once (in this process: one after
    another), and hand each result to `on_result(key, result)` as it comes; `progress(n, total)` after each."""
    queue, handed = list(reversed(jobs)), 0

    def result(key, value) -> None:
        nonlocal handed
        on_result(key, value)
        handed += 1
        if progress:
            progress(handed, len(jobs))
    keep_busy(lambda free: [queue.pop() for _ in range(min(free, len(queue)))], workers, result)


def keep_busy(ready: Callable[[int], list[tuple[object, Callable, object]]], workers: Workers | None,
              on_result: Callable[[object, object], None], per_worker: int | None = None) -> None:
    """The one loop that hands tasks to workers (None: this process). Whenever fewer than `per_worker` x the
    workers' capacity are in flight (None: no limit; in this process: one at a time), ask `ready(free)` for up
    to `free` more (key, function, task) jobs; hand each result to `on_result(key, result)` as it comes (in
    completion order), which may make more jobs ready; end when none is in flight and none is ready. On an
    error or an interruption the jobs not yet started are cancelled at once: what was handed over stays, and
    on an interruption the jobs that had finished are handed over too; a rerun does the rest."""
    executor, capacity = (workers or IN_PROCESS).executor, (workers or IN_PROCESS).capacity
    in_flight: dict[Future, object] = {}
    try:
        while True:
            limit = 1 if executor is None else math.inf if per_worker is None else per_worker * capacity()
            if len(in_flight) < limit:
                for key, function, task in ready(limit - len(in_flight)):
                    in_flight[submit(executor, function, task)] = key
            if not in_flight:
                return
            finished, _ = wait(in_flight, timeout=CAPACITY_CHECK, return_when=FIRST_COMPLETED)
            for future in finished:
                on_result(in_flight.pop(future), future.result())  # once: one cut short by a stop is redone by the rerun
    except KeyboardInterrupt:  # Ctrl-C or a stop signal (reproduce.py): keep every finished job
        for future in in_flight:
            future.cancel()
        for future, key in in_flight.items():
            if future.done() and not future.cancelled() and future.exception() is None:
                try:
                    on_result(key, future.result())
                except Exception:  # noqa: BLE001 (stopping: a job that cannot be kept is done again by the rerun)
                    pass
        raise
    except BaseException:
        for future in in_flight:
            future.cancel()
        raise


def submit(executor: Executor | None, function: Callable, task) -> Future:
    """executor.submit(function, task); without an executor, function(task) in this process, now."""
    if executor is not None:
        return executor.submit(function, task)
    future = Future()
    future.set_result(function(task))
    return future


def batch_progress(log, label: str) -> Callable[[int, int], None] | None:
    """A progress(n, total) that logs `label` with an ETA every tenth of a batch of at least BATCH_PROGRESS
    jobs (the initial population takes hours at paper scale), and after a job that ends BATCH_PROGRESS_PERIOD
    or more after the last line; None without a log."""
    if not log:
        return None
    started = last = time.perf_counter()

    def progress(n: int, total: int) -> None:
        nonlocal last
        now = time.perf_counter()
        if total >= BATCH_PROGRESS and (n % (total // 10) == 0 or now - last >= BATCH_PROGRESS_PERIOD):
            last, seconds = now, now - started
            log(f"  {label} {n}/{total}  {seconds:.1f} s  eta {format_duration(seconds / n * (total - n))}")
    return progress


if __name__ == "__main__":  # run by mistake: say what to run instead (exit 2, as for any misuse)
    import sys
    print("execution.py is a module of the package, not a command: "
          "run python reproduce.py (or analysis.py, bench.py, locomotion.py; each with --help)", file=sys.stderr)
    sys.exit(2)
