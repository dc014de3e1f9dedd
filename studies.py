"""The paper's studies on stored runs (SPEC §11): learning delta and longer budget.

    python reproduce.py --study learning-delta --from runs/paper                  # 30 random controllers per genotype
    python reproduce.py --study learning-delta --from 'runs/paper/cpg-*.sqlite' --random 30 --workers 8
    python reproduce.py --study longer-budget --from runs/paper --robots 20 --iterations 500
    python analysis.py runs/paper --out results/paper                             # reads what the studies stored

Learning delta: every genotype that appears in a stored population gets `--random` uniformly random
controllers on its own body and terrain; analysis.py subtracts their best from the robot's learned fitness.
Longer budget: `--robots` genotypes drawn from each run's last stored population each get `--iterations`
uniformly random controllers and `--iterations` BO iterations from scratch (evolution.learn, no first
evaluation); analysis.py turns the two best-so-far curves into the scaled improvement.

Where results go: beside each run file RUN.sqlite, a study file RUN.study.sqlite (`STUDY_SCHEMA`). The
run's own file is only ever opened read-only, so a study never changes a run's results (nor its
`deterministic_dump`), works on run files that are still being written or are read-only (in a writable folder), and is
removed by deleting one file. Every robot's samples are committed in one transaction, so an interrupted
study resumes where it stopped (rerun the same command) and gives the same numbers as an uninterrupted one.

Random numbers (SPEC §10): a study task draws from `evolution.stream` with keys no run uses:
learning delta of individual i born in generation g: stream(config, g, i, RANDOM_CONTROLLERS);
longer-budget robot k: its genotype choice from stream(config, STUDY_GENERATION, 0, CHOICE), its random
controllers from stream(config, STUDY_GENERATION, k, RANDOM_CONTROLLERS) and its BO from the LEARNING
stream of a LearningTask of generation STUDY_GENERATION, index k. Results do not depend on --workers.

Start reading at `main`, then `learning_delta` and `longer_budget`; workers run `random_search` and
evolution.learn. The physics-fidelity study (issue 8) is `python bench.py physics`.
"""
from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import os
import sqlite3
import sys
import time
from concurrent.futures import as_completed
from dataclasses import dataclass

import numpy as np

from database import ResultsStore, StoreError
from database import transaction  # one transaction helper for both kinds of file
from evolution import INHERITED, Config, LearningTask, body_evaluator, format_duration, learn, stream
from genotype import Genotype, from_json, gene_ids
from reproduce import Parser, UsageError, executor_for, one_line_error

# ### Seeds and sizes

RANDOM_CONTROLLERS = 100  # stream purpose: uniformly random controllers of one body (evolution uses 0..2)
CHOICE = 101              # stream purpose: which stored genotypes the longer-budget study takes
STUDY_GENERATION = 10**6  # longer-budget robots draw as if born in this generation, which no run reaches

DEFAULT_RANDOM = 30       # paper: learning delta against the best of 30 random controllers
DEFAULT_ROBOTS = 20       # paper: 20 genotypes per run
DEFAULT_ITERATIONS = 500  # paper: 500 random controllers and 500 BO iterations each

RANDOM, BO = "random", "bo"  # the two searches of the longer-budget study (longer_samples.search)


# ### The study file beside each run

STUDY_SUFFIX = ".study.sqlite"
STUDY_APPLICATION_ID = 0x52424F53  # "RBOS": marks a file as a study file of this package
STUDY_SCHEMA_VERSION = 1

STUDY_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);   -- run_config; each study's parameters
CREATE TABLE random_robots (           -- learning delta: one row per genotype, committed with its samples
    individual INTEGER PRIMARY KEY,    -- id in the run's individuals table
    best REAL NOT NULL                 -- best of the random controllers (0 for a body without hinges)
);
CREATE TABLE random_samples (          -- params: row idx of stream(config, generation, individual,
    individual INTEGER NOT NULL,       --   RANDOM_CONTROLLERS).random((random, 3 * hinges)), not stored
    idx INTEGER NOT NULL,
    fitness REAL NOT NULL,
    failed INTEGER NOT NULL,
    PRIMARY KEY (individual, idx)
);
CREATE TABLE longer_robots (           -- longer budget: the chosen genotypes, committed with the parameters
    robot INTEGER PRIMARY KEY,         -- 0..robots-1
    individual INTEGER NOT NULL        -- id in the run's individuals table
);
CREATE TABLE longer_samples (          -- one search of one robot is committed in one transaction
    robot INTEGER NOT NULL,
    search TEXT NOT NULL,              -- random | bo
    idx INTEGER NOT NULL,              -- evaluation order, 0..iterations-1
    params TEXT NOT NULL,              -- JSON list of 3*hinges numbers in [0, 1], genotype.gene_ids order
    fitness REAL NOT NULL,
    failed INTEGER NOT NULL,
    PRIMARY KEY (robot, search, idx)
);
"""


def study_path(run_path: str) -> str:
    """RUN.sqlite -> RUN.study.sqlite"""
    return run_path[:-len(".sqlite")] + STUDY_SUFFIX


def results_files(patterns: list[str]) -> list[str]:
    """Run files named by folders, files or globs (study files beside them are skipped), sorted, unique."""
    found = []
    for pattern in patterns:
        if os.path.isdir(pattern):
            matches = glob.glob(os.path.join(pattern, "*.sqlite"))
        else:
            matches = glob.glob(pattern) or [pattern]  # a missing file is reported by whoever opens it
        found += [m for m in matches if not m.endswith(STUDY_SUFFIX)]
    unique = {os.path.realpath(p): p for p in sorted(found)}
    return sorted(unique.values())


class StudyStore:
    """One run's study file. `open_for(run_path, run_config)` creates it or checks it belongs to the run."""

    def __init__(self, path: str, db: sqlite3.Connection):
        self.path, self.db = path, db

    @classmethod
    def open_for(cls, run_path: str, run_config: dict) -> "StudyStore":
        path = study_path(run_path)
        new = not os.path.exists(path)
        try:
            db = sqlite3.connect(path, isolation_level=None)
            if new:
                db.executescript(f"BEGIN; {STUDY_SCHEMA} PRAGMA application_id = {STUDY_APPLICATION_ID};"
                                 f" PRAGMA user_version = {STUDY_SCHEMA_VERSION}; COMMIT;")
                db.execute("INSERT INTO meta VALUES ('run_config', ?)", (json.dumps(run_config, sort_keys=True),))
        except sqlite3.Error as error:
            raise StoreError(f"{path}: cannot open as SQLite ({error})") from None
        store = cls(path, db)
        store.check(run_config)
        return store

    @classmethod
    def open(cls, path: str) -> "StudyStore":
        """Read-only."""
        try:
            db = sqlite3.connect(f"file:{os.path.abspath(path)}?mode=ro", uri=True, isolation_level=None)
            store = cls(path, db)
            store.check(None)
        except sqlite3.Error as error:
            raise StoreError(f"{path}: not a readable study file ({error})") from None
        return store

    def check(self, run_config: dict | None) -> None:
        application_id = self.db.execute("PRAGMA application_id").fetchone()[0]
        version = self.db.execute("PRAGMA user_version").fetchone()[0]
        if application_id != STUDY_APPLICATION_ID or version != STUDY_SCHEMA_VERSION:
            raise StoreError(f"{self.path}: not a study file of this package (schema {STUDY_SCHEMA_VERSION})")
        if run_config is not None and json.loads(self.meta()["run_config"]) != run_config:
            raise StoreError(f"{self.path} belongs to another run than {self.path[:-len(STUDY_SUFFIX)]}.sqlite: "
                             f"move it away to start the study afresh")

    def close(self) -> None:
        self.db.close()

    def meta(self) -> dict[str, str]:
        return dict(self.db.execute("SELECT key, value FROM meta"))

    def parameters(self, study: str, asked: dict) -> dict | None:
        """The parameters the study was started with (None: not started). Resuming with other parameters
        would mix two studies in one file: refused."""
        stored = self.meta().get(study)
        if stored is None:
            return None
        stored = json.loads(stored)
        differ = [f"--{k} {stored[k]} (asked {v})" for k, v in asked.items() if stored.get(k) != v]
        if differ:
            raise StoreError(f"{self.path}: {study} was started with {', '.join(differ)}: repeat those flags, "
                             f"or delete the file to start afresh")
        return stored

    def start(self, study: str, parameters: dict, longer_robots: list[tuple[int, int]] = ()) -> None:
        with transaction(self.db):
            self.db.execute("INSERT INTO meta VALUES (?, ?)", (study, json.dumps(parameters, sort_keys=True)))
            self.db.executemany("INSERT INTO longer_robots VALUES (?, ?)", longer_robots)

    # ### Learning delta

    def random_done(self) -> set[int]:
        return {i for (i,) in self.db.execute("SELECT individual FROM random_robots")}

    def add_random(self, individual: int, episodes: list[tuple[float, bool]]) -> None:
        with transaction(self.db):
            self.db.execute("INSERT INTO random_robots VALUES (?, ?)",
                            (individual, max((f for f, _ in episodes), default=0.0)))
            self.db.executemany("INSERT INTO random_samples VALUES (?, ?, ?, ?)",
                                [(individual, k, f, int(failed)) for k, (f, failed) in enumerate(episodes)])

    def random_best(self) -> dict[int, float]:
        return dict(self.db.execute("SELECT individual, best FROM random_robots"))

    # ### Longer budget

    def longer_robots(self) -> dict[int, int]:
        return dict(self.db.execute("SELECT robot, individual FROM longer_robots ORDER BY robot"))

    def longer_done(self) -> set[tuple[int, str]]:
        return set(self.db.execute("SELECT DISTINCT robot, search FROM longer_samples"))

    def add_longer(self, robot: int, search: str, samples: list[tuple[np.ndarray, float, bool]]) -> None:
        with transaction(self.db):
            self.db.executemany("INSERT INTO longer_samples VALUES (?, ?, ?, ?, ?, ?)",
                                [(robot, search, k, json.dumps(x.tolist()), f, int(failed))
                                 for k, (x, f, failed) in enumerate(samples)])

    def longer_fitness(self) -> dict[tuple[int, str], np.ndarray]:
        """(robot, search) -> fitness in evaluation order, for every search stored."""
        curves: dict[tuple[int, str], list[float]] = {}
        for robot, search, fitness in self.db.execute(
                "SELECT robot, search, fitness FROM longer_samples ORDER BY robot, search, idx"):
            curves.setdefault((robot, search), []).append(fitness)
        return {key: np.array(values) for key, values in curves.items()}


# ### Work done in the workers

@dataclass(frozen=True)
class RandomSearch:
    """`n` uniformly random controllers of one body, from stream(config, generation, index, RANDOM_CONTROLLERS)."""
    config: Config
    generation: int
    index: int
    genotype: Genotype
    n: int


def random_search(task: RandomSearch) -> list[tuple[np.ndarray, float, bool]]:
    """(x, fitness, failed) per random controller; nothing for a body without hinges (SPEC §3)."""
    evaluate = body_evaluator(task.genotype, task.config)
    if evaluate is None:
        return []
    rng = stream(task.config, task.generation, task.index, RANDOM_CONTROLLERS)
    X = rng.random((task.n, 3 * len(gene_ids(task.genotype))))  # (n, D) uniform in [0, 1]
    results = []
    for x in X:
        episode = evaluate(x)
        results.append((x, episode.fitness, episode.failed))
    return results


def bo_search(config: Config, robot: int, genotype: Genotype, iterations: int) -> LearningTask:
    """BO from scratch with `iterations` evaluations: evolution.learn's loop with no first evaluation."""
    return LearningTask(dataclasses.replace(config, budget=iterations), robot, STUDY_GENERATION, robot, None,
                        genotype, first=())


def learned_samples(learned) -> list[tuple[np.ndarray, float, bool]]:
    return [(s.x, s.fitness, s.failed) for s in learned.individual.samples]


def run_all(jobs: list[tuple[object, callable, object]], executor, store_result, log) -> None:
    """Run every (key, function, task) job, in the executor when there is one; store each result as it comes.
    On an interruption the jobs not yet started are cancelled: what is stored stays, a rerun does the rest."""
    futures = {}
    try:
        if executor is None:
            results = ((key, function(task)) for key, function, task in jobs)
        else:
            futures = {executor.submit(function, task): key for key, function, task in jobs}
            results = ((futures[future], future.result()) for future in as_completed(futures))
        started, every = time.perf_counter(), max(1, len(jobs) // 10)
        for n, (key, result) in enumerate(results, 1):
            store_result(key, result)
            if log and len(jobs) >= 20 and n % every == 0:
                seconds = time.perf_counter() - started
                log(f"  {n}/{len(jobs)} done  {seconds:.1f} s  eta {format_duration(seconds / n * (len(jobs) - n))}")
    except BaseException:
        for future in futures:
            future.cancel()
        raise


# ### The studies: one function per study, each over one run

def learning_delta(config: Config, run: ResultsStore, study: StudyStore, asked: dict, executor, log) -> str:
    """Random controllers for every genotype in the run's stored populations, first-seen generation first
    (so that an interrupted study holds whole generations)."""
    if study.parameters("learning-delta", asked) is None:
        study.start("learning-delta", asked)
    done = study.random_done()
    first_seen = run.db.execute(
        "SELECT individual, MIN(generation) FROM populations GROUP BY individual ORDER BY 2, 1").fetchall()
    jobs = []
    for i, _ in first_seen:
        if i not in done:
            row = run.individual(i)
            task = RandomSearch(config, row["generation"], i, from_json(row["genotype"]), asked["random"])
            jobs.append((i, random_search, task))

    def store(i, samples):
        study.add_random(i, [(fitness, failed) for _, fitness, failed in samples])
    run_all(jobs, executor, store, log)
    return f"{len(first_seen)} genotypes up to generation {run.last_generation()} ({len(done)} stored before)"


def longer_budget(config: Config, run: ResultsStore, study: StudyStore, asked: dict, executor, log) -> str:
    """`robots` genotypes of the last stored population, each searched randomly and by BO from scratch."""
    dataclasses.replace(config, budget=asked["iterations"])  # ValueError if the run's Config refuses that budget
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
        genotype = from_json(run.individual(i)["genotype"])
        if (robot, BO) not in done:
            jobs.append(((robot, BO), learn, bo_search(config, robot, genotype, iterations)))
        if (robot, RANDOM) not in done:
            jobs.append(((robot, RANDOM), random_search,
                         RandomSearch(config, STUDY_GENERATION, robot, genotype, iterations)))
    jobs.sort(key=lambda job: job[0][1] != BO)  # the slow BO searches first, so that the last jobs are short

    def store(key, result):
        robot, search = key
        study.add_longer(robot, search, result if search == RANDOM else learned_samples(result))
    run_all(jobs, executor, store, log)
    return (f"{len(chosen)} robots of generation {parameters['generation']}, {iterations} random + {iterations} BO "
            f"evaluations each ({len(done)} of {2 * len(chosen)} searches stored before)")


def choose_robots(config: Config, run: ResultsStore, generation: int, robots: int) -> list[tuple[int, int]]:
    """(robot, individual) rows: `robots` members of the population that learned (bodies with physical
    hinges), uniformly without replacement."""
    learned = {i for (i,) in run.db.execute(
        "SELECT DISTINCT individual FROM evaluations WHERE kind != ?", (INHERITED,))}
    members = [i for i in run.population(generation) if i in learned]
    rng = stream(config, STUDY_GENERATION, 0, CHOICE)
    picked = rng.choice(members, size=min(robots, len(members)), replace=False)
    return [(robot, int(i)) for robot, i in enumerate(picked)]


STUDIES = {  # --study NAME -> the function that runs it on one run; its parameters are stored under NAME
    "learning-delta": learning_delta,
    "longer-budget": longer_budget,
}  # the physics-fidelity study compares settings, not stored runs: python bench.py physics
FLAGS = {"learning-delta": ("random",), "longer-budget": ("robots", "iterations")}  # each study's parameters


# ### Command line

def parser() -> Parser:
    p = Parser(prog="python reproduce.py --study", description=__doc__,
               formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--study", required=True, choices=tuple(STUDIES))
    p.add_argument("--from", dest="paths", nargs="+", required=True, metavar="DIR_OR_GLOB",
                   help="run files: folders, files or quoted globs")
    p.add_argument("--random", type=int, default=None, metavar="K",
                   help=f"learning-delta: random controllers per genotype (paper: {DEFAULT_RANDOM})")
    p.add_argument("--robots", type=int, default=None, metavar="N",
                   help=f"longer-budget: genotypes per run (paper: {DEFAULT_ROBOTS})")
    p.add_argument("--iterations", type=int, default=None, metavar="N",
                   help=f"longer-budget: random controllers and BO iterations per genotype (paper: "
                        f"{DEFAULT_ITERATIONS})")
    p.add_argument("--workers", type=int, default=os.cpu_count(), metavar="N",
                   help=f"evaluation processes (default: all {os.cpu_count()} cores); results do not depend on it")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the evaluations on this Dask scheduler instead (needs the extra 'distributed')")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def parse(argv: list[str]):
    args = parser().parse_args(argv)
    for name in ("random", "robots", "iterations"):
        if getattr(args, name) is not None and name not in FLAGS.get(args.study, ()):
            raise UsageError(f"--{name} does not apply to --study {args.study}")
    defaults = {"random": DEFAULT_RANDOM, "robots": DEFAULT_ROBOTS, "iterations": DEFAULT_ITERATIONS}
    for name, default in defaults.items():
        value = default if getattr(args, name) is None else getattr(args, name)
        if value < 1:
            raise UsageError(f"--{name} must be at least 1, not {value}")
        setattr(args, name, value)
    return args


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = parse(argv)
        asked = {name: getattr(args, name) for name in FLAGS[args.study]}
        paths = results_files(args.paths)
        if not paths:
            raise UsageError(f"no results files in {' '.join(args.paths)}")
        configs = [check_run(path, args.study, asked) for path in paths]  # all, before any work
        log = None if args.quiet else (lambda line: print(line, flush=True))
        with executor_for(args) as executor:
            for path, config in zip(paths, configs):
                started = time.perf_counter()
                run = ResultsStore.open(path)
                study = StudyStore.open_for(path, run.config())
                try:
                    line = STUDIES[args.study](config, run, study, asked, executor, log)
                except ValueError as error:  # e.g. a budget the run's Config refuses
                    raise UsageError(f"{path}: {error}") from None
                finally:
                    study.close()
                    run.close()
                if log:
                    log(f"{args.study} {os.path.basename(path)}: {line} in {time.perf_counter() - started:.1f} s")
        return 0
    except (UsageError, StoreError, OSError) as error:  # OSError: e.g. a run folder that is not writable
        return one_line_error("reproduce.py --study", error)
    except KeyboardInterrupt:
        print("reproduce.py --study: interrupted; every finished robot is stored: rerun the same command",
              file=sys.stderr)
        return 130


def check_run(path: str, study: str, asked: dict) -> Config:
    """The run's Config, after checking that the run file and its study file (if any) can take the study."""
    run = ResultsStore.open(path)
    stored = run.config()
    run.close()
    try:
        config = Config(**stored)
    except (TypeError, ValueError) as error:
        raise StoreError(f"{path}: its config is not one this code can run ({error})") from None
    if os.path.exists(study_path(path)):
        store = StudyStore.open(study_path(path))
        try:
            store.check(stored)
            store.parameters(study, asked)
        finally:
            store.close()
    return config


if __name__ == "__main__":
    sys.exit(main())
