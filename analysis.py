"""The paper's analyses of stored runs (SPEC §11) as CSV tables, and its figures.

    python analysis.py runs/paper --out results/paper                           # every table below
    python analysis.py 'cluster/*/sine-*.sqlite' --out results/sine --generation 250 --plots
    python analysis.py runs/quick --out runs/quick/stats --plots --format pdf    # figures as PDF

Reads results files (database.py) named by folders, files or quoted globs, read-only, and the study files
that `python reproduce.py --study ...` (studies.py) wrote beside them. A run is analysed up to generation
`--generation` (default: the generations it was configured with, 500 in the paper) or its last complete
generation if it has not got that far; incomplete runs, missing runs (a cell without a run index that other
cells have), runs interrupted during a commit (a hot journal: their --resume repairs them; this only reads) and
unfinished studies are listed on stdout. Empty, foreign or damaged input, the same run twice, or runs
made with different settings (`physics`, budget, population, ...: anything but controller, terrain, method,
run, seed, generations) stop with a one-line error, exit code 2. Start reading at `main`.

Tables (CSV, one header row, floats in full precision, `nan` where undefined). A cell is (controller,
terrain, method), a panel is (controller, terrain).

runs.csv: one row per run
    controller, terrain, method, run, seed, physics; generations (configured), last_generation (last complete
    one stored), generation (analysed: min(--generation or generations, last_generation)), complete (1 if
    last_generation = generations); best_fitness (max fitness of the individuals born up to `generation`),
    individuals (how many were born up to it), evaluations (own evaluations spent up to it); path
summary.csv: one row per cell, statistics of best_fitness over its runs
    controller, terrain, method, n, median, q1, q3 (25th and 75th percentiles, linear), min, max, mean, std
    (sample standard deviation, ddof 1; nan for one run)
comparisons.csv: one row per pair of methods in a panel (method_a before method_b in evolution.METHODS)
    controller, terrain, method_a, method_b, n_a, n_b, median_a, median_b;
    U (Mann-Whitney U statistic of method_a), p (two-sided, scipy.stats.mannwhitneyu's default: exact when a
    sample has at most 8 runs and there are no ties, else normal approximation with continuity correction),
    stars (the paper's: * p < 0.05, ** p < 0.01, *** p < 0.001, ns otherwise);
    p_holm (Holm-Bonferroni over the pairs of the panel: the family is the 3 pairwise tests of one
    (controller, terrain), fewer when a method is missing), stars_holm (the same thresholds on p_holm);
    A12 (Vargha-Delaney effect size: P(a > b) + P(a = b) / 2 for a run a of method_a and b of method_b),
    magnitude (of |A12 - 0.5|, symmetric: negligible for A12 in (0.44, 0.56), small within (0.36, 0.64),
    medium within (0.29, 0.71), large beyond);
    note ("fewer than 5 runs per method: effect sizes unreliable" when n_a or n_b < 5, else empty)
fitness_runs.csv: one row per run and generation 0..`generation`, of its population's fitness
    controller, terrain, method, run, generation, robots (population members), best, mean, median (of the
    members' fitness)
fitness.csv: one row per cell and generation, over its runs that have that generation
    controller, terrain, method, generation, runs; best_mean, best_q1, best_q3 (mean across runs of
    fitness_runs.csv's best, and its 25th and 75th percentiles across runs, linear); mean_mean, mean_q1,
    mean_q3 (the same of mean); median_mean, median_q1, median_q3 (the same of median)
learning_delta_runs.csv: one row per run and generation (needs --study learning-delta)
    controller, terrain, method, run, generation, robots (population members), delta (population mean of
    fitness - best of the study's random controllers on the same body)
learning_delta.csv: one row per cell and generation, over runs
    controller, terrain, method, generation, runs, mean, std (sample standard deviation, ddof 1)
longer_budget.csv: one row per cell and iteration t (needs --study longer-budget), and rows with controller
    and terrain `all` pooling every robot of a method
    controller, terrain, method, iteration (1..iterations), robots, mean, q25, q75 of the scaled improvement
    (BO best-so-far(t) - random best-so-far(t)) / best of all 2 x iterations evaluations, divided as the
    authors divide also when that best is negative (robots whose best is exactly 0 are left out and counted
    on stdout)
parent_distance.csv: one row per cell and distance, summed over runs (offspring born up to `generation`)
    controller, terrain, method, distance (to the parent: 0, 1, 2, 3, 4, 5+); offspring and fitter (offspring
    with fitness > their parent's) at that Zhang-Shasha tree edit distance (unit costs); offspring_authors and
    fitter_authors at that distance of the authors' top-down measure (a deleted or inserted subtree costs its
    size; the paper's figure); offspring_alive, fitter_alive, offspring_authors_alive, fitter_authors_alive:
    the same four counts weighted as the authors' figure counts, an offspring once per generation 0..`generation`
    it is a population member in, when its parent is among the population members of that generation or of
    the 10 before it (AUTHORS_WINDOW)

locomotion.csv: one row per run (--locomotion: replays each run's best robot, one episode per run)
    controller, terrain, method, run, individual (the fittest born up to `generation`, lowest id among equals),
    fitness, label (locomotion.classify: rolling, swimming, walking, worm or other), and the features it is
    made from (analysed_s, speed_m_s, core_rev, core_ground, ground_modules, contact_switch_hz, elongation,
    lateral_sway_m, fell_off: locomotion.py's docstring defines each)
reasons.csv: one row per cell, over the own evaluations of the individuals born up to `generation` in its runs
    controller, terrain, method, evaluations (how many), ok, fell, outlier, unstable (the share of evaluations
    that scored for that reason: ok = a displacement was scored; fell = the core fell off the terrain, 0;
    outlier = more than one outlier step, 0; unstable = the physics failed, 0)
one_generation.csv: one row per offspring of the one-generation study (`python reproduce.py --study
one-generation`; its *.onegen.sqlite files are read from the same folders and globs), bodies whose five
searches are all stored
    controller, terrain, acquisition, duration, seed, body; parent_fitness (the random initial body's learned
    fitness), distance (Zhang-Shasha tree edit distance of the offspring to the parent), distance_authors (the
    authors' top-down distance), parent_hinges, offspring_hinges; none, inherit, reevaluate (the offspring's
    fitness learned under each method), random (best of `budget` uniformly random controllers on it)
one_generation_summary.csv: per study (controller, terrain, acquisition, duration) and parent distance split
    (all, or Zhang-Shasha distance 0, 1, 2, 3+), two kinds of rows; each is about the paired values b - a
    controller, terrain, acquisition, duration, distance; comparison (paired difference: a and b are two
    methods, b - a their fitness difference on the same offspring; learning delta: a = random, b a method,
    b - a = fitness - random best), a, b, n (offspring), median (of b - a), ci_low, ci_high (bootstrap 95 %
    interval of the median: 10 000 resamples of the offspring, percentiles 2.5 and 97.5, seed 0), p
    (two-sided Wilcoxon signed-rank test of b - a, scipy.stats.wilcoxon's default; nan when every difference
    is 0 or n < 2)

Figures (--plots, needs matplotlib; --format png, pdf or svg): performance.png (boxplots per panel with the
paper's stars), fitness.png (mean across runs of the population's best fitness per generation, with the band
between its 25th and 75th percentiles across runs), learning_delta.png (mean +- std across runs per generation), longer_budget.png (pooled scaled improvement,
mean and 25-75 % band), parent_distance.png (bars per distance of the authors' measure: all offspring pale,
the fitter ones dark), one_generation.png (per study: learning delta per method; median paired differences
with their 95 % intervals by parent distance).
"""
from __future__ import annotations

import os
import signal
import sys

import numeric_platform  # noqa: F401  first of the package: pins the numeric platform before numpy is loaded

import command  # noqa: E402  (loads no numpy)

if __name__ == "__main__":
    command.stop_quietly_while_starting("analysis.py")

import argparse
import csv
import itertools
import json
from dataclasses import dataclass

import numpy as np
from scipy.stats import mannwhitneyu, wilcoxon

from command import FORMATS, Parser, UsageError, one_line_error
from database import (InterruptedCommit, NotStarted, OneGenerationStore, ResultsStore, StoreError, StudyStore,
                      one_generation_files, results_files, study_path)
from evolution import CONTROLLERS, METHODS, check_stored_config
from studies import BO, PARENT, RANDOM, RANDOM_BASELINE
from terrains import TERRAINS
from vocabulary import REASONS

STAR_LEVELS = ((0.001, "***"), (0.01, "**"), (0.05, "*"))  # paper: stars at p < 0.05, 0.01, 0.001
A12_LEVELS = ((0.56, "negligible"), (0.64, "small"), (0.71, "medium"))  # Vargha & Delaney (2000), of max(A, 1 - A)
DISTANCES = ("0", "1", "2", "3", "4", "5+")  # parent distance bins (SPEC §11)
CELL_FIELDS = ("controller", "terrain", "method")
FREE_FIELDS = CELL_FIELDS + ("run", "seed", "generations")  # may differ between runs analysed together

RUNS_COLUMNS = ("controller", "terrain", "method", "run", "seed", "physics", "generations", "last_generation",
                "generation", "complete", "best_fitness", "individuals", "evaluations", "path")
SUMMARY_COLUMNS = ("controller", "terrain", "method", "n", "median", "q1", "q3", "min", "max", "mean", "std")
COMPARISON_COLUMNS = ("controller", "terrain", "method_a", "method_b", "n_a", "n_b", "median_a", "median_b",
                      "U", "p", "stars", "p_holm", "stars_holm", "A12", "magnitude", "note")
MIN_RUNS = 5  # runs per method below which comparisons.csv notes that effect sizes are unreliable
FEW_RUNS = f"fewer than {MIN_RUNS} runs per method: effect sizes unreliable"
POPULATION_STATISTICS = ("best", "mean", "median")  # of a population's fitness, per generation
FITNESS_RUN_COLUMNS = ("controller", "terrain", "method", "run", "generation", "robots", *POPULATION_STATISTICS)
FITNESS_COLUMNS = ("controller", "terrain", "method", "generation", "runs",
                   *(f"{s}_{q}" for s in POPULATION_STATISTICS for q in ("mean", "q1", "q3")))
DELTA_RUN_COLUMNS = ("controller", "terrain", "method", "run", "generation", "robots", "delta")
DELTA_COLUMNS = ("controller", "terrain", "method", "generation", "runs", "mean", "std")
LONGER_COLUMNS = ("controller", "terrain", "method", "iteration", "robots", "mean", "q25", "q75")
ONE_GENERATION_COLUMNS = ("controller", "terrain", "acquisition", "duration", "seed", "body", "parent_fitness",
                          "distance", "distance_authors", "parent_hinges", "offspring_hinges", *METHODS, "random")
ONE_GENERATION_SUMMARY_COLUMNS = ("controller", "terrain", "acquisition", "duration", "distance", "comparison", "a",
                                  "b", "n", "median", "ci_low", "ci_high", "p")
STUDY_FIELDS = ("controller", "terrain", "acquisition", "duration")  # a one-generation study, in the summary
ONE_GENERATION_SPLITS = ("all", "0", "1", "2", "3+")  # Zhang-Shasha distance to the parent
METHOD_PAIRS = (("none", "inherit"), ("none", "reevaluate"), ("inherit", "reevaluate"))
BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0
REASON_COLUMNS = ("controller", "terrain", "method", "evaluations", *REASONS)
DISTANCE_COUNTS = ("offspring", "fitter", "offspring_authors", "fitter_authors")  # once per offspring
DISTANCE_COLUMNS = ("controller", "terrain", "method", "distance", *DISTANCE_COUNTS,
                    *(f"{count}_alive" for count in DISTANCE_COUNTS))  # once per generation alive (the authors')
AUTHORS_WINDOW = 11  # generations: the authors' figure (plot_fitness_tree_edit.py) looks up the parent of a
                     # member of generation g among the population rows of generations g − 10 … g


nan = float("nan")


class AnalysisError(Exception):
    """Input that cannot be analysed: reported as one line, exit code 2."""


# ### Statistics

def stars(p: float) -> str:
    """The paper's significance marks."""
    for level, mark in STAR_LEVELS:
        if p < level:
            return mark
    return "ns"


def mann_whitney(a, b) -> tuple[float, float]:
    """Two-sided Mann-Whitney U test: (U of a, p)."""
    result = mannwhitneyu(a, b, alternative="two-sided")
    return float(result.statistic), float(result.pvalue)


def holm(p) -> np.ndarray:
    """Holm-Bonferroni adjusted p-values of one family, in the input order."""
    p = np.asarray(p, dtype=float)
    m = len(p)
    order = np.argsort(p, kind="stable")
    adjusted = np.maximum.accumulate((m - np.arange(m)) * p[order])  # (m - i) · p_(i), monotone
    out = np.empty(m)
    out[order] = np.minimum(adjusted, 1.0)
    return out


def a12(a, b) -> float:
    """Vargha-Delaney A12 = P(a > b) + ½ P(a = b) over all pairs (a_i, b_j)."""
    a, b = np.asarray(a, dtype=float)[:, None], np.asarray(b, dtype=float)[None, :]
    return float(np.mean((a > b) + 0.5 * (a == b)))


def magnitude(A12: float) -> str:
    """Vargha & Delaney's labels, symmetric around 0.5."""
    A = round(max(A12, 1.0 - A12), 12)  # 1 - 0.44 must count as 0.56
    for level, label in A12_LEVELS:
        if A < level:
            return label
    return "large"


def small_sample_note(n_a: int, n_b: int) -> str:
    """comparisons.csv's note: a warning when either method has fewer than MIN_RUNS runs."""
    return FEW_RUNS if min(n_a, n_b) < MIN_RUNS else ""


def quartiles(values) -> dict:
    """summary.csv's statistics of one cell's values."""
    values = np.asarray(values, dtype=float)
    q1, median, q3 = np.percentile(values, [25, 50, 75])
    return {"n": len(values), "median": float(median), "q1": float(q1), "q3": float(q3),
            "min": float(values.min()), "max": float(values.max()), "mean": float(values.mean()),
            "std": float(np.std(values, ddof=1)) if len(values) > 1 else nan}


# ### Reading the runs

@dataclass(frozen=True)
class Run:
    path: str
    config: dict
    rules: int                   # evolution.RULES_VERSION the run was made under
    last_generation: int | None  # last complete generation stored (None: not even the initial population)
    generation: int | None       # analysed up to this generation

    @property
    def cell(self) -> tuple[str, str, str]:
        return tuple(self.config[f] for f in CELL_FIELDS)

    @property
    def name(self) -> str:
        return f"{'-'.join(self.cell)} run {self.config['run']}"


def read_runs(patterns: list[str], generation: int | None, allow_none: bool = False
              ) -> tuple[list[Run], list[str]]:
    """Every run named by `patterns`, checked to be comparable (none at all is an error unless allowed), and a
    line for each file left out: its writer was killed in a commit (a hot journal: only its --resume may roll
    that back, this reads only), or it holds no run (empty: its creation was interrupted)."""
    paths = [p for p in results_files(patterns) if not (allow_none and not os.path.exists(p))]
    if not paths and not allow_none:
        raise AnalysisError(f"no results files in {' '.join(patterns)}")
    runs, interrupted = [], []
    for path in paths:
        try:
            store = ResultsStore.open(path)
        except InterruptedCommit:
            interrupted.append(f"interrupted during a commit: {path}: run --resume on it, then analyse it")
            continue
        except NotStarted:
            interrupted.append(f"holds no run: {path} is empty or its creation was interrupted (left out; "
                               f"reproduce.py --resume starts it afresh)")
            continue
        with store:
            config, rules, last = store.config(), store.rules(), store.last_generation()
        try:
            check_stored_config(config, FREE_FIELDS + ("physics",))
        except ValueError as error:
            raise AnalysisError(f"{path}: {error}: damaged") from None
        target = config["generations"] if generation is None else generation
        runs.append(Run(path, config, rules, last, None if last is None else min(target, last)))
    check_comparable(runs)
    return runs, interrupted


def analysable(runs: list[Run]) -> list[Run]:
    """The runs with at least their initial population complete."""
    return [run for run in runs if run.generation is not None]


def check_comparable(runs: list[Run]) -> None:
    """Refuse runs made under different rules or settings (anything but FREE_FIELDS), then the same run twice
    (equal settings, cell, seed and repetition: a copy, or the same run from two folders)."""
    rules = {}
    for run in runs:
        rules.setdefault(run.rules, run.path)
    if len(rules) > 1:
        found = ", ".join(f"version {version} in {path}" for version, path in rules.items())
        raise AnalysisError(f"runs made under different rules (evolution.RULES_VERSION) must not be compared "
                            f"({found}): analyse them separately")
    fields = sorted({f for run in runs for f in run.config} - set(FREE_FIELDS))
    for f in ["physics", "acquisition"] + [f for f in fields if f not in ("physics", "acquisition")]:
        values = {}
        for run in runs:
            values.setdefault(json.dumps(run.config.get(f)), run.path)
        if len(values) > 1:
            found = ", ".join(f"{value} in {path}" for value, path in values.items())
            raise AnalysisError(f"runs made with different {f} settings must not be compared ({found}): "
                                f"analyse them separately")
    seen = {}
    for run in runs:
        key = (*run.cell, run.config["seed"], run.config["run"])
        if key in seen:
            raise AnalysisError(f"{seen[key]} and {run.path} hold the same run (same settings, cell, seed and "
                                f"repetition): pass one of them")
        seen[key] = run.path


def status_lines(runs: list[Run], asked: int | None) -> list[str]:
    """Runs left out, incomplete runs and missing runs, one line each."""
    lines = []
    for run in runs:
        configured, last = run.config["generations"], run.last_generation
        if last is None:
            lines.append(f"left out: {run.name}: no complete generation yet ({run.path})")
        elif last < configured:
            lines.append(f"incomplete: {run.name}: generation {last} of {configured}, analysed up to "
                         f"{run.generation} ({run.path})")
        elif asked is not None and asked > last:
            lines.append(f"short: {run.name}: asked for generation {asked}, the run has {last}")
    cells = by_cell(runs)
    seeds = {run.config["seed"] for run in runs}
    expected = sorted({(run.config["seed"], run.config["run"]) for run in runs})
    for cell in sorted(itertools.product(*({c[k] for c in cells} for k in range(3))), key=order_key):
        have = {(run.config["seed"], run.config["run"]) for run in cells.get(cell, [])}
        missing = [(seed, r) for seed, r in expected if (seed, r) not in have]
        if missing:
            names = ", ".join(str(r) if len(seeds) == 1 else f"{r} (seed {seed})" for seed, r in missing)
            lines.append(f"missing: {'-'.join(cell)} run{'s' if len(missing) > 1 else ''} {names}")
    return lines


def order_key(cell: tuple) -> tuple:
    """Cells in the paper's order: controllers, then terrains, then methods; `all` first."""
    orders = (("all",) + CONTROLLERS, ("all",) + TERRAINS, METHODS)
    return tuple(order.index(value) if value in order else len(order) for value, order in zip(cell, orders))


def by_cell(runs: list[Run]) -> dict[tuple, list[Run]]:
    cells = {}
    for run in sorted(runs, key=lambda r: (order_key(r.cell), r.config["seed"], r.config["run"])):
        cells.setdefault(run.cell, []).append(run)
    return cells


# ### Read-only queries on one run up to its analysed generation

def performance_row(run: Run) -> dict:
    with ResultsStore.open(run.path) as store:
        best, born = store.best_and_born(run.generation)
        evaluations = store.generation_summary(run.generation)["evaluations"]
    return {**{f: run.config[f] for f in ("controller", "terrain", "method", "run", "seed", "physics",
                                          "generations")},
            "last_generation": run.last_generation, "generation": run.generation,
            "complete": int(run.last_generation == run.config["generations"]), "best_fitness": best,
            "individuals": born, "evaluations": evaluations, "path": run.path}


def generations_alive(parents: dict[int, int], populations: dict[int, list[int]]) -> dict[int, int]:
    """Offspring id -> how many generations the authors' figure counts it in: the generations it is a
    population member in whose AUTHORS_WINDOW population rows (that generation and the 10 before it) hold
    its parent. `parents`: offspring id -> parent id; `populations`: generation -> member ids."""
    counted = dict.fromkeys(parents, 0)
    for g, members in populations.items():
        window = {i for h in range(g - AUTHORS_WINDOW + 1, g + 1) for i in populations.get(h, ())}
        for i in members:
            if i in parents and parents[i] in window:
                counted[i] += 1
    return counted


def parent_distances(run: Run) -> np.ndarray:
    """(8, bins) offspring counts per distance bin (DISTANCES), in DISTANCE_COLUMNS order: all and those
    fitter than their parent, at the Zhang-Shasha distance (rows 0, 1) and at the authors' (rows 2, 3), each
    offspring once; then the same with each offspring counted once per generation alive (rows 4-7)."""
    with ResultsStore.open(run.path) as store:
        rows, populations = store.offspring_distances(run.generation), store.populations(run.generation)
    alive = generations_alive({child: parent for child, parent, *_ in rows}, populations)
    counts = np.zeros((8, len(DISTANCES)), int)
    for child, _, distance, authors, better in rows:
        for block, weight in ((0, 1), (4, alive[child])):
            for row, d in ((block, distance), (block + 2, authors)):
                k = min(d, len(DISTANCES) - 1)
                counts[row, k] += weight
                counts[row + 1, k] += weight * better
    return counts


def population_fitness(run: Run) -> list[tuple[int, int, float, float, float]]:
    """(generation, members, best, mean, median of the members' fitness) for generations 0..run.generation."""
    fitness, populations = fitness_and_populations(run)
    rows = []
    for g in range(run.generation + 1):
        values = np.array([fitness[i] for i in populations[g]])  # (members,)
        rows.append((g, len(values), float(values.max()), float(values.mean()), float(np.median(values))))
    return rows


def open_study(run: Run) -> StudyStore | None:
    """The run's study file, None without one. InterruptedCommit: a study killed in a commit (rerun it)."""
    path = study_path(run.path)
    if not os.path.exists(path):
        return None
    study = StudyStore.open(path)
    with study.closed_on_error():
        study.check(run.config)
    return study


def fitness_and_populations(run: Run) -> tuple[dict[int, float], dict[int, list[int]]]:
    """Every individual's fitness by id, and each population's members up to the analysed generation."""
    with ResultsStore.open(run.path) as store:
        return store.fitness_by_id(), store.populations(run.generation)


def learning_delta(run: Run) -> tuple[list[tuple[int, int, float]] | None, str | None, int | None]:
    """(generation, robots, population mean of fitness - best random) for each generation whose members all
    have their random controllers evaluated (None without a study), a note when the study is unfinished,
    and the number of random controllers per genotype the study used."""
    try:
        study = open_study(run)
    except InterruptedCommit as error:
        return None, f"learning-delta study left out: {error}", None
    if study is None:
        return None, None, None
    with study:
        if "learning-delta" not in study.meta():
            return None, None, None
        best_random, random = study.random_best(), json.loads(study.meta()["learning-delta"])["random"]
    fitness, populations = fitness_and_populations(run)
    rows = []
    for g in range(run.generation + 1):
        members = populations[g]
        if not all(i in best_random for i in members):
            return rows, (f"learning-delta study unfinished: {run.name}: {g} of {run.generation + 1} "
                          f"generations complete: rerun the study"), random
        rows.append((g, len(members), float(np.mean([fitness[i] - best_random[i] for i in members]))))
    return rows, None, random


def scaled_improvement(bo: np.ndarray, random: np.ndarray) -> np.ndarray | None:
    """(BO best-so-far − random best-so-far) / best of both searches, per iteration (SPEC §11), divided as
    the authors divide also when that best is negative (then a BO lead comes out negative); None when the
    best is exactly 0 (no scale)."""
    bo_best, random_best = np.maximum.accumulate(bo), np.maximum.accumulate(random)  # (iterations,)
    best = max(bo_best[-1], random_best[-1])
    return None if best == 0 else (bo_best - random_best) / best


def scaled_improvements(run: Run) -> tuple[list[np.ndarray] | None, str | None]:
    """Per finished longer-budget robot: (iterations,) scaled improvement (None without a study), and a note
    on what is left out."""
    try:
        study = open_study(run)
    except InterruptedCommit as error:
        return None, f"longer-budget study left out: {error}"
    if study is None:
        return None, None
    with study:
        if "longer-budget" not in study.meta():
            return None, None
        robots, curves = study.longer_robots(), study.longer_fitness()
    out, left_out = [], 0
    for robot in robots:
        if (robot, RANDOM) not in curves or (robot, BO) not in curves:
            continue
        improvement = scaled_improvement(curves[robot, BO], curves[robot, RANDOM])
        if improvement is None:
            left_out += 1
            continue
        out.append(improvement)
    notes = []
    if len(out) + left_out < len(robots):
        notes.append(f"{len(robots) - len(out) - left_out} of {len(robots)} robots unfinished: rerun the study")
    if left_out:
        notes.append(f"{left_out} robots left out (best fitness exactly 0: no scale)")
    return out, (f"longer-budget study: {run.name}: {', '.join(notes)}" if notes else None)


# ### The one-generation study

def one_generation_rows(paths: list[str]) -> tuple[list[dict], list[str]]:
    """one_generation.csv rows of every study file, and a note per file with unfinished bodies."""
    rows, notes = [], []
    for path in paths:
        with OneGenerationStore.open(path) as store:
            config, robots = store.config(), store.robots()
        by_body: dict[int, dict[str, dict]] = {}
        for robot in robots:
            by_body.setdefault(robot["body"], {})[robot["learner"]] = robot
        complete = [b for b, learners in sorted(by_body.items()) if len(learners) == 2 + len(METHODS)]
        if len(complete) < len(by_body):
            notes.append(f"one-generation study unfinished: {path}: {len(complete)} of {len(by_body)} bodies "
                         f"complete: rerun the study")
        for b in complete:
            learners, parent = by_body[b], by_body[b][PARENT]
            child = learners[METHODS[0]]
            rows.append({**{f: config[f] for f in ("controller", "terrain", "acquisition", "duration", "seed")},
                         "body": b, "parent_fitness": parent["fitness"], "distance": child["parent_distance"],
                         "distance_authors": child["parent_distance_authors"], "parent_hinges": parent["hinges"],
                         "offspring_hinges": child["hinges"], **{m: learners[m]["fitness"] for m in METHODS},
                         "random": learners[RANDOM_BASELINE]["fitness"]})
    return rows, notes


def median_interval(values: np.ndarray) -> tuple[float, float, float]:
    """The median of `values` and its bootstrap 95 % interval (percentile method, BOOTSTRAP_RESAMPLES, seeded)."""
    if len(values) == 0:
        return nan, nan, nan
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    medians = np.median(values[rng.integers(len(values), size=(BOOTSTRAP_RESAMPLES, len(values)))], axis=1)
    low, high = np.percentile(medians, [2.5, 97.5])
    return float(np.median(values)), float(low), float(high)


def signed_rank_p(differences: np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p of paired differences; nan when undefined (n < 2 or all zero)."""
    if len(differences) < 2 or not np.any(differences != 0):
        return nan
    return float(wilcoxon(differences).pvalue)


def distance_split(distance: int) -> str:
    return str(distance) if distance < 3 else "3+"


def one_generation_summary(rows: list[dict]) -> list[dict]:
    """one_generation_summary.csv: per study and distance split, the paired differences and learning deltas."""
    studies = {}
    for row in rows:
        studies.setdefault(tuple(row[f] for f in STUDY_FIELDS), []).append(row)
    out = []
    for study, study_rows in studies.items():
        for split in ONE_GENERATION_SPLITS:
            chosen = [r for r in study_rows if split == "all" or distance_split(r["distance"]) == split]
            if not chosen:
                continue
            comparisons = [("paired difference", a, b) for a, b in METHOD_PAIRS]
            comparisons += [("learning delta", "random", m) for m in METHODS]
            for comparison, a, b in comparisons:
                d = np.array([r[b] - r[a] for r in chosen])  # (n,) paired
                median, low, high = median_interval(d)
                out.append({**dict(zip(STUDY_FIELDS, study)), "distance": split, "comparison": comparison,
                            "a": a, "b": b, "n": len(d), "median": median, "ci_low": low, "ci_high": high,
                            "p": signed_rank_p(d)})
    return out


# ### Tables

def performance_tables(runs: list[Run]) -> tuple[list[dict], list[dict], list[dict]]:
    """runs.csv, summary.csv and comparisons.csv rows."""
    rows = [performance_row(run) for cell_runs in by_cell(runs).values() for run in cell_runs]
    best = {}
    for row in rows:
        best.setdefault((row["controller"], row["terrain"], row["method"]), []).append(row["best_fitness"])
    summary = [{"controller": c, "terrain": t, "method": m, **quartiles(values)} for (c, t, m), values in best.items()]
    comparisons = []
    panels = {}
    for (c, t, m) in best:
        panels.setdefault((c, t), []).append(m)
    for (c, t), methods in panels.items():
        panel = []
        for m_a, m_b in itertools.combinations(methods, 2):
            a, b = best[c, t, m_a], best[c, t, m_b]
            U, p = mann_whitney(a, b)
            A = a12(a, b)
            panel.append({"controller": c, "terrain": t, "method_a": m_a, "method_b": m_b, "n_a": len(a),
                          "n_b": len(b), "median_a": float(np.median(a)), "median_b": float(np.median(b)),
                          "U": U, "p": p, "stars": stars(p), "A12": A, "magnitude": magnitude(A),
                          "note": small_sample_note(len(a), len(b))})
        for row, p_holm in zip(panel, holm([row["p"] for row in panel])):
            row.update(p_holm=float(p_holm), stars_holm=stars(p_holm))
        comparisons += panel
    return rows, summary, comparisons


def fitness_tables(runs: list[Run]) -> tuple[list[dict], list[dict]]:
    """fitness_runs.csv and fitness.csv rows: the population's fitness per run and generation, and per cell
    and generation its mean and interquartile band across runs."""
    per_run = []
    per_cell: dict[tuple, dict[int, list[tuple[float, ...]]]] = {}
    for cell, cell_runs in by_cell(runs).items():
        for run in cell_runs:
            for g, robots, *values in population_fitness(run):
                per_run.append({**dict(zip(CELL_FIELDS, cell)), "run": run.config["run"], "generation": g,
                                "robots": robots, **dict(zip(POPULATION_STATISTICS, values))})
                per_cell.setdefault(cell, {}).setdefault(g, []).append(values)
    aggregated = []
    for cell, generations in per_cell.items():
        for g, values in sorted(generations.items()):
            values = np.array(values)  # (runs, statistics)
            q1, q3 = np.percentile(values, [25, 75], axis=0)
            row = {**dict(zip(CELL_FIELDS, cell)), "generation": g, "runs": len(values)}
            for k, statistic in enumerate(POPULATION_STATISTICS):
                row.update({f"{statistic}_mean": float(values[:, k].mean()), f"{statistic}_q1": float(q1[k]),
                            f"{statistic}_q3": float(q3[k])})
            aggregated.append(row)
    return per_run, aggregated


def learning_delta_tables(runs: list[Run]) -> tuple[list[dict], list[dict], list[str]]:
    per_run, notes, without = [], [], []
    per_cell: dict[tuple, dict[int, list[float]]] = {}
    counts: dict[int, str] = {}  # random controllers per genotype -> a run whose study used that many
    for cell, cell_runs in by_cell(runs).items():
        for run in cell_runs:
            rows, note, random = learning_delta(run)
            if random is not None:
                counts.setdefault(random, run.path)
                if len(counts) > 1:
                    found = ", ".join(f"{n} in {path}" for n, path in counts.items())
                    raise AnalysisError(f"learning-delta studies with different numbers of random controllers "
                                        f"must not be pooled ({found}): analyse them separately")
            notes += [note] if note else []
            without += [run] if rows is None else []
            for g, robots, delta in rows or []:
                per_run.append({**dict(zip(CELL_FIELDS, cell)), "run": run.config["run"], "generation": g,
                                "robots": robots, "delta": delta})
                per_cell.setdefault(cell, {}).setdefault(g, []).append(delta)
    aggregated = [{**dict(zip(CELL_FIELDS, cell)), "generation": g, "runs": len(deltas),
                   "mean": float(np.mean(deltas)), "std": float(np.std(deltas, ddof=1)) if len(deltas) > 1 else nan}
                  for cell, generations in per_cell.items() for g, deltas in sorted(generations.items())]
    return per_run, aggregated, notes + no_study("learning-delta", without, len(runs))



def longer_budget_table(runs: list[Run]) -> tuple[list[dict], list[str]]:
    curves: dict[tuple, list[np.ndarray]] = {}
    notes, without = [], []
    for cell, cell_runs in by_cell(runs).items():
        for run in cell_runs:
            improvements, note = scaled_improvements(run)
            notes += [note] if note else []
            if improvements is None:
                without.append(run)
                continue
            curves.setdefault(cell, []).extend(improvements)
            curves.setdefault(("all", "all", cell[2]), []).extend(improvements)
    rows = []
    for cell in sorted(curves, key=order_key):
        robots = curves[cell]
        for t in range(max((len(s) for s in robots), default=0)):
            values = np.array([s[t] for s in robots if len(s) > t])
            rows.append({**dict(zip(CELL_FIELDS, cell)), "iteration": t + 1, "robots": len(values),
                         "mean": float(values.mean()), "q25": float(np.percentile(values, 25)),
                         "q75": float(np.percentile(values, 75))})
    return rows, notes + no_study("longer-budget", without, len(runs))


def no_study(study: str, without: list[Run], n_runs: int) -> list[str]:
    """One line for all the runs that have no such study."""
    if not without:
        return []
    examples = ", ".join(run.name for run in without[:3]) + (", ..." if len(without) > 3 else "")
    return [f"no {study} study for {len(without)} of {n_runs} runs ({examples}): "
            f"python reproduce.py --study {study} --from DIR"]


def locomotion_columns() -> tuple[str, ...]:
    """locomotion.csv's columns."""
    from locomotion import FEATURES  # simulates (MuJoCo): loaded only for --locomotion
    return "controller", "terrain", "method", "run", "individual", "fitness", "label", *FEATURES


def locomotion_table(runs: list[Run], log=None) -> list[dict]:
    """locomotion.csv: each run's best robot replayed with its best own controller, and its gait label."""
    import locomotion  # simulates (MuJoCo): loaded only for --locomotion
    rows = []
    for cell, cell_runs in by_cell(runs).items():
        for run in cell_runs:
            with ResultsStore.open(run.path) as store:
                best = store.best_individual(run.generation)
            robot = locomotion.stored_row(run.path, best, run.name)
            episode, record = locomotion.record_row(robot)
            features = locomotion.features(record)
            rows.append({**dict(zip(CELL_FIELDS, cell)), "run": run.config["run"], "individual": best,
                         "fitness": episode.fitness, "label": locomotion.classify(features), **features})
            if log:
                log(f"locomotion: {run.name}: {rows[-1]['label']}")
    return rows


def reasons_table(runs: list[Run]) -> list[dict]:
    """reasons.csv: per cell, the share of own evaluations that scored for each reason."""
    rows = []
    for cell, cell_runs in by_cell(runs).items():
        counts = dict.fromkeys(REASONS, 0)
        for run in cell_runs:
            with ResultsStore.open(run.path) as store:
                for reason, n in store.reason_counts(run.generation).items():
                    counts[reason] += n
        total = sum(counts.values())
        rows.append({**dict(zip(CELL_FIELDS, cell)), "evaluations": total,
                     **{r: (n / total if total else nan) for r, n in counts.items()}})
    return rows


def parent_distance_table(runs: list[Run]) -> list[dict]:
    rows = []
    for cell, cell_runs in by_cell(runs).items():
        counts = sum(parent_distances(run) for run in cell_runs)  # (8, bins)
        rows += [{**dict(zip(CELL_FIELDS, cell)), "distance": d,
                  **dict(zip(DISTANCE_COLUMNS[len(CELL_FIELDS) + 1:], (int(n) for n in counts[:, k])))}
                 for k, d in enumerate(DISTANCES)]
    return rows


def write_csv(path: str, columns: tuple[str, ...], rows: list[dict]) -> None:
    """One header row; every row must have exactly `columns`."""
    with open(path, "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(columns)
        for row in rows:
            assert set(row) == set(columns), f"{path}: row {sorted(row)} does not match the columns"
            writer.writerow([row[c] for c in columns])


# ### Figures (optional: matplotlib is imported only in `plot`)

def rows_of(rows: list[dict], cell: tuple) -> list[dict]:
    return [row for row in rows if tuple(row[f] for f in CELL_FIELDS) == cell]


def panel_grid(plt, rows: list[dict], ylabel: str):
    """A figure with one axes per (controller, terrain) present in `rows` (controllers down, terrains across),
    and (axes, controller, terrain, methods present) per panel."""
    cells = {tuple(row[f] for f in CELL_FIELDS) for row in rows}
    controllers = sorted({c for c, _, _ in cells}, key=CONTROLLERS.index)
    terrains = sorted({t for _, t, _ in cells}, key=TERRAINS.index)
    figure, axes = plt.subplots(len(controllers), len(terrains), squeeze=False,
                                figsize=(3.2 * len(terrains), 2.8 * len(controllers)))
    panels = []
    for r, c in enumerate(controllers):
        axes[r, 0].set_ylabel(ylabel)
        for k, t in enumerate(terrains):
            axes[r, k].set_title(f"{c}, {t}", fontsize=9)
            panels.append((axes[r, k], c, t, [m for m in METHODS if (c, t, m) in cells]))
    return figure, panels


def plot_performance(plt, runs: list[dict], comparisons: list[dict]):
    """Boxplots of each run's best fitness per method, a bracket with the paper's stars over each p < 0.05."""
    figure, panels = panel_grid(plt, runs, "best fitness (m)")
    for ax, c, t, methods in panels:
        data = [[row["best_fitness"] for row in rows_of(runs, (c, t, m))] for m in methods]
        ax.boxplot(data, tick_labels=methods)
        top, span = max(map(max, data)), float(np.ptp(np.concatenate(data))) or 1.0
        significant = [row for row in comparisons if (row["controller"], row["terrain"]) == (c, t)
                       and row["stars"] != "ns"]
        for level, row in enumerate(significant, 1):
            x_a, x_b = methods.index(row["method_a"]) + 1, methods.index(row["method_b"]) + 1
            y = top + 0.12 * span * level
            ax.plot([x_a, x_a, x_b, x_b], [y - 0.03 * span, y, y, y - 0.03 * span], color="k", lw=0.8)
            ax.text((x_a + x_b) / 2, y, row["stars"], ha="center", va="bottom")
        ax.set_ylim(top=top + 0.12 * span * (len(significant) + 1))
    return figure


def plot_fitness(plt, rows: list[dict]):
    """The population's best fitness per generation: mean across runs, and the band between its 25th and 75th
    percentiles across runs, per method."""
    figure, panels = panel_grid(plt, rows, "best fitness (m)")
    for ax, c, t, methods in panels:
        for m in methods:
            cell = rows_of(rows, (c, t, m))
            g = [row["generation"] for row in cell]
            ax.plot(g, [row["best_mean"] for row in cell], color=COLOURS[m], label=m)
            ax.fill_between(g, [row["best_q1"] for row in cell], [row["best_q3"] for row in cell],
                            color=COLOURS[m], alpha=0.2)
        ax.set_xlabel("generation")
        ax.legend(fontsize=7, title="mean, 25-75 % of runs", title_fontsize=7)
    return figure


def plot_learning_delta(plt, rows: list[dict]):
    """Mean learning delta per generation with a ± std band across runs, per method."""
    figure, panels = panel_grid(plt, rows, "learning delta (m)")
    for ax, c, t, methods in panels:
        for m in methods:
            cell = rows_of(rows, (c, t, m))
            g = np.array([row["generation"] for row in cell])
            mean, std = np.array([row["mean"] for row in cell]), np.nan_to_num([row["std"] for row in cell])
            ax.plot(g, mean, color=COLOURS[m], label=m)
            ax.fill_between(g, mean - std, mean + std, color=COLOURS[m], alpha=0.2)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xlabel("generation")
        ax.legend(fontsize=7)
    return figure


def plot_parent_distance(plt, rows: list[dict]):
    """Offspring per distance to the parent (the authors' measure): all (pale) and those fitter than their
    parent (dark)."""
    figure, panels = panel_grid(plt, rows, "offspring")
    for ax, c, t, methods in panels:
        width = 0.8 / len(methods)
        for j, m in enumerate(methods):
            cell = rows_of(rows, (c, t, m))
            x = np.arange(len(DISTANCES)) + (j - (len(methods) - 1) / 2) * width
            ax.bar(x, [row["offspring_authors"] for row in cell], width, color=COLOURS[m], alpha=0.35,
                   label=f"{m}: all offspring")
            ax.bar(x, [row["fitter_authors"] for row in cell], width, color=COLOURS[m], label=f"{m}: fitter than parent")
        ax.set_xticks(range(len(DISTANCES)), DISTANCES)
        ax.set_xlabel("top-down tree distance to the parent (the authors')")
        ax.legend(fontsize=7)
    return figure


def plot_longer_budget(plt, rows: list[dict]):
    """Scaled improvement of BO over random search per iteration, every robot of a method pooled."""
    figure, ax = plt.subplots(figsize=(4.5, 3.2))
    for m in METHODS:
        cell = rows_of(rows, ("all", "all", m))
        if cell:
            t = [row["iteration"] for row in cell]
            ax.plot(t, [row["mean"] for row in cell], color=COLOURS[m], label=m)
            ax.fill_between(t, [row["q25"] for row in cell], [row["q75"] for row in cell], color=COLOURS[m],
                            alpha=0.2)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("iteration")
    ax.set_ylabel("scaled improvement, BO over random")
    ax.legend(fontsize=7)
    return figure


def plot_one_generation(plt, rows: list[dict], summary: list[dict]):
    """Per study (a row of panels): the learning delta of each method on the same offspring (boxes), and the
    median paired difference against none by parent distance, with its 95 % interval."""
    studies = sorted({tuple(r[f] for f in STUDY_FIELDS) for r in rows})
    figure, axes = plt.subplots(len(studies), 2, squeeze=False, figsize=(8, 3 * len(studies)))
    for (left, right), study in zip(axes, studies):
        mine = [r for r in rows if tuple(r[f] for f in STUDY_FIELDS) == study]
        title = f"{study[0]}, {study[1]}, acquisition {study[2]}, {study[3]:g} s: {len(mine)} offspring"
        left.boxplot([[r[m] - r["random"] for r in mine] for m in METHODS], showfliers=False)
        left.set_xticks(range(1, len(METHODS) + 1), METHODS)
        left.axhline(0.0, color="grey", linewidth=0.8)
        left.set_ylabel("fitness − best random (m)")
        left.set_title(title, fontsize=8)
        for k, (a, b) in enumerate(pair for pair in METHOD_PAIRS if pair[0] == "none"):
            cells = [s for s in summary if tuple(s[f] for f in STUDY_FIELDS) == study and s["a"] == a
                     and s["b"] == b and s["comparison"] == "paired difference"]
            x = np.arange(len(cells)) + (k - 0.5) * 0.3
            median = np.array([c["median"] for c in cells])
            error = np.array([[c["median"] - c["ci_low"] for c in cells], [c["ci_high"] - c["median"] for c in cells]])
            right.errorbar(x, median, yerr=error, fmt="o", color=COLOURS[b], label=f"{b} − {a}", capsize=3)
            right.set_xticks(range(len(cells)), [f"{c['distance']}\n(n={c['n']})" for c in cells], fontsize=7)
        right.axhline(0.0, color="grey", linewidth=0.8)
        right.set_xlabel("tree edit distance to the parent")
        right.set_ylabel("median paired difference (m)")
        right.legend(fontsize=7)
    return figure


def plot_locomotion(plt, rows: list[dict]):
    """The paper's figure of locomotion types: how many runs' best robots have each gait, per method, one
    panel per (controller, terrain)."""
    from locomotion import LABELS  # its rows come from --locomotion, which loaded it
    figure, panels = panel_grid(plt, rows, "runs")
    for ax, c, t, methods in panels:
        bottom = np.zeros(len(methods))
        for k, label in enumerate(LABELS):
            counts = np.array([sum(1 for r in rows_of(rows, (c, t, m)) if r["label"] == label) for m in methods])
            ax.bar(range(len(methods)), counts, bottom=bottom, color=f"C{k}", label=label)
            bottom += counts
        ax.set_xticks(range(len(methods)), methods, fontsize=8)
        ax.legend(fontsize=6)
    return figure


COLOURS = {m: f"C{k}" for k, m in enumerate(METHODS)}
FIGURES = {  # file (as --format png names it) -> (table it draws, function)
    "performance.png": ("runs", lambda plt, tables: plot_performance(plt, tables["runs"], tables["comparisons"])),
    "fitness.png": ("fitness", lambda plt, tables: plot_fitness(plt, tables["fitness"])),
    "learning_delta.png": ("learning_delta", lambda plt, tables: plot_learning_delta(plt, tables["learning_delta"])),
    "longer_budget.png": ("longer_budget", lambda plt, tables: plot_longer_budget(plt, tables["longer_budget"])),
    "parent_distance.png": ("parent_distance",
                            lambda plt, tables: plot_parent_distance(plt, tables["parent_distance"])),
    "locomotion.png": ("locomotion", lambda plt, tables: plot_locomotion(plt, tables["locomotion"])),
    "one_generation.png": ("one_generation", lambda plt, tables: plot_one_generation(
        plt, tables["one_generation"], tables["one_generation_summary"])),
}


def figure_path(out: str, name: str, format: str) -> str:
    """Where figure `name` (a FIGURES key) goes in `format` (FORMATS)."""
    return os.path.join(out, f"{os.path.splitext(name)[0]}.{format}")


def plot(out: str, tables: dict[str, list[dict]], format: str = "png") -> list[str]:
    """The figures whose tables have rows, as `format` files (FORMATS) in `out`; returns their paths."""
    try:
        import matplotlib
    except ImportError:
        raise AnalysisError("--plots needs the optional extra: pip install matplotlib") from None
    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt
    written = []
    for name, (table, draw) in FIGURES.items():
        if tables[table]:
            figure = draw(plt, tables)
            figure.tight_layout()
            path = figure_path(out, name, format)
            figure.savefig(path, dpi=120)
            plt.close(figure)
            written.append(path)
    return written


# ### Command line

TABLES = {  # name -> columns, in the order they are written
    "runs": RUNS_COLUMNS, "summary": SUMMARY_COLUMNS, "comparisons": COMPARISON_COLUMNS,
    "fitness_runs": FITNESS_RUN_COLUMNS, "fitness": FITNESS_COLUMNS,
    "learning_delta_runs": DELTA_RUN_COLUMNS, "learning_delta": DELTA_COLUMNS,
    "longer_budget": LONGER_COLUMNS, "parent_distance": DISTANCE_COLUMNS, "reasons": REASON_COLUMNS,
}
ONE_GENERATION_TABLES = {"one_generation": ONE_GENERATION_COLUMNS,
                         "one_generation_summary": ONE_GENERATION_SUMMARY_COLUMNS}


def analyse(runs: list[Run]) -> tuple[dict[str, list[dict]], list[str]]:
    """Every table, and the notes about unfinished studies."""
    tables = dict(zip(("runs", "summary", "comparisons"), performance_tables(runs)))
    tables["fitness_runs"], tables["fitness"] = fitness_tables(runs)
    tables["learning_delta_runs"], tables["learning_delta"], delta_notes = learning_delta_tables(runs)
    tables["longer_budget"], longer_notes = longer_budget_table(runs)
    tables["parent_distance"] = parent_distance_table(runs)
    tables["reasons"] = reasons_table(runs)
    return tables, delta_notes + longer_notes


def parser() -> Parser:
    p = Parser(prog="python analysis.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("paths", nargs="+", metavar="DIR_OR_GLOB", help="results files: folders, files or quoted globs")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the CSV tables (and figures)")
    p.add_argument("--generation", type=int, default=None, metavar="N",
                   help="analyse every run up to generation N (default: its configured generations, paper 500)")
    p.add_argument("--plots", action="store_true", help="also write the figures (needs matplotlib)")
    p.add_argument("--format", choices=FORMATS, default=None, help="the figures' file format (default png; "
                   "needs --plots)")
    p.add_argument("--locomotion", action="store_true", help="also classify each run's best robot's gait "
                   "(locomotion.csv; replays one episode per run)")
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        args = parser().parse_args(argv)
        if args.generation is not None and args.generation < 0:
            raise AnalysisError(f"--generation must not be negative, not {args.generation}")
        if args.format and not args.plots:
            raise AnalysisError("--format is for the figures: add --plots")
        study_files = one_generation_files(args.paths)
        runs, interrupted = read_runs(args.paths, args.generation, allow_none=bool(study_files))
        for line in interrupted + status_lines(runs, args.generation):
            print(line)
        runs = analysable(runs)
        if not runs and not study_files:
            raise AnalysisError("no run has a complete generation yet: nothing to analyse")
        tables, notes, written = {name: [] for name in (*TABLES, "locomotion", *ONE_GENERATION_TABLES)}, [], {}
        if runs:
            analysed, notes = analyse(runs)
            tables.update(analysed)
            written.update(TABLES)
        if runs and args.locomotion:
            tables["locomotion"] = locomotion_table(runs, log=lambda line: print(line, flush=True))
            written["locomotion"] = locomotion_columns()
        if study_files:
            tables["one_generation"], study_notes = one_generation_rows(study_files)
            tables["one_generation_summary"] = one_generation_summary(tables["one_generation"])
            notes += study_notes
            written.update(ONE_GENERATION_TABLES)
        for line in notes:
            print(line)
        os.makedirs(args.out, exist_ok=True)
        for name, columns in written.items():
            write_csv(os.path.join(args.out, f"{name}.csv"), columns, tables[name])
        figures = plot(args.out, tables, args.format or FORMATS[0]) if args.plots else []
        what = [f"{len(runs)} runs in {len(tables['summary'])} cells"] if runs else []
        what += [f"{len(tables['one_generation'])} one-generation offspring"] if study_files else []
        print(f"analysed {' and '.join(what)}; wrote {len(written)} tables"
              f"{f' and {len(figures)} figures' if figures else ''} to {args.out}")
        return 0
    except (AnalysisError, StoreError, UsageError, OSError) as error:  # OSError: e.g. an unwritable --out
        return one_line_error("analysis.py", error)


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.default_int_handler)  # loaded: a Ctrl-C is main's to report
    sys.exit(main())
