"""The paper's studies on stored runs (SPEC §11): learning delta and longer budget; and the one-generation
study, which makes its own robots: the paper's mechanism in the EA's first offspring generation.

    python reproduce.py --study learning-delta --from runs/paper                  # 30 random controllers per genotype
    python reproduce.py --study learning-delta --from 'runs/paper/cpg-*.sqlite' --random 30 --workers 8
    python reproduce.py --study longer-budget --from runs/paper --robots 20 --iterations 500
    python reproduce.py --study one-generation --pool 50 --offspring 100 --duration 30   # sine, flat, authors
    python reproduce.py --study longer-budget --from runs/paper --iterations 1000 --restart   # afresh, other flags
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
`deterministic_dump`), works on run files that are still being written or are read-only (in a writable folder). The
file holds both studies: `--restart` removes one study's rows (and says how many) and starts it afresh, leaving the
other study's rows as they are; deleting the file removes both. Every robot's samples are committed in one transaction, so an interrupted
study resumes where it stopped (rerun the same command) and gives the same numbers as an uninterrupted one.
One process at a time writes a study file (database's write lock); a run file left with a hot journal (its
run killed in a commit) is skipped with a line until its --resume has rolled it back.

Random numbers (SPEC §10): a study task draws from `evolution.stream` with keys no run uses:
learning delta of individual i born in generation g: stream(config, g, i, RANDOM_CONTROLLERS);
longer-budget robot k: its genotype choice from stream(config, STUDY_GENERATION, 0, CHOICE), its random
controllers from stream(config, STUDY_GENERATION, k, RANDOM_CONTROLLERS) and its BO from the LEARNING
stream of a LearningTask of generation STUDY_GENERATION, index k. Results do not depend on --workers.

Start reading at `run_study`, then `learning_delta` and `longer_budget`; workers run `random_search` and
evolution.learn. The one-generation study (its own file, its own section below) starts at `one_generation`.
The command line (reproduce.py --study) is built from `STUDIES` and `PARAMETERS`.
"""
from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass

from database import (ONE_GENERATION_SUFFIX, InterruptedCommit, NotStarted, OneGenerationStore, ResultsStore,
                      StoreError, StudyStore, check_not_being_written, study_path)
from evolution import (BIRTH, CHOICE, METHODS, PAPER, RANDOM_CONTROLLERS, RULES_VERSION, SELECTION, STUDY_GENERATION,
                       Config, Individual, LearningTask, Sample, body_evaluator, check_rules, config_json,
                       individual_rows, initial_task, learn, offspring_task, stored_config, stored_genotype, stored_samples,
                       stream, tournament)
from execution import batch_progress, run_jobs
from genotype import (Genotype, from_json, gene_ids, mutate, search_dimension, to_json, top_down_distance,
                      tree_edit_distance)
from gp import ACQUISITIONS
from numeric_platform import versions

### The studies' parameters (their command-line flags) with the paper's values

PARAMETERS = {  # None: the run's own value (resolved per run by `parameters_for`)
    "learning-delta": {"random": None},                   # paper: the best of 30 (= the budget) random controllers
    "longer-budget": {"robots": 20, "iterations": 500},   # paper: 20 genotypes per run, 500 + 500 evaluations
}
RUNS_CONTROLLER = {  # the runs a study takes by default (--controller): the paper's longer budget used the sine runs
    "learning-delta": "all",
    "longer-budget": "sine",
}
HELP = {
    "random": "learning-delta: random controllers per genotype (default: the run's budget)",
    "robots": "longer-budget: genotypes per run",
    "iterations": "longer-budget: random controllers and BO iterations per genotype",
}

RANDOM, BO = "random", "bo"  # the two searches of the longer-budget study (longer_samples.search)


### Work done in the workers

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
    X = rng.random((task.n, search_dimension(task.genotype)))  # (n, D) uniform in [0, 1]
    return [Sample(x, episode.fitness, RANDOM, episode.reason) for x, episode in ((x, evaluate(x)) for x in X)]


def search_config(config: Config, iterations: int) -> Config:
    """The run's Config with a budget of `iterations` for a search from scratch: nothing is reevaluated, so
    --reevaluated is capped at the budget (the streams do not key on it). ValueError for a budget it refuses."""
    return dataclasses.replace(config, budget=iterations, reevaluated=min(config.reevaluated, iterations))


def bo_search(config: Config, robot: int, genotype: Genotype, iterations: int) -> LearningTask:
    """BO from scratch with `iterations` evaluations: evolution.learn's loop with no first evaluation."""
    return LearningTask(search_config(config, iterations), robot, STUDY_GENERATION, robot, None, genotype, first=())


### The studies: one function per study, each over one run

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
        study.add_random(i, [(s.fitness, s.reason) for s in samples])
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
        study.add_longer(robot, search, [(s.x, s.fitness, s.reason) for s in samples])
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


### Running a study on a set of run files

def run_study(study: str, paths: list[str], asked: dict, executor=None, log=None, controller: str = "all",
              allow_version_change: bool = False) -> None:
    """Run `study` with parameters `asked` (PARAMETERS[study]'s keys; None = the run's own value) on every
    run file of `controller` (or all), one after the other, each robot's work committed as it finishes.
    Every file is checked before any work is done; a study file last written with other versions
    (numeric_platform.versions) is continued only with `allow_version_change` (recorded in it)."""
    chosen = [(path, config) for path, config in
              ((p, check_run(p, study, asked, allow_version_change=allow_version_change)) for p in paths)
              if controller in ("all", config.controller)]
    if log and len(chosen) < len(paths):
        log(f"{study}: {len(paths) - len(chosen)} of {len(paths)} runs are not {controller} runs: skipped")
    for path, config in chosen:
        started = time.perf_counter()
        with ResultsStore.open(path) as run, \
                StudyStore.open_for(path, run.config(), versions(), allow_version_change) as store:
            line = STUDIES[study](config, run, store, parameters_for(asked, config), executor, log)
        if log:
            log(f"{study} {os.path.basename(path)}: {line} in {time.perf_counter() - started:.1f} s")


def check_run(path: str, study: str, asked: dict, restart: bool = False, allow_version_change: bool = False) -> Config:
    """The run's Config, after checking that the run file and its study file (if any) can take the study
    (`restart`: whatever parameters the study was started with, since restart_study removes it first; the
    study file's versions: see run_study). ValueError when the run's configuration refuses the study's
    parameters."""
    with ResultsStore.open(path) as run:
        stored, rules = run.config(), run.rules()
    check_rules(path, rules, "a study would mix the two")
    try:
        config = stored_config(stored)
    except ValueError as error:
        raise StoreError(f"{path}: its config is not one this code can run ({error})") from None
    if "iterations" in asked:
        try:
            search_config(config, asked["iterations"])
        except ValueError as error:
            raise ValueError(f"{path}: --iterations {asked['iterations']}: {error}") from None
    check_not_being_written(study_path(path))  # by another study process
    if os.path.exists(study_path(path)):
        try:
            store = StudyStore.open(study_path(path))
        except (InterruptedCommit, NotStarted):  # killed in a commit (or in its creation): this command is its
            # writer, so it rolls it back (or makes it afresh)
            store = StudyStore.open_for(path, stored, versions(), allow_version_change)
        with store:
            store.check(stored)
            store.version_change(versions(), allow_version_change)  # refused here, before any work; recorded later
            if not restart:
                store.parameters(study, parameters_for(asked, config))
    return config


def restart_study(study: str, paths: list[str], allow_version_change: bool = False) -> str:
    """Remove `study`'s rows from the study file beside each run of `paths` (each file in one transaction; the
    other study's rows are kept), so that run_study starts it afresh: the line that says what was removed.
    All files are cleared before any work, so an interrupted restart resumes with the same command without
    --restart."""
    files, robots, evaluations, started = 0, 0, 0, {}
    for path in paths:
        if not os.path.exists(study_path(path)):
            continue
        with ResultsStore.open(path) as run, \
                StudyStore.open_for(path, run.config(), versions(), allow_version_change) as store:
            removed = store.clear(study)
        if removed["parameters"] is not None:
            files += 1
            robots += sum(n for table, n in removed.items() if table.endswith("_robots"))
            evaluations += sum(n for table, n in removed.items() if table.endswith("_samples"))
            shown = " ".join(f"--{k} {v}" for k, v in sorted(removed["parameters"].items()) if k in PARAMETERS[study])
            started.setdefault(shown, path)
    kept = " and ".join(s for s in STUDIES if s != study)
    if not files:
        return f"--restart: no {study} rows to remove beside the {len(paths)} runs: starting it"
    return (f"--restart: removed the {study} rows of {files} study files ({robots} robots, {evaluations} evaluations; "
            f"started with {' or '.join(started)}); their {kept} rows are kept")


def parameters_for(asked: dict, config: Config) -> dict:
    """The study's parameters for one run: `random` None becomes the run's budget."""
    return {name: (config.budget if name == "random" and value is None else value) for name, value in asked.items()}


### One generation (SPEC §8, §9, §11): the EA's first offspring generation, each offspring learned four ways
# A pool of P random initial bodies learns from scratch exactly as generation 0 of a run with population P
# does (evolution.initial_task: the birth and learning streams of generation 0, index k). Offspring j draws its
# parent by the EA's tournament over the pool (size 5, with replacement, SPEC §9): the j-th tournament drawn
# from stream(config, 1, 0, SELECTION), so that the first M parents do not depend on M; it gets one mutation
# from stream(config, 1, j, BIRTH). For j < P that is offspring j of generation 1 of a run with population P
# (method none). The same offspring genotype then learns three times, under none, inherit and reevaluate
# (evolution.offspring_task), all three with the learning stream of (generation 1, index j), so that the method
# is the only difference; and the best of `budget` uniformly random controllers on it
# (stream(config, 1, j, RANDOM_CONTROLLERS)) is the learning delta's baseline. The study's Config is the run's
# (method "none": learn() never reads the method, inheritance is in the task, and the streams key on it), with
# population = P, generations = 1 and offspring = 1 (a placeholder: M is not a setting, so that a larger
# --offspring extends the same study; M may exceed P). No stream keys on the acquisition, so the studies of the
# two learners (same other settings) have the same pool bodies and the same tournament and mutation draws; their
# parents differ only where the pool's fitness ranks differently, and where offspring j has the same parent
# under both its random baseline is the same (copied from the other learner's file when it is there).

ONE_GENERATION = "one-generation"
PARENT, RANDOM_BASELINE = "parent", "random"  # robots.learner besides the three METHODS: a pool body, a baseline
POOL, OFFSPRING = 50, 150  # --pool and --offspring defaults (paper's population 200: tournament pressure does not
                           # depend on the pool's size; M = 150 as pre-registered for the study on the authors'
                           # simulator, docs/one-generation-study.md)


def one_generation_config(controller: str, terrain: str, acquisition: str, duration: float, seed: int, pool: int,
                          budget: int) -> Config:
    """The study's Config (ValueError for values it refuses)."""
    config = dataclasses.replace(PAPER, controller=controller, terrain=terrain, method="none", seed=seed,
                                 duration=duration, acquisition=acquisition, population=pool, generations=1,
                                 offspring=1, budget=budget)
    if budget < config.reevaluated:
        raise ValueError(f"--budget {budget} is smaller than the {config.reevaluated} parent samples that method "
                         f"reevaluate re-runs within the budget (every offspring of this study also learns under "
                         f"reevaluate): use --budget {config.reevaluated} or more")
    return config


PLANNED_OFFSPRING = "planned_offspring"  # meta row: the study's planned M, the largest --offspring it was given;
# analysis.py says "interim, n of M" until offspring 0..M−1 all have their four searches


def one_generation_path(out: str, config: Config) -> str:
    """OUT/CONTROLLER-TERRAIN-ACQUISITION-DURs-budgetB-poolP-seedS.onegen.sqlite: another P is another study."""
    name = (f"{config.controller}-{config.terrain}-{config.acquisition}-{config.duration:g}s-budget{config.budget}"
            f"-pool{config.population}-seed{config.seed}")
    return os.path.join(out, name + ONE_GENERATION_SUFFIX)


def open_one_generation(path: str, config: Config, meta: dict[str, str],
                        allow_version_change: bool = False) -> OneGenerationStore:
    """The study's file: created with `meta`, or reopened when it was made with the same Config and rules and
    last written with this process's versions (numeric_platform.versions; or `allow_version_change`: the
    change recorded in it)."""
    store, created = OneGenerationStore.open_or_create(path, meta)
    with store.closed_on_error():
        check_rules(path, store.rules(), "move it away to start afresh")
        if store.config() != json.loads(config_json(config)):
            raise StoreError(f"{path} was made with other settings or rules: move it away to start afresh")
        if not created:
            store.write_meta(store.version_change(versions(), allow_version_change))
    return store


@dataclass(frozen=True)
class Offspring:
    """Offspring j of the study: its parent (a pool body, the j-th tournament's winner) and its genotype."""
    index: int
    parent: Individual
    genotype: Genotype


def draw_offspring(config: Config, pool: list[Individual], n: int) -> list[Offspring]:
    """The first `n` offspring: tournament j (the EA's, evolution.tournament) picks the parent, one mutation."""
    rng = stream(config, 1, 0, SELECTION)
    parents = [tournament(pool, rng, config.tournament) for _ in range(n)]
    return [Offspring(j, parent, mutate(parent.genotype, stream(config, 1, j, BIRTH), config.controller)[0])
            for j, parent in enumerate(parents)]


def one_generation(config: Config, offspring: int, store: OneGenerationStore, executor=None, log=None) -> str:
    """Learn what is missing: the pool first (the tournaments need its fitness), then each offspring's four
    searches (a random baseline already made by the other learner's study beside it is copied)."""
    pool_size, stored_before = config.population, store.done()
    planned = max(offspring, int(store.meta().get(PLANNED_OFFSPRING, 0)))  # M of the plan: the largest asked
    store.write_meta({PLANNED_OFFSPRING: str(planned)})
    done = {(j, learner) for j, learner in stored_before if learner == PARENT or j < offspring}  # what is asked
    beyond = len(stored_before) - len(done)  # searches of offspring M.. of a larger --offspring before: kept
    if log:
        log(f"  {len(done)} of the {pool_size + 4 * offspring} searches stored (pool, then 4 per offspring): "
            f"learning the others" + (f" ({beyond} of offspring {offspring}.. kept)" if beyond else ""))
    jobs = [((k, PARENT), learn, initial_task(config, k)) for k in range(pool_size) if (k, PARENT) not in done]
    run_jobs(jobs, executor, lambda key, learned: store.add_robot(*robot_row(key, learned.individual)),
             batch_progress(log, "pool bodies learned"))
    children = draw_offspring(config, [stored_parent(store, k) for k in range(pool_size)], offspring)
    for child in children:
        check_stored_offspring(store, child)
    copied = copy_baselines(config, store, [c for c in children if (c.index, RANDOM_BASELINE) not in done])
    jobs = []
    for child in children:
        j, id = child.index, pool_size + child.index
        for method in METHODS:
            if (j, method) not in done:
                task = offspring_task(child.parent, child.genotype, method, config, 1, j, id)
                jobs.append(((j, method), learn, task))
        if (j, RANDOM_BASELINE) not in done | copied:
            task = RandomSearch(config, 1, j, child.genotype, config.budget)
            jobs.append(((j, RANDOM_BASELINE), random_search, task))

    def stored(key, result) -> None:
        child = children[key[0]]
        if key[1] == RANDOM_BASELINE:
            result = baseline_individual(config, child, result)
        else:
            result = result.individual
        store.add_robot(*robot_row(key, result))
    run_jobs(jobs, executor, stored, batch_progress(log, "offspring searches done"))
    hingeless = sum(1 for c in children if not gene_ids(c.genotype))
    return (f"pool {pool_size}, {offspring} offspring ({hingeless} without hinges: fitness 0 in every arm); "
            f"{len(done)} of {pool_size + 4 * offspring} searches stored before"
            + (f" ({beyond} of offspring {offspring}.. kept)" if beyond else "")
            + (f", {len(copied)} random baselines copied from the other learner's study" if copied else ""))


def baseline_individual(config: Config, child: Offspring, samples: list[Sample]) -> Individual:
    """The random baseline of `child` as an Individual: fitness = the best random controller (0 without any)."""
    return Individual(config.population + child.index, 1, child.parent.id, child.genotype,
                      max((s.fitness for s in samples), default=0.0), tuple(samples),
                      tree_edit_distance(child.parent.genotype, child.genotype),
                      top_down_distance(child.parent.genotype, child.genotype))


def check_stored_offspring(store: OneGenerationStore, child: Offspring) -> None:
    """StoreError if offspring j is stored with another parent or genotype than this code draws."""
    for learner in (*METHODS, RANDOM_BASELINE):
        row = store.robot(child.index, learner)
        if row is not None and (row["parent"], row["genotype"]) != (child.parent.id, to_json(child.genotype)):
            raise StoreError(f"{store.path}: stored offspring {child.index} ({learner}) is not the one this code "
                             f"makes (made by another version?): cannot extend it")


def copy_baselines(config: Config, store: OneGenerationStore, children: list[Offspring]) -> set[tuple[int, str]]:
    """Copy into `store` the random baselines that a study of another learner (same other settings, beside it)
    holds for the same offspring (same parent, same genotype): the same stream on the same body gives the same
    episodes (a test checks). Returns the (offspring, RANDOM_BASELINE) keys copied."""
    copied = set()
    for acquisition in ACQUISITIONS:
        other = dataclasses.replace(config, acquisition=acquisition)
        path = one_generation_path(os.path.dirname(store.path), other)
        if acquisition == config.acquisition or not os.path.exists(path):
            continue
        try:
            source = OneGenerationStore.open(path)
        except StoreError:  # interrupted in a commit, damaged, ...: its baselines are made again
            continue
        with source:
            if source.config() != json.loads(config_json(other)) or source.rules() != RULES_VERSION:
                continue
            for child in children:
                key = (child.index, RANDOM_BASELINE)
                row = source.robot(*key)
                if key in copied or row is None or (row["parent"], row["genotype"]) != (child.parent.id,
                                                                                     to_json(child.genotype)):
                    continue
                store.add_robot(row, source.samples(*key))
                copied.add(key)
    return copied


def robot_row(key: tuple[int, str], individual: Individual) -> tuple[dict, list[dict]]:
    """The robots row and samples rows of one learner of robot key[0] (a pool body or an offspring)."""
    body, learner = key
    row, samples = individual_rows(individual)
    return {"body": body, "learner": learner, "parent": individual.parent, **row}, samples


def stored_parent(store: OneGenerationStore, body: int) -> Individual:
    """Pool body `body` as generation 0 of a run holds it (id = body)."""
    row = store.robot(body, PARENT)
    return Individual(body, 0, None, from_json(row["genotype"]), row["fitness"],
                      stored_samples(store.samples(body, PARENT)))


if __name__ == "__main__":  # run by mistake: say what to run instead (exit 2, as for any misuse)
    import sys
    print("studies.py is a module of the package, not a command: "
          "run python reproduce.py --study NAME (python reproduce.py --study NAME --help)", file=sys.stderr)
    sys.exit(2)
