"""The paper's studies on stored runs (SPEC §11): learning delta and longer budget.

    python reproduce.py --study learning-delta --from runs/paper                  # 30 random controllers per genotype
    python reproduce.py --study learning-delta --from 'runs/paper/cpg-*.sqlite' --random 30 --workers 8
    python reproduce.py --study longer-budget --from runs/paper --robots 20 --iterations 500
    python analysis.py runs/paper --out results/paper                             # reads what the studies stored

Learning delta: every genotype that appears in a stored population gets `--random` uniformly random
controllers (default: as many as the run's budget, so that 30 BO samples meet the best of 30 random ones)
on its own body and terrain; analysis.py subtracts their best from the robot's learned fitness.
Longer budget (sine runs by default, `--controller` to change): `--robots` distinct genotypes drawn
uniformly from all individuals born in the run up to its last complete generation each get
`--iterations` uniformly random controllers and `--iterations` BO iterations from scratch
(evolution.learn, no first evaluation); analysis.py turns the two best-so-far curves into the scaled
improvement.

Where results go: beside each run file RUN.sqlite, a study file RUN.study.sqlite (database.STUDY_SCHEMA). The
run's own file is only ever opened read-only, so a study never changes a run's results (nor its
`deterministic_dump`), works on run files that are still being written or are read-only (in a writable folder), and is
removed by deleting one file. Every robot's samples are committed in one transaction, so an interrupted
study resumes where it stopped (rerun the same command) and gives the same numbers as an uninterrupted one.
One process at a time writes a study file (database's write lock); a run file left with a hot journal (its
run killed in a commit) is skipped with a line until its --resume has rolled it back.

Random numbers (SPEC §10): a study task draws from `evolution.stream` with keys no run uses:
learning delta of individual i born in generation g: stream(config, g, i, RANDOM_CONTROLLERS);
longer-budget robot k: its genotype choice from stream(config, STUDY_GENERATION, 0, CHOICE), its random
controllers from stream(config, STUDY_GENERATION, k, RANDOM_CONTROLLERS) and its BO from the LEARNING
stream of a LearningTask of generation STUDY_GENERATION, index k. Results do not depend on --workers.

Start reading at `run_study`, then `learning_delta` and `longer_budget`; workers run `random_search` and
evolution.learn. The command line (reproduce.py --study) is built from `STUDIES` and `PARAMETERS`.
"""
from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass

import numpy as np

from database import (ONE_GENERATION_SUFFIX, InterruptedCommit, OneGenerationStore, ResultsStore, StoreError,
                      StudyStore, check_not_being_written, study_path)
from evolution import (BIRTH, CHOICE, METHODS, PAPER, RANDOM_CONTROLLERS, STUDY_GENERATION, Config,
                       Individual, LearningTask, Sample, body_evaluator, config_json, initial_task, learn,
                       offspring_task, check_rules, stored_config, stored_genotype, stream)
from execution import batch_progress, run_jobs
from genotype import Genotype, from_json, gene_ids, mutate, to_json
from vocabulary import OK, UNSTABLE

# ### The studies' parameters (their command-line flags) with the paper's values

PARAMETERS = {  # None: the run's own value (resolved per run by `parameters_for`)
    "learning-delta": {"random": None},                   # paper: the best of 30 (= the budget) random controllers
    "longer-budget": {"robots": 20, "iterations": 500},   # paper: 20 genotypes per run, 500 + 500 evaluations
}
CONTROLLERS = {  # the runs a study takes by default (--controller): the paper's longer budget used the sine runs
    "learning-delta": "all",
    "longer-budget": "sine",
}
HELP = {
    "random": "learning-delta: random controllers per genotype (default: the run's budget)",
    "robots": "longer-budget: genotypes per run",
    "iterations": "longer-budget: random controllers and BO iterations per genotype",
}

RANDOM, BO = "random", "bo"  # the two searches of the longer-budget study (longer_samples.search)


# ### Work done in the workers

@dataclass(frozen=True)
class RandomSearch:
    """`n` uniformly random controllers of one body, from stream(config, generation, index, RANDOM_CONTROLLERS)."""
    config: Config
    generation: int
    index: int
    genotype: Genotype
    n: int


def random_search(task: RandomSearch) -> list[Sample]:
    """One Sample (kind RANDOM) per random controller; nothing for a body without hinges (SPEC §3)."""
    evaluate = body_evaluator(task.genotype, task.config)
    if evaluate is None:
        return []
    rng = stream(task.config, task.generation, task.index, RANDOM_CONTROLLERS)
    X = rng.random((task.n, 3 * len(gene_ids(task.genotype))))  # (n, D) uniform in [0, 1]
    return [Sample(x, episode.fitness, RANDOM, episode.reason) for x, episode in ((x, evaluate(x)) for x in X)]


def bo_search(config: Config, robot: int, genotype: Genotype, iterations: int) -> LearningTask:
    """BO from scratch with `iterations` evaluations: evolution.learn's loop with no first evaluation."""
    return LearningTask(dataclasses.replace(config, budget=iterations), robot, STUDY_GENERATION, robot, None,
                        genotype, first=())


# ### The studies: one function per study, each over one run

def learning_delta(config: Config, run: ResultsStore, study: StudyStore, asked: dict, executor, log) -> str:
    """Random controllers for every genotype in the run's stored populations, first-seen generation first
    (so that an interrupted study holds whole generations)."""
    if study.parameters("learning-delta", asked) is None:
        study.start("learning-delta", asked)
    done = study.random_done()
    first_seen = run.first_seen()
    jobs = []
    for i, _ in first_seen:
        if i not in done:
            row = run.individual(i)
            task = RandomSearch(config, row["generation"], i, stored_genotype(run, i, row["genotype"]), asked["random"])
            jobs.append((i, random_search, task))

    def store(i, samples):
        study.add_random(i, [(s.fitness, s.failed) for s in samples])
    run_jobs(jobs, executor, store, batch_progress(log, "genotypes done"))
    return f"{len(first_seen)} genotypes up to generation {run.last_generation()} ({len(done)} stored before)"


def longer_budget(config: Config, run: ResultsStore, study: StudyStore, asked: dict, executor, log) -> str:
    """`robots` distinct genotypes born in the run, each searched randomly and by BO from scratch."""
    parameters = study.parameters("longer-budget", asked)
    if parameters is None:
        last = run.last_generation()
        if last is None:
            return "no complete generation yet: skipped"
        parameters = {**asked, "generation": last}
        study.start("longer-budget", parameters, choose_robots(config, run, last, asked["robots"]))
    chosen, done, iterations = study.longer_robots(), study.longer_done(), parameters["iterations"]
    jobs = []
    for robot, i in chosen.items():
        genotype = stored_genotype(run, i, run.individual(i)["genotype"])
        if (robot, BO) not in done:
            jobs.append(((robot, BO), learn, bo_search(config, robot, genotype, iterations)))
        if (robot, RANDOM) not in done:
            jobs.append(((robot, RANDOM), random_search,
                         RandomSearch(config, STUDY_GENERATION, robot, genotype, iterations)))
    jobs.sort(key=lambda job: job[0][1] != BO)  # the slow BO searches first, so that the last jobs are short

    def store(key, result):
        robot, search = key
        samples = result if search == RANDOM else result.individual.samples
        study.add_longer(robot, search, [(s.x, s.fitness, s.failed) for s in samples])
    run_jobs(jobs, executor, store, batch_progress(log, "searches done"))
    return (f"{len(chosen)} robots born up to generation {parameters['generation']}, {iterations} random + {iterations} BO "
            f"evaluations each ({len(done)} of {2 * len(chosen)} searches stored before)")


def choose_robots(config: Config, run: ResultsStore, generation: int, robots: int) -> list[tuple[int, int]]:
    """(robot, individual) rows: `robots` distinct genotypes, uniformly without replacement, among the
    individuals born up to `generation` that learned (bodies with physical hinges); of identical genotypes
    (an offspring may equal its parent's) the first born stands for all."""
    learned = run.learned_individuals()
    distinct = {}
    for i, genotype in run.genotypes_born(generation):
        if i in learned:
            distinct.setdefault(genotype, i)
    candidates = sorted(distinct.values())
    rng = stream(config, STUDY_GENERATION, 0, CHOICE)
    picked = rng.choice(candidates, size=min(robots, len(candidates)), replace=False)
    return [(robot, int(i)) for robot, i in enumerate(picked)]


STUDIES = {  # --study NAME -> the function that runs it on one run; its parameters are stored under NAME
    "learning-delta": learning_delta,
    "longer-budget": longer_budget,
}  # the physics-fidelity study compares settings, not stored runs: python bench.py physics


# ### Running a study on a set of run files

def run_study(study: str, paths: list[str], asked: dict, executor=None, log=None, controller: str = "all") -> None:
    """Run `study` with parameters `asked` (PARAMETERS[study]'s keys; None = the run's own value) on every
    run file of `controller` (or all), one after the other, each robot's work committed as it finishes.
    Every file is checked before any work is done."""
    chosen = [(path, config) for path, config in ((p, check_run(p, study, asked)) for p in paths)
              if controller in ("all", config.controller)]
    if log and len(chosen) < len(paths):
        log(f"{study}: {len(paths) - len(chosen)} of {len(paths)} runs are not {controller} runs: skipped")
    for path, config in chosen:
        started = time.perf_counter()
        with ResultsStore.open(path) as run, StudyStore.open_for(path, run.config()) as store:
            line = STUDIES[study](config, run, store, parameters_for(asked, config), executor, log)
        if log:
            log(f"{study} {os.path.basename(path)}: {line} in {time.perf_counter() - started:.1f} s")


def check_run(path: str, study: str, asked: dict) -> Config:
    """The run's Config, after checking that the run file and its study file (if any) can take the study.
    ValueError when the run's configuration refuses the study's parameters."""
    with ResultsStore.open(path) as run:
        stored, rules = run.config(), run.rules()
    check_rules(path, rules, "a study would mix the two")
    try:
        config = stored_config(stored)
    except ValueError as error:
        raise StoreError(f"{path}: its config is not one this code can run ({error})") from None
    if "iterations" in asked:
        try:
            dataclasses.replace(config, budget=asked["iterations"])
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from None
    check_not_being_written(study_path(path))  # by another study process
    if os.path.exists(study_path(path)):
        try:
            store = StudyStore.open(study_path(path))
        except InterruptedCommit:  # a study killed in a commit: this command is its writer, so it rolls it back
            store = StudyStore.open_for(path, stored)
        with store:
            store.check(stored)
            store.parameters(study, parameters_for(asked, config))
    return config


def parameters_for(asked: dict, config: Config) -> dict:
    """The study's parameters for one run: `random` None becomes the run's budget."""
    return {name: (config.budget if name == "random" and value is None else value) for name, value in asked.items()}


# ### One generation (SPEC §8, §11): the paper's mechanism on one machine, paired by offspring
# N random initial bodies learn from scratch exactly as generation 0 of a run does (evolution.initial_task:
# the birth and learning streams of generation 0, index k); each gets one offspring by the paper's mutation
# (stream(config, 1, k, BIRTH)); the same offspring genotype then learns three times, under none, inherit
# and reevaluate (evolution.offspring_task), all three with the learning stream of (generation 1, index k),
# so that the method is the only difference; and the best of `budget` uniformly random controllers on it
# (stream(config, 1, k, RANDOM_CONTROLLERS)) is the learning delta's baseline. The study's Config has
# method "none": learn() never reads the method (inheritance is in the task), and the streams key on it.

ONE_GENERATION = "one-generation"
PARENT, RANDOM_BASELINE = "parent", "random"  # robots.learner besides the three METHODS


def one_generation_config(controller: str, terrain: str, acquisition: str, duration: float, seed: int) -> Config:
    """The paper's Config for the study's robots (ValueError for values it refuses)."""
    return dataclasses.replace(PAPER, controller=controller, terrain=terrain, method="none", seed=seed,
                               duration=duration, acquisition=acquisition)


def one_generation_path(out: str, config: Config) -> str:
    name = f"{config.controller}-{config.terrain}-{config.acquisition}-{config.duration:g}s-seed{config.seed}"
    return os.path.join(out, name + ONE_GENERATION_SUFFIX)


def open_one_generation(path: str, config: Config, meta: dict[str, str]) -> OneGenerationStore:
    """The study's file: created with `meta`, or reopened when it was made with the same Config and rules."""
    store, _ = OneGenerationStore.open_or_create(path, meta)
    with store.closed_on_error():
        check_rules(path, store.rules(), "move it away to start afresh")
        if store.config() != json.loads(config_json(config)):
            raise StoreError(f"{path} was made with other settings or rules: move it away to start afresh")
    return store


def one_generation(config: Config, bodies: int, store: OneGenerationStore, executor=None, log=None) -> str:
    """Learn what is missing of bodies 0..bodies-1: parents first, then each offspring's four searches."""
    done = store.done()
    parents = [((k, PARENT), learn, initial_task(config, k)) for k in range(bodies) if (k, PARENT) not in done]
    run_jobs(parents, executor, lambda key, learned: store.add_robot(*robot_row(key, learned.individual)),
             batch_progress(log, "parents learned"))
    jobs, offspring = [], {}
    for k in range(bodies):
        parent = stored_parent(store, k)
        genotype = offspring[k] = mutate(parent.genotype, stream(config, 1, k, BIRTH), config.controller)
        for method in METHODS:
            if (k, method) not in done:
                jobs.append(((k, method), learn, offspring_task(parent, genotype, method, config, 1, k, bodies + k)))
        if (k, RANDOM_BASELINE) not in done:
            jobs.append(((k, RANDOM_BASELINE), random_search, RandomSearch(config, 1, k, genotype, config.budget)))

    def stored(key, result) -> None:
        if key[1] == RANDOM_BASELINE:
            result = Individual(bodies + key[0], 1, key[0], offspring[key[0]],
                                max((s.fitness for s in result), default=0.0), tuple(result))
        else:
            result = result.individual
        store.add_robot(*robot_row(key, result))
    run_jobs(jobs, executor, stored, batch_progress(log, "offspring searches done"))
    return f"{bodies} bodies ({len(done)} of {5 * bodies} searches stored before)"


def robot_row(key: tuple[int, str], individual: Individual) -> tuple[dict, list[dict]]:
    """The robots row and samples rows of one learner of body key[0]."""
    body, learner = key
    row = {"body": body, "learner": learner, "genotype": to_json(individual.genotype), "fitness": individual.fitness,
           "hinges": len(gene_ids(individual.genotype)), "parent_distance": individual.parent_distance,
           "parent_distance_authors": individual.parent_distance_authors}
    samples = [{"idx": i, "kind": s.kind, "params": s.x.tolist(), "fitness": s.fitness, "failed": s.failed}
               for i, s in enumerate(individual.samples)]
    return row, samples


def stored_parent(store: OneGenerationStore, body: int) -> Individual:
    row = store.robot(body, PARENT)
    samples = tuple(Sample(np.array(s["params"], dtype=float), s["fitness"], s["kind"], UNSTABLE if s["failed"] else OK)
                    for s in store.samples(body, PARENT))
    return Individual(body, 0, None, from_json(row["genotype"]), row["fitness"], samples)
