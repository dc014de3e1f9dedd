"""Evolution with learning: the experiment of the paper (SPEC §8 inheritance, §9 evolution, §10 seeds).

Start reading at `evolution`, one run's steady-state loop: select parents by tournament, make one
offspring each, let every offspring learn its controller, remove the oldest. Then `make_offspring`, where
the three inheritance methods differ, and `learn`, the per-robot Bayesian-optimisation loop that workers
run. `evolve` runs one run; `evolve_grid` runs many on one pool, their generations interleaved, with the
same results. `Config` holds the numbers of the experiment's loop (the robot's, the GP's and the
genotype's constants live in their own modules); `PRESETS` has the paper's and a quick one. `stream` is
the one place random generators come from, and `keep_busy` the one loop that hands tasks to workers.
"""
from __future__ import annotations

import numeric_platform  # noqa: F401  before numpy: pins the numeric platform (a no-op once numpy is loaded)

import contextlib
import dataclasses
import json
import math
import multiprocessing
import os
import re
import signal
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Callable, Generator

import numpy as np

from controllers import episode_targets, hinge_params, n_control_calls
from database import ResultsStore, StoreError
from genotype import (Genotype, develop, from_json, gene_ids, mutate, params_vector, random_genotype, to_json,
                      top_down_distance, tree_edit_distance)
from gp import ACQUISITIONS, INHERITED_NOISE, BayesianOptimizer
from simulation import OK, PHYSICS, SAMPLE_PERIOD, UNSTABLE, Episode, compile_robot, run_episode, valid_duration
from terrains import TERRAINS

CONTROLLERS = ("sine", "cpg")
METHODS = ("none", "inherit", "reevaluate")

# Kinds of sample a robot's learner holds (the `kind` column of the results store).
OWN = "own"                  # evaluated by this robot: BO point, or the genotype's own controller
REEVALUATED = "reevaluated"  # evaluated by this robot: one of the parent's 5 best, re-run (method reevaluate)
INHERITED = "inherited"      # the parent's sample with the parent's value, a noisy prior (method inherit)


# ### Configuration

# Bounds of the numbers a run takes: Config refuses anything outside (before any file is made), and
# reproduce.py --help states them. Beyond them a run cannot work (a negative seed has no numpy SeedSequence)
# or would not end on any machine (the GP's cost grows with the cube of its points: up to 2 x budget).
MAX_SEED = 2**63 - 1       # seed and run: 0..MAX_SEED (SeedSequence needs non-negative; SQLite's INTEGER)
MAX_POPULATION = 100_000   # population, offspring (≤ population) and tournament (paper: 200, 20, 5)
MAX_GENERATIONS = 100_000  # paper: 500
MAX_BUDGET = 2_000         # evaluations per robot (paper: 30); also a study's --iterations and --random
MAX_DURATION = 3600.0      # s simulated per evaluation (paper: 30)
MAX_WORKERS = 1024         # learning processes of one machine (--workers)
LIMITS = {  # field: (lowest, highest) allowed
    "seed": (0, MAX_SEED), "run": (0, MAX_SEED), "population": (1, MAX_POPULATION),
    "offspring": (1, MAX_POPULATION), "generations": (0, MAX_GENERATIONS), "budget": (1, MAX_BUDGET),
    "tournament": (1, MAX_POPULATION), "reevaluated": (1, MAX_BUDGET),
}


@dataclass(frozen=True)
class Config:
    """One run of the experiment. Every field is a command-line flag of reproduce.py."""
    controller: str = field(default="sine", metadata={"help": "controller: sine or cpg (paper: both)"})
    terrain: str = field(default="flat", metadata={"help": "terrain: flat, hills, rugged or steps (paper: all four)"})
    method: str = field(default="none", metadata={"help": "inheritance: none, inherit or reevaluate (paper: all three)"})
    seed: int = field(default=0, metadata={"help": "base seed; each run's streams derive from (seed, its grid cell, I)"})
    run: int = field(default=0, metadata={"help": "repetition index (paper: 20 runs, 0..19)"})
    population: int = field(default=200, metadata={"help": "population size (paper: 200)"})
    offspring: int = field(default=20, metadata={"help": "offspring per generation (paper: 20)"})
    generations: int = field(default=500, metadata={"help": "generations after the initial population (paper: 500)"})
    budget: int = field(default=30, metadata={"help": "evaluations per robot (paper: 30)"})
    duration: float = field(default=30.0, metadata={"help": "simulated seconds per evaluation (paper: 30)"})
    tournament: int = field(default=5, metadata={"help": "tournament size (paper: 5)"})
    reevaluated: int = field(default=5, metadata={"help": "parent's best samples re-run by method reevaluate (paper: 5)"})
    physics: str = field(default="paper", metadata={"help": "integrator setting: paper = RK4 at 1 ms (SPEC; the "
                                                          "only one: bench.py physics found no faithful cheaper one)"})
    acquisition: str = field(default="authors", metadata={"help": "UCB maximiser of the learner (SPEC §7): authors = "
                             "bayes_opt 2.0.3 as the paper's runs used it; exact = the true maximum"})

    def __post_init__(self):
        choices = {"controller": CONTROLLERS, "terrain": TERRAINS, "method": METHODS, "physics": tuple(PHYSICS),
                   "acquisition": ACQUISITIONS}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"--{name} {getattr(self, name)!r}: choose from {', '.join(allowed)}")
        for name, (lowest, highest) in LIMITS.items():
            if not lowest <= getattr(self, name) <= highest:
                raise ValueError(f"--{name} must be in {lowest}..{highest}, not {getattr(self, name)}")
        if not valid_duration(self.duration) or self.duration > MAX_DURATION:
            raise ValueError(f"--duration must be a positive multiple of {SAMPLE_PERIOD} s (the 5 Hz trajectory "
                             f"samples of the fitness) up to {MAX_DURATION:g} s, not {self.duration}")
        if self.offspring > self.population:
            raise ValueError(f"--offspring {self.offspring} exceeds --population {self.population}")
        if self.method == "reevaluate" and self.budget < self.reevaluated:
            raise ValueError(f"--budget {self.budget} is smaller than --reevaluated {self.reevaluated} (the parent's "
                             f"best samples that method reevaluate re-runs within the budget; this applies because "
                             f"reevaluate is among the methods): raise --budget, lower --reevaluated, or leave "
                             f"reevaluate out of --method")

    @property
    def robots(self) -> int:
        """Robots a whole run learns: population + generations · offspring."""
        return self.population + self.generations * self.offspring

    @property
    def evaluations(self) -> int:
        """Own evaluations of a whole run: robots · budget."""
        return self.robots * self.budget


# The version of the rules that turn a Config into results (mutation, physics, learner, ...), recorded in
# every results file (meta "rules"): bump it with every change that alters results, so that resume, the
# studies and analysis.py never mix runs made under different rules. 1: until December 2026; 2: the
# authors' remove rule, add/remove only under CPG, Revolve2's inertias and control schedule, the authors'
# acquisition maximiser; 3: the body rules of the authors' code (SPEC §5: initial bodies of N₀ ∈ 15..19
# without rejection, k ∈ {1, 2} edits, adds kept up to 21 modules and 21 placed, the four re-attachment
# rules without a side check, `central` flags never updated, children in insertion order, a bare core's
# remove kept) and their CPG (SPEC §6).
RULES_VERSION = 3

FIELD_TYPES = {"int": (int,), "float": (int, float), "str": (str,)}  # Config's annotations (strings here)


def check_stored_config(stored: dict, needed: tuple[str, ...] = ()) -> None:
    """ValueError unless every Config field in `stored` (a results file's configuration, parsed) has
    Config's type and the fields `needed` are there. The values themselves are Config's to judge:
    analysis.py compares runs' settings rather than running them."""
    for f in dataclasses.fields(Config):
        if f.name not in stored:
            if f.name in needed:
                raise ValueError(f"its configuration has no {f.name}")
            continue
        value = stored[f.name]
        if isinstance(value, bool) or not isinstance(value, FIELD_TYPES[f.type]):
            raise ValueError(f"its configuration's {f.name} is {value!r}, not of type {f.type}")


def stored_config(stored: dict) -> Config:
    """The Config a results file's configuration describes (a field it lacks takes Config's default):
    ValueError for a field that is unknown, of the wrong type or out of range."""
    check_stored_config(stored)
    unknown = sorted(set(stored) - {f.name for f in dataclasses.fields(Config)})
    if unknown:
        raise ValueError(f"its configuration has fields this code does not know: {', '.join(unknown)}")
    return Config(**stored)


PAPER = Config()
PRESETS = {
    "paper": PAPER,  # SPEC §9: 306 000 evaluations per run
    "quick": dataclasses.replace(PAPER, population=10, offspring=5, generations=4, budget=10, duration=6.0),
}


# ### Random streams (SPEC §10): one per (run seed, generation, index, purpose)
# Every purpose of the package, the studies' included, is here, so that no two share a stream.

SELECTION, BIRTH, LEARNING = 0, 1, 2  # the experiment: a generation's tournaments, an offspring, a learner
RANDOM_CONTROLLERS = 100  # studies: uniformly random controllers of one body
CHOICE = 101              # studies: which stored genotypes the longer-budget study takes
STUDY_GENERATION = 10**6  # studies: robots made for a study draw as if born in this generation, which no run reaches
BATCH_PROGRESS = 20  # jobs in a batch from which run_jobs reports progress within it


def stream(config: Config, generation: int, index: int, purpose: int) -> np.random.Generator:
    """The generator of one offspring's birth, one robot's learning, or one generation's selection.
    Each run of the grid (controller, terrain, method, repetition) has a seed of its own, so that the
    runs compared by the Mann–Whitney tests are independent samples."""
    run_seed = [config.seed, CONTROLLERS.index(config.controller), TERRAINS.index(config.terrain),
                METHODS.index(config.method), config.run]
    return np.random.default_rng([*run_seed, generation, index, purpose])


# ### Individuals and their samples

@dataclass(frozen=True)
class Sample:
    x: np.ndarray  # (3·hinges,) controller parameters in [0, 1], in gene_ids order
    fitness: float
    kind: str      # OWN, REEVALUATED or INHERITED
    reason: str = OK  # why the episode scored what it scored (simulation.REASONS)

    @property
    def failed(self) -> bool:
        return self.reason == UNSTABLE


@dataclass(frozen=True)
class Individual:
    id: int
    generation: int
    parent: int | None
    genotype: Genotype
    fitness: float              # best own evaluation (SPEC §7); 0 without hinges
    samples: tuple[Sample, ...]
    parent_distance: int | None = None          # Zhang-Shasha tree edit distance to the parent (SPEC §11)
    parent_distance_authors: int | None = None  # the authors' top-down distance to the parent (SPEC §11)

    @property
    def own_samples(self) -> list[Sample]:
        return [s for s in self.samples if s.kind != INHERITED]


@dataclass(frozen=True)
class LearningTask:
    """Everything a worker needs to learn one robot's controller (picklable)."""
    config: Config
    id: int
    generation: int
    index: int
    parent: int | None
    genotype: Genotype
    prior: tuple[Sample, ...] = ()      # registered with noise 2 before learning (method inherit)
    first: tuple[np.ndarray, ...] = ()  # evaluated before BO takes over
    first_kind: str = OWN
    parent_distance: int | None = None
    parent_distance_authors: int | None = None


@dataclass(frozen=True)
class Learned:
    individual: Individual
    seconds: float             # wall time of the whole learning task
    simulation_seconds: float  # of which inside run_episode
    trajectory: np.ndarray | None = None  # (samples, 3) 5 Hz core trajectory of the best own evaluation


# ### Learning one robot's controller (SPEC §7–8): runs in a worker

def learn(task: LearningTask) -> Learned:
    """Bayesian optimisation of one body's controller with a budget of `config.budget` evaluations."""
    start = time.perf_counter()
    config, genotype = task.config, task.genotype
    evaluate = body_evaluator(genotype, config)
    samples, simulation_seconds, best = [], 0.0, None
    if evaluate is not None:  # a body without hinges scores 0 and spends nothing (SPEC §3)
        samples = list(task.prior)
        bo = BayesianOptimizer(3 * len(gene_ids(genotype)), stream(config, task.generation, task.index, LEARNING),
                               config.acquisition)
        for sample in task.prior:
            bo.tell(sample.x, sample.fitness, noise=INHERITED_NOISE)
        for i in range(config.budget):
            given = i < len(task.first)  # the genotype's own controller, or one of the parent's best
            x = task.first[i] if given else bo.ask()
            tick = time.perf_counter()
            episode = evaluate(x)
            simulation_seconds += time.perf_counter() - tick
            bo.tell(x, episode.fitness)
            samples.append(Sample(x, episode.fitness, task.first_kind if given else OWN, episode.reason))
            if best is None or episode.fitness > best.fitness:  # the earliest among equals
                best = episode
    own = [s.fitness for s in samples if s.kind != INHERITED]  # inherited values never count (SPEC §7)
    individual = Individual(task.id, task.generation, task.parent, genotype, max(own, default=0.0),
                            tuple(samples), task.parent_distance, task.parent_distance_authors)
    return Learned(individual, time.perf_counter() - start, simulation_seconds,
                   None if best is None else best.trajectory)


def body_evaluator(genotype: Genotype, config: Config) -> Callable[[np.ndarray], Episode] | None:
    """x (3·hinges,) -> Episode on the developed body, compiled once; None for a body without hinges."""
    body = develop(genotype)
    if not body.hinges:
        return None
    robot = compile_robot(body.tree, config.terrain, config.physics)  # once per body, reset per episode
    return lambda x: run_episode(robot, controller_targets(genotype, body, x, config), config.duration)


def controller_targets(genotype: Genotype, body, x: np.ndarray, config: Config) -> np.ndarray:
    """The whole episode's (control calls, physical hinges) targets of parameters x (3·hinges,), gene_ids order."""
    params = hinge_params(x, gene_ids(genotype), [hinge.gene for hinge in body.hinges])  # (H, 3): mirrored share
    return episode_targets(config.controller, params, body, genotype.alternating, n_control_calls(config.duration))


# ### Making offspring (SPEC §5, §8): where the three methods differ

def remap(x: np.ndarray, parent: Genotype, offspring: Genotype) -> np.ndarray:
    """A parent's sample in the offspring's parameter space: removed hinges' parameters are dropped,
    new hinges take the offspring genotype's values (SPEC §8)."""
    parent_rows = {gene: row for row, gene in enumerate(gene_ids(parent))}
    X, own = x.reshape(-1, 3), params_vector(offspring).reshape(-1, 3)  # (hinges, 3)
    rows = [X[parent_rows[g]] if g in parent_rows else own[i] for i, g in enumerate(gene_ids(offspring))]
    return np.concatenate(rows) if rows else np.empty(0)


def initial_task(config: Config, index: int) -> LearningTask:
    """Initial robots learn from scratch; evaluation 1 is their random genotype controller."""
    genotype = random_genotype(stream(config, 0, index, BIRTH))
    return LearningTask(config, index, 0, index, None, genotype, first=(params_vector(genotype),))


def make_offspring(parent: Individual, config: Config, generation: int, index: int, id: int) -> LearningTask:
    """Mutate the parent (controller, then body) and hand over its samples as the method says."""
    genotype = mutate(parent.genotype, stream(config, generation, index, BIRTH), config.controller)
    return offspring_task(parent, genotype, config.method, config, generation, index, id)


def offspring_task(parent: Individual, genotype: Genotype, method: str, config: Config, generation: int,
                   index: int, id: int) -> LearningTask:
    """The learning task of the offspring `genotype` of `parent` under inheritance `method` (SPEC §8)."""
    task = LearningTask(config, id, generation, index, parent.id, genotype,
                        first=(params_vector(genotype),),  # no inheritance: evaluation 1 = genotype's controller
                        parent_distance=tree_edit_distance(parent.genotype, genotype),
                        parent_distance_authors=top_down_distance(parent.genotype, genotype))
    own = parent.own_samples  # only the direct parent's own evaluations are inherited (nothing chained)
    if not own:  # the parent had no hinges, so nothing to inherit: learn from scratch
        return task
    if method == "inherit":
        prior = tuple(Sample(remap(s.x, parent.genotype, genotype), s.fitness, INHERITED, s.reason) for s in own)
        return dataclasses.replace(task, prior=prior, first=())
    if method == "reevaluate":
        best = sorted(own, key=lambda s: -s.fitness)[:config.reevaluated]  # stable: earlier sample wins ties
        return dataclasses.replace(task, first=tuple(remap(s.x, parent.genotype, genotype) for s in best),
                                   first_kind=REEVALUATED)
    return task


# ### Selection and replacement (SPEC §9)

def tournament(population: list[Individual], rng: np.random.Generator, size: int) -> Individual:
    """`size` contestants drawn with replacement; the fittest wins (the first drawn among equals)."""
    contestants = [population[i] for i in rng.integers(len(population), size=size)]
    return max(contestants, key=lambda individual: individual.fitness)


def survivors(individuals: list[Individual], n_removed: int) -> list[Individual]:
    """Remove the `n_removed` oldest; among the same age the less fit go first."""
    oldest_first = sorted(individuals, key=lambda i: (i.generation, i.fitness, i.id))
    return sorted(oldest_first[n_removed:], key=lambda i: i.id)


# ### The experiment

def evolution(config: Config, store: ResultsStore, log=print) -> Generator[Batch, dict, list[Individual]]:
    """One run (or its resumption), generation by generation: yields the robots each generation has to learn
    (a Batch), is sent back the learned individuals, commits the generation; returns the last population.
    `evolve` drives one run, `evolve_grid` many at once on one pool: the loop is the same."""
    population, start = resume(store)
    progress = Progress(config, store, log)
    if population is None:  # generation 0: the initial random population, each robot learning
        population = yield from learned([initial_task(config, i) for i in range(config.population)], store)
        progress.generation_done(0, population)
    for generation in range(start, config.generations + 1):
        rng = stream(config, generation, 0, SELECTION)
        parents = [tournament(population, rng, config.tournament) for _ in range(config.offspring)]
        first_id = config.population + (generation - 1) * config.offspring
        tasks = [make_offspring(p, config, generation, j, first_id + j) for j, p in enumerate(parents)]
        offspring = yield from learned(tasks, store)
        population = survivors(population + offspring, config.offspring)
        progress.generation_done(generation, population)
    return population


def evolve(config: Config, store: ResultsStore, executor: Executor | None = None, log=print) -> list[Individual]:
    """Run (or resume) one run of the experiment, committing to `store` as it goes; returns the last population."""
    return evolve_grid([(config, evolution(config, store, log))], executor, log)[0]


@dataclass(frozen=True)
class Batch:
    """What one generation of one run still has to learn, and where its robots are stored."""
    store: ResultsStore
    generation: int
    tasks: tuple[LearningTask, ...]  # largest bodies first, so that the last tasks to finish are short ones
    stored: int                      # robots the run had stored before these (a resumed run's included)


def learned(tasks: list[LearningTask], store: ResultsStore) -> Generator[Batch, dict, list[Individual]]:
    """The individuals of `tasks`, in their order: those already in the store (from an interrupted run) are
    read back, the others yielded as one Batch to whoever learns them, who sends back {id: Individual}."""
    done = {}
    for task in tasks:
        stored = load_individual(store, task.id)
        if stored is not None:
            if to_json(stored.genotype) != to_json(task.genotype):
                raise StoreError(f"{store.path}: stored individual {task.id} is not the one this code makes "
                                 f"(made by another version?): cannot resume it")
            done[task.id] = stored
    pending = sorted((t for t in tasks if t.id not in done), key=lambda t: -develop(t.genotype).n_modules)
    if pending:
        done.update((yield Batch(store, pending[0].generation, tuple(pending), len(store.individual_ids()))))
    return [done[task.id] for task in tasks]


# ### The grid on one pool: every run's generations interleaved

IN_FLIGHT = 2  # learning tasks kept in flight per worker, so that one is queued whenever a worker frees up
GRID_PROGRESS_PERIOD = 120.0  # s between grid progress lines (one is also printed whenever a run ends)


@dataclass
class Running:
    """A started run of the grid: its generator, and its current generation's tasks."""
    index: int                      # in the grid
    steps: Generator                # evolution(...)
    batch: Batch
    queue: list[LearningTask]       # not handed to the executor yet
    learned: dict[int, Individual]  # of the batch, by id


def evolve_grid(runs: list[tuple[Config, Generator]], executor: Executor | None = None,
                log=print) -> list[list[Individual] | None]:
    """Run the grid's runs (each an `evolution` generator, not started, with its Config) sharing one executor:
    up to IN_FLIGHT tasks per worker in flight, the earliest started run's first; a run is started only when
    the started ones have nothing left to hand out, and a run's next generation is made as soon as its last
    robot is learned. Each robot is stored as it comes and each generation committed as it ends, so results
    are those of running the runs one after another. Returns each run's last population (None: none ran)."""
    populations = [None] * len(runs)
    waiting, running = iter(range(len(runs))), []
    grid = GridProgress([config for config, _ in runs], log)

    def advance(index: int, steps: Generator, sent: dict | None = None) -> Batch | None:
        """The run's next batch (sending it the last one's individuals); None when the run has ended."""
        try:
            batch = steps.send(sent)
        except StopIteration as end:
            populations[index] = end.value
            grid.run_done(index)
            return None
        grid.batch(index, batch)
        return batch

    def ready(free: int) -> list[tuple[object, Callable, object]]:
        """Up to `free` tasks to hand out, the earliest started run's first; a run starts when no started one has any."""
        jobs = []
        while len(jobs) < free:
            run = next((r for r in running if r.queue), None)
            if run is None:
                index = next(waiting, None)
                if index is None:
                    break
                batch = advance(index, runs[index][1])
                if batch is not None:
                    running.append(Running(index, runs[index][1], batch, list(batch.tasks), {}))
                continue
            task = run.queue.pop(0)
            jobs.append(((run, task.id), learn, task))
        return jobs

    def keep(key: tuple[Running, int], result: Learned) -> None:
        """Store a learned robot; the last of its generation commits the generation and makes the next."""
        run, id = key
        save_individual(run.batch.store, result)
        run.learned[id] = result.individual
        grid.robot_done(run.index)
        if len(run.learned) == len(run.batch.tasks):
            batch = advance(run.index, run.steps, run.learned)
            if batch is None:
                running.remove(run)
            else:
                run.batch, run.queue, run.learned = batch, list(batch.tasks), {}
    try:
        keep_busy(ready, executor, keep, IN_FLIGHT)
    finally:  # a stop or an error: every started run's generator is closed (its file too, if it opened it)
        for run in running:
            run.steps.close()
    return populations


class GridProgress:
    """One line about the whole grid every GRID_PROGRESS_PERIOD and whenever a run ends:
    `grid 3/12 runs done  gen 40.0/500 (mean)  robots 1234/5000  7.1 robots/min  eta 2h10m`."""

    def __init__(self, configs: list[Config], log):
        self.configs, self.log = configs, log
        self.robots = [0] * len(configs)       # stored, per run (known once the run has started)
        self.generations = [0] * len(configs)  # complete, per run
        self.finished = self.learned = 0       # runs ended; robots learned by this command
        self.started = self.printed = time.perf_counter()

    def batch(self, index: int, batch: Batch) -> None:
        self.robots[index], self.generations[index] = batch.stored, max(batch.generation - 1, 0)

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


# ### Running tasks: in this process, on a process pool or on a Dask cluster

SCHEDULER_ADDRESS = re.compile(r"((tcp|tls|ws|wss|ucx)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):([0-9]{1,5})")
SCHEDULER_TIMEOUT = 30.0  # s to reach a --scheduler before giving up (Dask's own default)
PARENT_CHECK = 1.0  # s between a pool worker's checks that the process that started it is still there
WORKER_STOP_WAIT = 10.0  # s to wait for stopped pool workers to be gone
CAPACITY_CHECK = 10.0  # s between looks at how many workers a Dask cluster has, when no task ends


def executor_for(workers: int, scheduler: str | None = None):
    """A context manager giving None (in-process), a process pool of `workers`, or a Dask scheduler's
    executor: run_jobs sees no difference, and results do not depend on which. ValueError for a request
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
    if not 1 <= workers <= MAX_WORKERS:
        raise ValueError(f"--workers must be in 1..{MAX_WORKERS}, not {workers}")
    if workers == 1:
        return contextlib.nullcontext(None)
    return _process_pool(workers)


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
            probe(exec, f"import {__name__}")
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
        yield client.get_executor(pure=False)


@contextlib.contextmanager
def _process_pool(workers: int):
    """A spawn process pool whose workers never outlive the run: on an error or an interruption (Ctrl-C,
    SIGTERM, SIGHUP) they are killed at once (their unfinished robots are learned again by the rerun), and
    each exits by itself when the main process is gone (SIGKILL included)."""
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_start, initargs=(os.getpid(),))
    try:
        yield pool
    except BaseException:
        processes = list((getattr(pool, "_processes", None) or {}).values())  # CPython's pool keeps them here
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


def run_jobs(jobs: list[tuple[object, Callable, object]], executor: Executor | None,
             on_result: Callable[[object, object], None], progress: Callable[[int, int], None] | None = None) -> None:
    """Run every (key, function, task) job, all handed to the executor at once (in this process: one after
    another), and hand each result to `on_result(key, result)` as it comes; `progress(n, total)` after each."""
    queue, handed = list(reversed(jobs)), 0

    def result(key, value) -> None:
        nonlocal handed
        on_result(key, value)
        handed += 1
        if progress:
            progress(handed, len(jobs))
    keep_busy(lambda free: [queue.pop() for _ in range(min(free, len(queue)))], executor, result)


def keep_busy(ready: Callable[[int], list[tuple[object, Callable, object]]], executor: Executor | None,
              on_result: Callable[[object, object], None], per_worker: int | None = None) -> None:
    """The one loop that hands tasks to workers. Whenever fewer than `per_worker` x the executor's workers
    are in flight (None: no limit; in this process: one at a time), ask `ready(free)` for up to `free` more
    (key, function, task) jobs; hand each result to `on_result(key, result)` as it comes (in completion order),
    which may make more jobs ready; end when none is in flight and none is ready. On an error or an
    interruption the jobs not yet started are cancelled at once: what was handed over stays, and on an
    interruption the jobs that had finished are handed over too; a rerun does the rest."""
    in_flight: dict[Future, object] = {}
    try:
        while True:
            limit = 1 if executor is None else math.inf if per_worker is None else per_worker * capacity(executor)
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


def capacity(executor: Executor) -> int:
    """How many tasks `executor` runs at once: a pool's workers, or a Dask cluster's threads at the moment
    (its workers may come and go)."""
    client = getattr(executor, "_client", None)  # distributed's ClientExecutor keeps its Client here
    if client is not None:
        return max(1, sum(client.nthreads().values()))
    return getattr(executor, "_max_workers", None) or os.cpu_count() or 1  # concurrent.futures' pools


def batch_progress(log, label: str) -> Callable[[int, int], None] | None:
    """A progress(n, total) that logs `label` with an ETA every tenth of a batch of at least BATCH_PROGRESS
    jobs (the initial population takes hours at paper scale); None without a log."""
    if not log:
        return None
    started = time.perf_counter()

    def progress(n: int, total: int) -> None:
        if total >= BATCH_PROGRESS and n % (total // 10) == 0:
            seconds = time.perf_counter() - started
            log(f"  {label} {n}/{total}  {seconds:.1f} s  eta {format_duration(seconds / n * (total - n))}")
    return progress


# ### Storing and resuming

def save_individual(store: ResultsStore, learned: Learned) -> None:
    individual = learned.individual
    row = {"id": individual.id, "generation": individual.generation, "parent": individual.parent,
           "genotype": to_json(individual.genotype), "fitness": individual.fitness,
           "hinges": len(gene_ids(individual.genotype)), "parent_distance": individual.parent_distance,
           "parent_distance_authors": individual.parent_distance_authors}
    evaluations = [{"idx": i, "kind": s.kind, "params": s.x.tolist(), "fitness": s.fitness, "reason": s.reason}
                   for i, s in enumerate(individual.samples)]
    store.add_individual(row, evaluations, learned.seconds, learned.simulation_seconds, learned.trajectory)


def load_individual(store: ResultsStore, individual_id: int) -> Individual | None:
    """A stored individual with its samples, its genotype checked (StoreError naming the file if damaged)."""
    row = store.individual(individual_id)
    if row is None:
        return None
    genotype = stored_genotype(store, individual_id, row["genotype"])
    try:
        samples = tuple(Sample(np.array(e["params"], dtype=float), e["fitness"], e["kind"], e["reason"])
                        for e in store.evaluations(individual_id))
    except (TypeError, ValueError) as error:
        raise StoreError(f"{store.path}: individual {individual_id}'s evaluations are damaged ({error})") from None
    return Individual(row["id"], row["generation"], row["parent"], genotype, row["fitness"],
                      samples, row["parent_distance"], row["parent_distance_authors"])


def stored_genotype(store: ResultsStore, individual_id: int, text: str) -> Genotype:
    """genotype.from_json of a stored genotype (which checks it): StoreError naming the file and individual."""
    try:
        return from_json(text)
    except (TypeError, ValueError) as error:
        raise StoreError(f"{store.path}: individual {individual_id}'s genotype is damaged ({error})") from None


def resume(store: ResultsStore) -> tuple[list[Individual] | None, int]:
    """The population of the last complete generation and the next generation to run."""
    last = store.last_generation()
    if last is None:
        return None, 1
    return [load_individual(store, i) for i in store.population(last)], last + 1


def config_json(config: Config) -> str:
    return json.dumps(dataclasses.asdict(config), sort_keys=True)


class Progress:
    """Commits each finished generation and prints one line about it."""

    def __init__(self, config: Config, store: ResultsStore, log):
        self.config, self.store, self.log = config, store, log
        self.started = self.tick = time.perf_counter()
        self.simulated_before = self.store.simulation_seconds()
        self.generations_timed = 0

    def generation_done(self, generation: int, population: list[Individual]) -> None:
        now, simulated = time.perf_counter(), self.store.simulation_seconds()
        evaluations = self.store.own_evaluations()
        fitness = np.array([i.fitness for i in population])
        self.store.complete_generation(generation, [i.id for i in population], evaluations,
                                       float(fitness.max()), float(fitness.mean()),
                                       now - self.tick, simulated - self.simulated_before)
        seconds, self.tick, self.simulated_before = now - self.tick, now, simulated
        if generation == 0:
            self.started = now  # the ETA extrapolates offspring generations only
        else:
            self.generations_timed += 1
        remaining = self.config.generations - generation
        eta = (now - self.started) / self.generations_timed * remaining if self.generations_timed else float("nan")
        eta = 0.0 if remaining == 0 else eta
        if self.log:
            self.log(f"gen {generation}/{self.config.generations}  evals {evaluations}  best {fitness.max():.3f}"
                     f"  mean {fitness.mean():.3f}  {seconds:.1f} s/gen  eta {format_duration(eta)}")


def format_duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    hours, rest = divmod(int(round(seconds)), 3600)
    return f"{hours}h{rest // 60:02d}m" if hours else f"{rest // 60}m{rest % 60:02d}s"
