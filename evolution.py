"""Evolution with learning: the experiment of the paper (SPEC §8 inheritance, §9 evolution, §10 seeds).

Start reading at `evolution`, one run's steady-state loop: select parents by tournament, make one
offspring each, let every offspring learn its controller, remove the oldest; it stores every robot and
commits every generation. Then `make_offspring`, where the three inheritance methods differ, and `learn`,
the per-robot Bayesian-optimisation loop that workers run. `Config` holds the numbers of the experiment's
loop (the robot's, the GP's and the genotype's constants live in their own modules); `PRESETS` has the
paper's and a quick one. `stream` is the one place random generators come from. Where robots learn (a
pool, a cluster, a grid of runs on one pool) is execution.py's business, not this module's.
"""
from __future__ import annotations

import numeric_platform  # noqa: F401  before numpy: pins the numeric platform (a no-op once numpy is loaded)

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import numpy as np

from controllers import (N_PARAMS, PAPER_DURATION, PHYSICS, SAMPLE_PERIOD, episode_targets, hinge_params,
                         n_control_calls, valid_duration)
from database import ResultsStore, StoreError
from genotype import (Genotype, develop, from_json, gene_ids, mutate, params_vector, random_genotype, search_dimension,
                      to_json, top_down_distance, tree_edit_distance)
from gp import ACQUISITIONS, INHERITED_NOISE, OWN_NOISE, BayesianOptimizer
from terrains import TERRAINS
from vocabulary import INHERITED, OK, OWN, REEVALUATED, UNSTABLE

if TYPE_CHECKING:
    from simulation import Episode

CONTROLLERS = ("sine", "cpg")  # the order of these tuples (and of TERRAINS) is part of every run's seed
METHODS = ("none", "inherit", "reevaluate")  # (stream): append, never reorder


### Configuration

# Bounds of the numbers a run takes: Config refuses anything outside (before any file is made), and
# reproduce.py --help states them. Beyond them a run cannot work (a negative seed has no numpy SeedSequence)
# or would not end on any machine (the GP's cost grows with the cube of its points: up to 2 x budget).
MAX_SEED = 2**63 - 1       # seed and run: 0..MAX_SEED (SeedSequence needs non-negative; SQLite's INTEGER)
MAX_POPULATION = 100_000   # population, offspring (≤ population) and tournament (paper: 200, 20, 5)
MAX_GENERATIONS = 100_000  # paper: 500
MAX_BUDGET = 2_000         # evaluations per robot (paper: 30); also a study's --iterations and --random
MAX_DURATION = 3600.0      # s simulated per evaluation (paper: 30)
LIMITS = {  # field: (lowest, highest) allowed
    "seed": (0, MAX_SEED), "run": (0, MAX_SEED), "population": (1, MAX_POPULATION),
    "offspring": (1, MAX_POPULATION), "generations": (0, MAX_GENERATIONS), "budget": (1, MAX_BUDGET),
    "tournament": (1, MAX_POPULATION), "reevaluated": (1, MAX_BUDGET),
}
MAX_RUNS = 10_000  # repetitions of each cell in one command: reproduce.py --runs, bench.py grid --runs (paper: 20)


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
    duration: float = field(default=PAPER_DURATION, metadata={"help": "simulated seconds per evaluation (paper: 30)"})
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
# remove kept) and their CPG (SPEC §6); 4: the authors' simulator (their four height-field terrains, their
# frame: the robot and the field under Revolve2's 180° yaw, fitness along world +y, Revolve2's order of bodies,
# its spawn box, the fork's sine brain's arithmetic) and their BodyDeveloper (SPEC §1, §3-§5).
RULES_VERSION = 4

FIELD_TYPE = {"int": int, "float": float, "str": str}  # Config's annotations (strings here) -> their type


def stored_config(stored: dict, needed: tuple[str, ...] = ()) -> Config:
    """The Config a results file's configuration describes (a field it lacks takes Config's default, unless it is
    `needed`): ValueError for a field that is missing, of the wrong type (an int is a float too), unknown or out
    of range."""
    for f in dataclasses.fields(Config):
        if f.name not in stored:
            if f.name in needed:
                raise ValueError(f"its configuration has no {f.name}")
            continue
        value, kind = stored[f.name], FIELD_TYPE[f.type]
        if isinstance(value, bool) or not isinstance(value, (int, float) if kind is float else kind):
            raise ValueError(f"its configuration's {f.name} is {value!r}, not of type {f.type}")
    unknown = sorted(set(stored) - {f.name for f in dataclasses.fields(Config)})
    if unknown:
        raise ValueError(f"its configuration has fields this code does not know: {', '.join(unknown)}")
    return Config(**stored)


PAPER = Config()
PRESETS = {
    "paper": PAPER,  # SPEC §9: 306 000 evaluations per run
    "quick": dataclasses.replace(PAPER, population=10, offspring=5, generations=4, budget=10, duration=6.0),
}


### Random streams (SPEC §10): one per (run seed, generation, index, purpose)
# Every purpose of the package, the studies' included, is here, so that no two share a stream.

SELECTION, BIRTH, LEARNING = 0, 1, 2  # the experiment: a generation's tournaments, an offspring, a learner
RANDOM_CONTROLLERS = 100  # studies: uniformly random controllers of one body
CHOICE = 101              # studies: which stored genotypes the longer-budget study takes
STUDY_GENERATION = 10**6  # studies: robots made for a study draw as if born in this generation, which no run reaches


def stream(config: Config, generation: int, index: int, purpose: int) -> np.random.Generator:
    """The generator of one offspring's birth, one robot's learning, or one generation's selection.
    Each run of the grid (controller, terrain, method, repetition) has a seed of its own, so that the
    runs compared by the Mann–Whitney tests are independent samples."""
    run_seed = [config.seed, CONTROLLERS.index(config.controller), TERRAINS.index(config.terrain),
                METHODS.index(config.method), config.run]
    return np.random.default_rng([*run_seed, generation, index, purpose])


### The experiment (SPEC §9): one run, generation by generation

def say(line: str) -> None:
    """The default log of a run: one line, flushed (a SLURM log or `> file` gets each line as it comes)."""
    print(line, flush=True)


def learn_here(tasks: list[LearningTask], keep: Callable[[Learned], None]) -> None:
    """Learn each robot in this process, one after another, keeping each as it is learned."""
    for task in tasks:
        keep(learn(task))


def evolution(config: Config, store: ResultsStore, learn_all: LearnAll = learn_here, log=say) -> list[Individual]:
    """One run (or its resumption), generation by generation, and the one writer of its store; returns the last
    population. `learn_all(tasks, keep)` learns the robots of a generation and hands each Learned to `keep` as
    it comes, in any order: in this process by default; execution.py's on a pool, a cluster, or a grid's
    shared pool (where the runs' loops take turns)."""
    population, start = resume(store)
    progress = Progress(config, store, log)
    if population is None:  # generation 0: the initial random population, each robot learning
        tasks = [initial_task(config, i) for i in range(config.population)]
        population = learned(tasks, store, learn_all, progress)
        complete_generation(store, 0, population, progress)
    for generation in range(start, config.generations + 1):
        rng = stream(config, generation, 0, SELECTION)
        parents = [tournament(population, rng, config.tournament) for _ in range(config.offspring)]
        first_id = config.population + (generation - 1) * config.offspring
        tasks = [make_offspring(p, config, generation, j, first_id + j) for j, p in enumerate(parents)]
        offspring = learned(tasks, store, learn_all, progress)
        population = survivors(population + offspring, config.offspring)
        complete_generation(store, generation, population, progress)
    return population


def learned(tasks: list[LearningTask], store: ResultsStore, learn_all: LearnAll,
            progress: Progress) -> list[Individual]:
    """The individuals of `tasks`, in their order: those already in the store (from an interrupted run) are
    read back, the others learned (largest bodies first, so that the last to finish are short ones) and
    stored as each comes."""
    done = {}
    for task in tasks:
        stored = load_individual(store, task.id)
        if stored is not None:
            if to_json(stored.genotype) != to_json(task.genotype):
                raise StoreError(f"{store.path}: stored individual {task.id} is not the one this code makes "
                                 f"(made by another version?): cannot resume it")
            done[task.id] = stored

    def keep(result: Learned) -> None:
        save_individual(store, result)
        progress.stored(result)
        done[result.individual.id] = result.individual
    pending = sorted((t for t in tasks if t.id not in done), key=lambda t: -develop(t.genotype).n_modules)
    if pending:
        learn_all(pending, keep)
    return [done[task.id] for task in tasks]


### Selection and replacement (SPEC §9)

def tournament(population: list[Individual], rng: np.random.Generator, size: int) -> Individual:
    """`size` contestants drawn with replacement; the fittest wins (the first drawn among equals)."""
    contestants = [population[i] for i in rng.integers(len(population), size=size)]
    return max(contestants, key=lambda individual: individual.fitness)


def survivors(individuals: list[Individual], n_removed: int) -> list[Individual]:
    """Remove the `n_removed` oldest; among the same age the less fit go first."""
    oldest_first = sorted(individuals, key=lambda i: (i.generation, i.fitness, i.id))
    return sorted(oldest_first[n_removed:], key=lambda i: i.id)


### Making offspring (SPEC §5, §8): where the three methods differ

def remap(x: np.ndarray, parent: Genotype, offspring: Genotype) -> np.ndarray:
    """A parent's sample in the offspring's parameter space: removed hinges' parameters are dropped,
    new hinges take the offspring genotype's values (SPEC §8)."""
    parent_rows = {gene: row for row, gene in enumerate(gene_ids(parent))}
    X, own = x.reshape(-1, N_PARAMS), params_vector(offspring).reshape(-1, N_PARAMS)  # (hinges, 3)
    rows = [X[parent_rows[g]] if g in parent_rows else own[i] for i, g in enumerate(gene_ids(offspring))]
    return np.concatenate(rows) if rows else np.empty(0)


def initial_task(config: Config, index: int) -> LearningTask:
    """Initial robots learn from scratch; evaluation 1 is their random genotype controller."""
    genotype = random_genotype(stream(config, 0, index, BIRTH))
    return LearningTask(config, index, 0, index, None, genotype, first=(params_vector(genotype),))


def make_offspring(parent: Individual, config: Config, generation: int, index: int, id: int) -> LearningTask:
    """Mutate the parent (controller, then body) and hand over its samples as the method says."""
    genotype, _ = mutate(parent.genotype, stream(config, generation, index, BIRTH), config.controller)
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


### Learning one robot's controller (SPEC §7–8): runs in a worker

def learn(task: LearningTask) -> Learned:
    """Bayesian optimisation of one body's controller with a budget of `config.budget` evaluations."""
    start = time.perf_counter()
    config, genotype = task.config, task.genotype
    evaluate = body_evaluator(genotype, config)
    samples, simulation_seconds, best = [], 0.0, None
    if evaluate is not None:  # a body without hinges scores 0 and spends nothing (SPEC §3)
        samples = list(task.prior)
        bo = BayesianOptimizer(search_dimension(genotype), stream(config, task.generation, task.index, LEARNING),
                               config.acquisition)
        for sample in task.prior:
            bo.tell(sample.x, sample.fitness, noise=INHERITED_NOISE)
        for i in range(config.budget):
            given = i < len(task.first)  # the genotype's own controller, or one of the parent's best
            x = task.first[i] if given else bo.ask()
            tick = time.perf_counter()
            episode = evaluate(x)
            simulation_seconds += time.perf_counter() - tick
            bo.tell(x, episode.fitness, noise=OWN_NOISE)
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
    # simulation (MuJoCo) is imported where a body is simulated, not with this module: so analysis.py reads
    # stored configurations (CONTROLLERS, stored_config) without loading MuJoCo
    from simulation import compile_robot, run_episode
    body = develop(genotype)
    if not body.hinges:
        return None
    robot = compile_robot(body.tree, config.terrain, config.physics)  # once per body, reset per episode
    return lambda x: run_episode(robot, controller_targets(genotype, body, x, config), config.duration)


def controller_targets(genotype: Genotype, body, x: np.ndarray, config: Config) -> np.ndarray:
    """The whole episode's (control calls, physical hinges) targets of parameters x (3·hinges,), gene_ids order."""
    params = hinge_params(x, gene_ids(genotype), [hinge.gene for hinge in body.hinges])  # (H, 3): mirrored share
    return episode_targets(config.controller, params, body, genotype.alternating, n_control_calls(config.duration))


### Individuals and their samples

@dataclass(frozen=True)
class Sample:
    x: np.ndarray  # (3·hinges,) controller parameters in [0, 1], in gene_ids order
    fitness: float
    kind: str      # OWN, REEVALUATED or INHERITED
    reason: str = OK  # why the episode scored what it scored (vocabulary.REASONS)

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


def best_own_sample(samples) -> int:
    """Index of the highest-fitness own or reevaluated sample (the earliest among equals)."""
    own = [i for i, s in enumerate(samples) if s.kind != INHERITED]
    return max(own, key=lambda i: (samples[i].fitness, -i))


def best_controller(individual: Individual) -> np.ndarray:
    """The controller its fitness was measured with: the best own sample's x, or the genotype's own
    controller if it has no own sample (a hinge-less body, never evaluated)."""
    samples = individual.samples
    return samples[best_own_sample(samples)].x if individual.own_samples else params_vector(individual.genotype)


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


LearnAll = Callable[[list[LearningTask], Callable[[Learned], None]], None]  # learn_all(tasks, keep): see evolution


### Storing and resuming (bookkeeping, not the paper's method)

def individual_rows(individual: Individual) -> tuple[dict, list[dict]]:
    """What is stored of a learned robot, in a run's file and in a one-generation study's: its row (genotype,
    fitness, hinges, distances to its parent) and one row per sample, in registration order."""
    row = {"genotype": to_json(individual.genotype), "fitness": individual.fitness,
           "hinges": len(gene_ids(individual.genotype)), "parent_distance": individual.parent_distance,
           "parent_distance_authors": individual.parent_distance_authors}
    samples = [{"idx": i, "kind": s.kind, "params": s.x.tolist(), "fitness": s.fitness, "reason": s.reason,
                "failed": s.failed} for i, s in enumerate(individual.samples)]
    return row, samples


def save_individual(store: ResultsStore, learned: Learned) -> None:
    individual = learned.individual
    row, evaluations = individual_rows(individual)
    store.add_individual({"id": individual.id, "generation": individual.generation, "parent": individual.parent,
                          **row}, evaluations, learned.seconds, learned.simulation_seconds, learned.trajectory)


def load_individual(store: ResultsStore, individual_id: int) -> Individual | None:
    """A stored individual with its samples, its genotype checked (StoreError naming the file if damaged)."""
    row = store.individual(individual_id)
    if row is None:
        return None
    genotype = stored_genotype(store, individual_id, row["genotype"])
    try:
        samples = stored_samples(store.evaluations(individual_id))
    except (TypeError, ValueError) as error:
        raise StoreError(f"{store.path}: individual {individual_id}'s evaluations are damaged ({error})") from None
    return Individual(row["id"], row["generation"], row["parent"], genotype, row["fitness"],
                      samples, row["parent_distance"], row["parent_distance_authors"])


def stored_samples(rows: list[dict]) -> tuple[Sample, ...]:
    """The Samples of stored sample rows (individual_rows' samples, as a store reads them back)."""
    return tuple(Sample(np.array(r["params"], dtype=float), r["fitness"], r["kind"], r["reason"]) for r in rows)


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


def new_meta(config: Config, command: str) -> dict[str, str]:
    """The meta rows a new file made for `config` starts with: its configuration, rules, package versions
    (and numeric platform) and command line."""
    return {"config": config_json(config), "rules": str(RULES_VERSION),
            "versions": json.dumps(numeric_platform.versions()), "command": command}


def check_rules(path: str, rules: int, why: str) -> None:
    """StoreError unless the file at `path` was made under this code's RULES_VERSION; `why`: what mixing the
    two would do."""
    if rules != RULES_VERSION:
        raise StoreError(f"{path} was made under rules version {rules}, this code runs {RULES_VERSION} "
                         f"(evolution.RULES_VERSION): {why}")


def complete_generation(store: ResultsStore, generation: int, population: list[Individual],
                        progress: Progress) -> None:
    """Commit a finished generation (its population and summary) and print its line."""
    fitness = np.array([i.fitness for i in population])
    seconds, simulated = progress.lap()
    store.complete_generation(generation, [i.id for i in population], progress.evaluations,
                              float(fitness.max()), float(fitness.mean()), seconds, simulated)
    progress.line(generation, fitness, store.best_and_born(generation)[0], seconds)


class Progress:
    """A run's totals, carried on from its store (a resumed run's) as robots are stored, and its one line per
    generation."""

    def __init__(self, config: Config, store: ResultsStore, log):
        self.config, self.log = config, log
        self.evaluations = store.own_evaluations()  # own evaluations stored (inherited priors are not run)
        self.simulated = self.simulated_before = store.simulation_seconds()  # s inside the simulator
        self.started = self.tick = time.perf_counter()
        self.generations_timed = 0

    def stored(self, learned: Learned) -> None:
        self.evaluations += len(learned.individual.own_samples)
        self.simulated += learned.simulation_seconds

    def lap(self) -> tuple[float, float]:
        """The generation's wall seconds and its seconds inside the simulator."""
        now = time.perf_counter()
        timing = now - self.tick, self.simulated - self.simulated_before
        self.tick, self.simulated_before = now, self.simulated
        return timing

    def line(self, generation: int, fitness: np.ndarray, best: float, seconds: float) -> None:
        """gen G/N, own evaluations so far, the best fitness so far (the paper's measure, as the summary table's),
        the population's mean, the generation's wall time and the run's ETA."""
        now = self.tick
        if generation == 0:
            self.started = now  # the ETA extrapolates offspring generations only
        else:
            self.generations_timed += 1
        remaining = self.config.generations - generation
        eta = (now - self.started) / self.generations_timed * remaining if self.generations_timed else float("nan")
        eta = 0.0 if remaining == 0 else eta
        if self.log:
            self.log(f"gen {generation}/{self.config.generations}  evals {self.evaluations}  best so far "
                     f"{best:.3f} m  pop. mean {fitness.mean():.3f} m  {seconds:.1f} s/gen  eta {format_duration(eta)}")


def format_duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    hours, rest = divmod(int(round(seconds)), 3600)
    return f"{hours}h{rest // 60:02d}m" if hours else f"{rest // 60}m{rest % 60:02d}s"


if __name__ == "__main__":  # run by mistake: say what to run instead (exit 2, as for any misuse)
    import sys
    print("evolution.py is a module of the package, not a command: "
          "run python reproduce.py (or analysis.py, bench.py, locomotion.py; each with --help)", file=sys.stderr)
    sys.exit(2)
