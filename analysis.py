"""The paper's analyses of stored runs (SPEC §11) as CSV tables, and its figures.

    python analysis.py runs/paper --out results/paper                           # every table below
    python analysis.py 'cluster/*/sine-*.sqlite' --out results/sine --generation 250 --plots
    python analysis.py runs/quick --out runs/quick/stats --plots --format pdf    # figures as PDF

Reads results files (database.py) named by folders, files or quoted globs, read-only, and the study files
that `python reproduce.py --study ...` (studies.py) wrote beside them. A run is analysed up to generation
`--generation` (default: the generations it was configured with, 500 in the paper) or its last complete
generation if it has not got that far; incomplete runs, missing runs (a cell without a run index that other
cells have), runs interrupted during a commit (a hot journal: their --resume repairs them; this only reads) and
unfinished studies are listed on stdout. Empty, foreign or damaged input, the same run or one-generation study
twice, or runs made with different settings (`physics`, budget, population, ...: anything but controller,
terrain, method, run, seed, generations) stop with a one-line error, exit code 2. Start reading at `main`.

Every table's columns and every figure are defined in docs/analysis.md ("Every column"); a table is built
by the function named after it (runs.csv: performance_tables, one_generation*.csv: one_generation_tables, ...).
"""
from __future__ import annotations

import os
import signal
import importlib.util
import sys

import numeric_platform  # noqa: F401  first of the package: pins the numeric platform before numpy is loaded

import command  # noqa: E402  (loads no numpy)

if __name__ == "__main__":
    command.stop_quietly_while_starting("analysis.py")

import argparse
import csv
import itertools
import json
import math
import shlex
import textwrap
from dataclasses import dataclass

import numpy as np
from scipy.stats import mannwhitneyu, wilcoxon

from command import FORMATS, Parser, UsageError, one_line_error, out_folder, refuse_broken
from database import (PILOT, TOURNAMENT, InterruptedCommit, NotStarted, OneGenerationStore, ResultsStore, StoreError,
                      StudyStore, one_generation_files, results_files, study_path)
from evolution import CONTROLLERS, METHODS, stored_config
from studies import BO, PARENT, PLANNED_OFFSPRING, RANDOM, RANDOM_BASELINE, RUNS_CONTROLLER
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
FITNESS_STATISTICS = (*POPULATION_STATISTICS, "best_so_far")  # ... and of every individual born so far
FITNESS_RUN_COLUMNS = ("controller", "terrain", "method", "run", "generation", "robots", *FITNESS_STATISTICS)
FITNESS_COLUMNS = ("controller", "terrain", "method", "generation", "runs",
                   *(f"{s}_{q}" for s in FITNESS_STATISTICS for q in ("mean", "q1", "q3")))
FIGURE_DPI = 200  # dots per inch of the figures by default (--dpi): a one-panel PNG is MIN_FIGURE_WIDTH x 200 px wide
DPI_RANGE = (50, 1200)  # --dpi allowed
MIN_FIGURE_WIDTH = 5.2  # in; so that every figure is at least 1000 px wide at FIGURE_DPI
PANEL_WIDTH, PANEL_HEIGHT = 3.2, 2.6  # in per axes
LEGEND_WIDTH = 1.7  # in; the legend beside the panels
NOTE_CHARS_PER_INCH = 17  # footnotes at 7 pt wrap at about this many characters per inch of figure width
DELTA_RUN_COLUMNS = ("controller", "terrain", "method", "run", "generation", "robots", "delta")
DELTA_COLUMNS = ("controller", "terrain", "method", "generation", "runs", "mean", "std")
LONGER_COLUMNS = ("controller", "terrain", "method", "iteration", "robots", "mean", "q25", "q75")
STUDY_FIELDS = ("controller", "terrain", "acquisition", "duration", "budget", "pool", "design")  # one study
ONE_GENERATION_COLUMNS = (*STUDY_FIELDS, "seed", "rules", "offspring", "parent", "parent_fitness", "distance",
                          "distance_authors", "parent_hinges", "offspring_hinges", *METHODS, "random", "coincides")
ONE_GENERATION_SUMMARY_COLUMNS = (*STUDY_FIELDS, "split_by", "split", "comparison", "a", "b", "n", "nonzero",
                                  "median", "ci_low", "ci_high", "p")
ARM_COLUMNS = (*STUDY_FIELDS, "arm", "n", "zero", "share_zero", "hingeless", "median", "mean")
ENDPOINT_COLUMNS = (*STUDY_FIELDS, "look", "endpoint", "hypothesis", "test", "n", "nonzero", "n_near", "n_far",
                    "estimate", "ci_low", "ci_high", "p", "p_holm", "verdict")
POWER_COLUMNS = (*STUDY_FIELDS, "endpoint", "a", "b", "rows", "zero_share", "offspring", "alpha", "power", "shift",
                 "median_detected", "target", "shift_target", "power_at_target", "offspring_needed")
DISTANCE_SPLITS = ("0", "1", "2", "3+")  # the authors' top-down distance to the parent (distance_split)
PARENT_SPLITS = ("zero", "non-zero")     # the parent's fitness (parent_split)
METHOD_PAIRS = (("none", "inherit"), ("none", "reevaluate"), ("inherit", "reevaluate"))
PRIMARY_ENDPOINTS = (("E1", "none", "reevaluate"), ("E2", "none", "inherit"))  # b - a > 0, Holm together
DISTANCE_ENDPOINTS = (("E4a", "none", "reevaluate"), ("E4b", "none", "inherit"))  # larger at distance 1 than 3+
ALPHA = 0.05  # the endpoints' level (after Holm)
INTERIM_ALPHA = 0.001  # --interim: their level at an interim look (Haybittle-Peto: the final test keeps ALPHA)
POWER = 0.8  # --power: the power wanted
POWER_TARGET = 0.1  # --power: the effect to detect, as a share of a tournament winner's median fitness
POWER_ALPHA = ALPHA / 2  # Holm's first step over E1 and E2 (a lower bound of each endpoint's power)
POWER_RESAMPLES, POWER_SEED = 2_000, 0  # simulated studies per power estimate, their generator's seed
MAX_POWER_OFFSPRING = 2_000  # the largest M --power looks for (each offspring: 4 x budget episodes)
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


### Statistics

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


### Reading the runs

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
            stored_config(config, FREE_FIELDS + ("physics",))  # settings checked, compared as stored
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


### Read-only queries on one run up to its analysed generation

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


def population_fitness(run: Run) -> list[tuple[int, int, float, float, float, float]]:
    """(generation, members, best, mean, median of the members' fitness, best so far: max fitness of every
    individual born up to the generation) for generations 0..run.generation."""
    with ResultsStore.open(run.path) as store:
        fitness, populations = store.fitness_by_id(), store.populations(run.generation)
        born_best = store.best_born_by_generation(run.generation)
    rows, best_so_far = [], -np.inf
    for g in range(run.generation + 1):
        values = np.array([fitness[i] for i in populations[g]])  # (members,)
        best_so_far = max(best_so_far, born_best.get(g, -np.inf))
        rows.append((g, len(values), float(values.max()), float(values.mean()), float(np.median(values)),
                     float(best_so_far)))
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


### The one-generation study

@dataclass(frozen=True)
class OneGenerationStudy:
    """One study file as it is analysed."""
    path: str
    config: dict
    rules: int                      # evolution.RULES_VERSION it was made under
    fields: dict                    # its STUDY_FIELDS values (offspring of studies with equal fields are pooled)
    pool: list[tuple[float, int]]   # (fitness, hinges) of each pool body, by index
    offspring: list[dict]           # one_generation.csv rows (but `coincides`) of the offspring with all four searches
    genotypes: dict[int, str]       # offspring index -> genotype JSON, of those rows
    unfinished: int                 # offspring with some of their four searches missing
    planned: int | None             # the study's planned M (meta planned_offspring; None: not recorded)
    final: bool                     # offspring 0..M-1 of the plan all analysed with their four searches

    @property
    def counterpart(self) -> str:
        """What a study of the other learner with the same pool and draws has in common with this one."""
        return json.dumps([{k: v for k, v in self.config.items() if k != "acquisition"}, self.fields["design"]],
                          sort_keys=True)


def read_one_generation(paths: list[str], offspring: int | None = None) -> tuple[list[OneGenerationStudy], list[str]]:
    """Every study file, and a line for each left out (its writer killed in a commit), unfinished or short;
    `offspring` M: only offspring 0..M-1 (the first M tournaments: an interim look stays the same while the
    study goes on)."""
    studies, notes = [], []
    for path in paths:
        try:
            store = OneGenerationStore.open(path)
        except InterruptedCommit as error:
            notes.append(f"one-generation study left out: {error}")
            continue
        with store:
            config, rules, design, robots = store.config(), store.rules(), store.design, store.robots()
            planned = store.meta().get(PLANNED_OFFSPRING)
        planned = int(planned) if planned is not None and planned.isdigit() else None
        pool, by_offspring = {}, {}
        for robot in robots:
            if robot["learner"] == PARENT:
                pool[robot["body"]] = (robot["fitness"], robot["hinges"])
            elif offspring is None or robot["body"] < offspring:
                by_offspring.setdefault(robot["body"], {})[robot["learner"]] = robot
        fields = {"controller": config["controller"], "terrain": config["terrain"],
                  "acquisition": config["acquisition"], "duration": config["duration"], "budget": config["budget"],
                  "pool": config["population"] if design == TOURNAMENT else len(pool), "design": design}
        complete = [j for j, learners in sorted(by_offspring.items()) if len(learners) == 1 + len(METHODS)]
        rows = []
        for j in complete:
            learners = by_offspring[j]
            child, parent = learners[METHODS[0]], pool[learners[METHODS[0]]["parent"]]
            rows.append({**fields, "seed": config["seed"], "rules": rules, "offspring": j, "parent": child["parent"],
                         "parent_fitness": parent[0], "distance": child["parent_distance"],
                         "distance_authors": child["parent_distance_authors"], "parent_hinges": parent[1],
                         "offspring_hinges": child["hinges"], **{m: learners[m]["fitness"] for m in METHODS},
                         "random": learners[RANDOM_BASELINE]["fitness"]})
        final = planned is not None and set(range(planned)) <= set(complete)
        of_plan = f"the planned {planned}" if planned is not None else "an unrecorded number of planned"
        if not final and offspring is None:
            done = sum(1 for j in complete if planned is None or j < planned)
            notes.append(f"one-generation study unfinished: {path}: {done} of {of_plan} offspring complete "
                         f"(`{config['acquisition']}`): its verdicts are {NOT_FINAL}; rerun the study to go on")
        elif not final:
            notes.append(f"one-generation study at an interim look: {path}: offspring 0..{offspring - 1} of "
                         f"{of_plan} (`{config['acquisition']}`)")
        if offspring is not None and len(complete) < offspring:
            notes.append(f"one-generation study short: {path}: asked for offspring 0..{offspring - 1}, "
                         f"{len(complete)} of them complete")
        studies.append(OneGenerationStudy(path, config, rules, fields, [pool[k] for k in sorted(pool)], rows,
                                          {j: by_offspring[j][METHODS[0]]["genotype"] for j in complete},
                                          len(by_offspring) - len(complete), planned, final))
    return studies, notes


def study_looks(studies: list[OneGenerationStudy]) -> dict[tuple, str]:
    """STUDY_FIELDS key -> "final, M of M" when every study of the key is final (its planned M complete), else
    "interim, n of M" (n offspring analysed of the planned M; M summed over pooled seeds; "?" not recorded)."""
    groups = {}
    for study in studies:
        groups.setdefault(tuple(study.fields[f] for f in STUDY_FIELDS), []).append(study)
    looks = {}
    for key, group in groups.items():
        n = sum(len(s.offspring) for s in group)
        planned = "?" if any(s.planned is None for s in group) else sum(s.planned for s in group)
        looks[key] = f"final, {n} of {planned}" if all(s.final for s in group) else f"interim, {n} of {planned}"
    return looks


def is_final(look: str) -> bool:
    return look.startswith("final")


def check_same_rules(studies: list[OneGenerationStudy], runs: list[Run]) -> None:
    """Refuse studies (and runs) made under different rules: their numbers must not meet in one table."""
    found = {}
    for rules, path in [(s.rules, s.path) for s in studies] + [(r.rules, r.path) for r in runs]:
        found.setdefault(rules, path)
    if len(found) > 1:
        listed = ", ".join(f"version {version} in {path}" for version, path in found.items())
        raise AnalysisError(f"one-generation studies and runs made under different rules (evolution.RULES_VERSION) "
                            f"must not be analysed together ({listed}): analyse them separately")


def check_distinct_studies(studies: list[OneGenerationStudy]) -> None:
    """Refuse the same study twice (equal settings and design: a copy, or one file from two folders): its
    offspring would count twice."""
    seen = {}
    for study in studies:
        key = json.dumps([study.config, study.fields["design"]], sort_keys=True)
        if key in seen:
            raise AnalysisError(f"{seen[key]} and {study.path} hold the same one-generation study (same settings, "
                                f"seed and design): pass one of them")
        seen[key] = study.path


def one_generation_rows(studies: list[OneGenerationStudy]) -> tuple[list[dict], list[str]]:
    """one_generation.csv: every study's offspring, `coincides` set against the study of the other learner with
    the same settings, pool and draws when it is among `studies`; and a line per such pair of studies."""
    rows, lines = [], []
    for study in studies:
        others = [s for s in studies if s is not study and s.counterpart == study.counterpart]
        mine = []
        for row in study.offspring:
            j = row["offspring"]
            match = [(o.genotypes[j], next(r["parent"] for r in o.offspring if r["offspring"] == j))
                     for o in others if j in o.genotypes]
            mine.append({**row, "coincides": int(match[0] == (study.genotypes[j], row["parent"])) if match else nan})
        for other in (o for o in others if study.fields["acquisition"] < o.fields["acquisition"]):
            shared = [r for r in mine if r["offspring"] in other.genotypes]
            lines.append(f"one-generation: {study.fields['acquisition']} and {other.fields['acquisition']} learners: "
                         f"{sum(r['coincides'] for r in shared)} of {len(shared)} offspring coincide (same parent, "
                         f"same genotype): {os.path.basename(study.path)}, {os.path.basename(other.path)}")
        rows += mine
    return rows, lines


def by_study(rows: list[dict]) -> dict[tuple, list[dict]]:
    """Rows grouped by STUDY_FIELDS (studies that differ only in seed are pooled)."""
    groups = {}
    for row in rows:
        groups.setdefault(tuple(row[f] for f in STUDY_FIELDS), []).append(row)
    return groups


def median_interval(values: np.ndarray) -> tuple[float, float, float]:
    """The median of `values` and its bootstrap 95 % interval (percentile method, BOOTSTRAP_RESAMPLES, seeded)."""
    if len(values) == 0:
        return nan, nan, nan
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    medians = np.median(values[rng.integers(len(values), size=(BOOTSTRAP_RESAMPLES, len(values)))], axis=1)
    low, high = np.percentile(medians, [2.5, 97.5])
    return float(np.median(values)), float(low), float(high)


def median_difference_interval(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """median(a) - median(b) and its bootstrap 95 % interval (each group resampled on its own, seeded)."""
    if len(a) == 0 or len(b) == 0:
        return nan, nan, nan
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    differences = (np.median(a[rng.integers(len(a), size=(BOOTSTRAP_RESAMPLES, len(a)))], axis=1)
                   - np.median(b[rng.integers(len(b), size=(BOOTSTRAP_RESAMPLES, len(b)))], axis=1))
    low, high = np.percentile(differences, [2.5, 97.5])
    return float(np.median(a) - np.median(b)), float(low), float(high)


def signed_rank(differences: np.ndarray, alternative: str = "two-sided") -> tuple[float, int]:
    """(p, non-zero pairs) of the Wilcoxon signed-rank test of paired differences with zero_method "zsplit" (zero
    differences count, half their ranks on each side): scipy's exact test without zeros or ties up to 50 pairs,
    else the normal approximation with tie correction (scipy's own choice, except that up to 13 pairs with zeros
    or ties it would run a permutation test taking seconds per call); p is nan when undefined (fewer than 2
    pairs, or every difference 0)."""
    differences = np.asarray(differences, dtype=float)
    nonzero = int(np.count_nonzero(differences))
    if len(differences) < 2 or nonzero == 0:
        return nan, nonzero
    tied = nonzero < len(differences) or len(np.unique(np.abs(differences))) < len(differences)
    return float(wilcoxon(differences, zero_method="zsplit", alternative=alternative,
                          method="asymptotic" if tied else "auto").pvalue), nonzero


def distance_split(distance: int) -> str:
    return str(distance) if distance < 3 else "3+"


def parent_split(fitness: float) -> str:
    return "zero" if fitness == 0 else "non-zero"


def splits(rows: list[dict]) -> list[tuple[str, str, list[dict]]]:
    """(split_by, split, rows): all; by the authors' top-down distance to the parent; by the parent's fitness."""
    out = [("all", "all", rows)]
    for split_by, split_of, names in (("distance_authors", distance_split, DISTANCE_SPLITS),
                                      ("parent_fitness", parent_split, PARENT_SPLITS)):
        for name in names:
            chosen = [r for r in rows if split_of(r[split_by]) == name]
            if chosen:
                out.append((split_by, name, chosen))
    return out


def paired(rows: list[dict], a: str, b: str) -> np.ndarray:
    """(n,) fitness under b minus fitness under a, offspring by offspring."""
    return np.array([r[b] - r[a] for r in rows], dtype=float)


def one_generation_summary(rows: list[dict]) -> list[dict]:
    """one_generation_summary.csv: per study and split, the paired differences and learning deltas."""
    out = []
    for study, study_rows in by_study(rows).items():
        for split_by, split, chosen in splits(study_rows):
            comparisons = [("paired difference", a, b) for a, b in METHOD_PAIRS]
            comparisons += [("learning delta", "random", m) for m in METHODS]
            for comparison, a, b in comparisons:
                d = paired(chosen, a, b)
                median, low, high = median_interval(d)
                p, nonzero = signed_rank(d)
                out.append({**dict(zip(STUDY_FIELDS, study)), "split_by": split_by, "split": split,
                            "comparison": comparison, "a": a, "b": b, "n": len(d), "nonzero": nonzero,
                            "median": median, "ci_low": low, "ci_high": high, "p": p})
    return out


def one_generation_arms(rows: list[dict], studies: list[OneGenerationStudy]) -> list[dict]:
    """one_generation_arms.csv: per study, the pool, the offspring's parents and each arm: how many score 0
    (a study whose pool has learned but none of whose offspring has all four searches yet: its pool alone)."""
    out, grouped = [], by_study(rows)
    for s in studies:  # the studies without complete offspring after the others, in the order they were read
        grouped.setdefault(tuple(s.fields[f] for f in STUDY_FIELDS), [])
    for study, study_rows in grouped.items():
        pool = [body for s in studies if tuple(s.fields[f] for f in STUDY_FIELDS) == study for body in s.pool]
        arms = [("pool", [f for f, _ in pool], [h for _, h in pool]),
                ("parent", [r["parent_fitness"] for r in study_rows], [r["parent_hinges"] for r in study_rows])]
        arms += [(arm, [r[arm] for r in study_rows], [r["offspring_hinges"] for r in study_rows])
                 for arm in (*METHODS, "random")]
        for arm, fitness, hinges in arms:
            if not fitness:
                continue
            fitness = np.array(fitness, dtype=float)
            zero = int(np.sum(fitness == 0))
            out.append({**dict(zip(STUDY_FIELDS, study)), "arm": arm, "n": len(fitness), "zero": zero,
                        "share_zero": zero / len(fitness), "hingeless": sum(1 for h in hinges if h == 0),
                        "median": float(np.median(fitness)), "mean": float(np.mean(fitness))})
    return out


NOT_FINAL = "not final"  # the verdict of an unfinished study's endpoint, unless judged at the interim boundary


def verdict(p: float, alpha: float | None) -> str:
    """At `alpha` (None: the study is not final and no interim look was asked for: no verdict yet)."""
    if math.isnan(p):
        return "too few offspring"
    return NOT_FINAL if alpha is None else "holds" if p < alpha else "not shown"


def one_generation_endpoints(rows: list[dict], alpha: float = ALPHA, looks: dict[tuple, str] | None = None,
                             interim: bool = False) -> list[dict]:
    """one_generation_endpoints.csv: the README's pre-registered endpoints E1-E4 of each study, `alpha` the
    level of their verdicts; `looks` (study_looks) says which studies are final: an unfinished one's verdicts
    are NOT_FINAL unless `interim` (a pre-registered interim look, judged at `alpha` = INTERIM_ALPHA)."""
    out = []
    for study, study_rows in by_study(rows).items():
        look = (looks or {}).get(study, f"final, {len(study_rows)} of {len(study_rows)}")
        level = alpha if is_final(look) or interim else None
        fields = {**dict(zip(STUDY_FIELDS, study)), "look": look, "n_near": nan, "n_far": nan}
        primary = []
        for endpoint, a, b in PRIMARY_ENDPOINTS:
            d = paired(study_rows, a, b)
            median, low, high = median_interval(d)
            p, nonzero = signed_rank(d, "greater")
            primary.append({**fields, "endpoint": endpoint, "hypothesis": f"{b} - {a} > 0",
                            "test": "one-sided Wilcoxon signed-rank, zsplit; Holm over E1, E2", "n": len(d),
                            "nonzero": nonzero, "estimate": median, "ci_low": low, "ci_high": high, "p": p})
        adjust(primary, level)
        d = paired(study_rows, "random", "none")
        median, low, high = median_interval(d)
        p, nonzero = signed_rank(d)
        e3 = {**fields, "endpoint": "E3", "hypothesis": "none - random (the paper: about 0)",
              "test": "median with bootstrap 95 % interval; two-sided Wilcoxon signed-rank, zsplit", "n": len(d),
              "nonzero": nonzero, "estimate": median, "ci_low": low, "ci_high": high, "p": p, "p_holm": nan,
              "verdict": ("too few offspring" if math.isnan(low) else "interval includes 0" if low <= 0 <= high
                          else "interval excludes 0") + ("" if level is not None or math.isnan(low) else f" ({NOT_FINAL})")}
        near_far = []
        for endpoint, a, b in DISTANCE_ENDPOINTS:
            near = paired([r for r in study_rows if r["distance_authors"] == 1], a, b)
            far = paired([r for r in study_rows if r["distance_authors"] >= 3], a, b)
            estimate, low, high = median_difference_interval(near, far)
            p = (float(mannwhitneyu(near, far, alternative="greater").pvalue) if len(near) and len(far) else nan)
            near_far.append({**fields, "endpoint": endpoint, "hypothesis": f"{b} - {a} larger at the authors' "
                             f"distance 1 than at 3+", "test": "one-sided Mann-Whitney U of the paired differences "
                             "of the two groups; Holm over E4a, E4b", "n": len(near) + len(far), "nonzero": nan,
                             "n_near": len(near), "n_far": len(far), "estimate": estimate, "ci_low": low,
                             "ci_high": high, "p": p})
        adjust(near_far, level)
        out += [*primary, e3, *near_far]
    return out


ENDPOINT_NAMES = {"E1": "E1 reevaluate − none > 0", "E2": "E2 inherit − none > 0",
                  "E3": "E3 none − random (the paper: ≈ 0)",
                  "E4a": "E4a reevaluate − none: larger at distance 1 than 3+",
                  "E4b": "E4b inherit − none: larger at distance 1 than 3+"}
FINDINGS = "one_generation_findings.md"  # the endpoints as the README quotes them
DESIGNS = {TOURNAMENT: "parents by tournament", PILOT: "every pool body bred once (the pilot)"}


def findings_markdown(endpoints: list[dict], alpha: float, interim: bool = False) -> str:
    """one_generation_findings.md: one_generation_endpoints.csv as the README's findings tables (one per study
    setting, a column per learner), so that the README quotes what this command writes."""
    settings = {}
    for row in endpoints:
        key = tuple(row[f] for f in STUDY_FIELDS if f != "acquisition")
        settings.setdefault(key, {}).setdefault(row["acquisition"], {})[row["endpoint"]] = row
    blocks = []
    for (controller, terrain, duration, budget, pool, design), learners in settings.items():
        names = sorted(learners)  # authors, exact
        looks = {a: learners[a]["E1"]["look"] for a in names}
        rule = (f"holds: p_holm < {alpha:g} (the interim boundary)" if interim else
                f"holds: p_holm < {alpha:g} at the planned M; {NOT_FINAL} before it")
        lines = [f"**{controller}, {terrain}, {duration:g} s episodes, budget {budget}, pool {pool}, "
                 f"{DESIGNS[design]}; {rule}**", "",
                 "| endpoint | " + " | ".join(f"`{a}` ({looks[a]} offspring)" for a in names) + " |",
                 "|---|" + "---|" * len(names)]
        lines += [f"| {ENDPOINT_NAMES[e]} | " + " | ".join(finding(learners[a][e]) for a in names) + " |"
                  for e in ENDPOINT_NAMES]
        blocks.append("\n".join(lines) + "\n")
    return "\n".join(blocks)


def finding(row: dict) -> str:
    """One endpoint of one learner: estimate [95 % interval]; its counts; p (and p_holm): verdict."""
    def metres(x: float, sign: str = "") -> str:  # sign "+": a difference's estimate; 0.000 without sign
        if math.isnan(x):
            return "–"
        text = f"{x:{sign}.3f}"
        return "0.000" if float(text) == 0 else text.replace("-", "−")

    def p_value(p: float) -> str:
        return "undefined" if math.isnan(p) else f"{p:#.2g}".replace("-", "−")

    counts = (f"{row['n_near']} at 1, {row['n_far']} at 3+" if row["endpoint"].startswith("E4")
              else f"{row['nonzero']} of {row['n']} non-zero")
    tests = f"p = {p_value(row['p'])}" + ("" if row["endpoint"] == "E3" else f", p_holm = {p_value(row['p_holm'])}")
    return (f"{metres(row['estimate'], '+')} m [{metres(row['ci_low'])}, {metres(row['ci_high'])}]; {counts}; "
            f"{tests}: {row['verdict']}")


def adjust(family: list[dict], alpha: float | None) -> None:
    """Holm-adjusted p and the verdict at `alpha` of each endpoint of one family (an undefined p counts as 1;
    alpha None: no verdict yet)."""
    for row, p_holm in zip(family, holm([1.0 if math.isnan(row["p"]) else row["p"] for row in family])):
        row["p_holm"] = nan if math.isnan(row["p"]) else float(p_holm)
        row["verdict"] = verdict(row["p_holm"], alpha)


### Power of the one-generation study (analysis.py --power M): from stored paired differences, by simulation
# Model: a difference that is exactly 0 (both arms scored the same, mostly two zeros) stays 0; the non-zero
# differences are made symmetric about 0 (each d_i - m and m - d_i, m their median: the null) and shifted by s.
# A study of M offspring draws M differences from that population with replacement; E1 and E2 are one-sided
# Wilcoxon zsplit tests, Holm-adjusted together, so an endpoint whose p is below alpha/2 is rejected whatever
# the other's p: the power at alpha/2 (computed) is a lower bound of its power. The smallest median paired
# difference M detects is the population's median at the smallest s with 80 % power.

def shifted_population(d: np.ndarray, shift: float) -> np.ndarray:
    """(2n,) the model's population of paired differences at `shift` (each stored difference counted twice)."""
    zero = d[d == 0]
    nonzero = d[d != 0]
    m = np.median(nonzero) if len(nonzero) else 0.0
    return np.concatenate([zero, zero, nonzero - m + shift, m - nonzero + shift])


def signed_rank_power(population: np.ndarray, m: int, alpha: float = POWER_ALPHA) -> float:
    """Share of POWER_RESAMPLES studies of m differences drawn from `population` whose one-sided Wilcoxon
    signed-rank test (zsplit, normal approximation: scipy's default beyond 50 pairs, and with zeros beyond 13)
    has p < alpha. The draws are seeded and the same for every population of the same size, and a study of m + 1
    is the study of m with one more offspring (common random numbers: power grows smoothly with shift and m)."""
    rng = np.random.default_rng(POWER_SEED)
    draws = rng.integers(len(population), size=(POWER_RESAMPLES, MAX_POWER_OFFSPRING))[:, :m]
    with np.errstate(invalid="ignore", divide="ignore"):  # an all-zero resample: p nan, not rejected
        p = wilcoxon(population[draws], zero_method="zsplit", alternative="greater", method="asymptotic",
                     axis=1).pvalue
    return float(np.mean(p < alpha))


def smallest(holds, low: float, high: float, integer: bool = False) -> float:
    """The smallest x in (low, high] for which the non-decreasing predicate `holds` is true, by bisection
    (holds(high) must be true, holds(low) false); integers if `integer`, else to a relative 1e-4."""
    while (high - low > 1) if integer else (high - low > 1e-4 * high):
        middle = (low + high) // 2 if integer else (low + high) / 2
        low, high = (low, middle) if holds(middle) else (middle, high)
    return high


def first_true(holds, start: float) -> float | None:
    """The first of start, 2 start, 4 start, ... (at most 2**60 start) for which `holds`, None if none."""
    x = start
    for _ in range(61):
        if holds(x):
            return x
        x *= 2
    return None


def detectable_shift(d: np.ndarray, m: int) -> float:
    """The smallest shift s at which m offspring reach POWER of detecting E1/E2 (nan: none does)."""
    holds = lambda s: signed_rank_power(shifted_population(d, s), m) >= POWER  # noqa: E731
    scale = float(np.max(np.abs(d))) if np.any(d) else 0.0
    high = first_true(holds, scale / 64) if scale > 0 else None
    return nan if high is None else smallest(holds, 0.0, high)


def shift_for_median(d: np.ndarray, target: float) -> float:
    """The smallest shift whose population median reaches `target` (nan: never, e.g. half the differences 0)."""
    holds = lambda s: np.median(shifted_population(d, s)) >= target  # noqa: E731
    if holds(0.0):
        return 0.0
    high = first_true(holds, max(target, 1e-12))
    return nan if high is None or not np.any(d) else smallest(holds, 0.0, high)


def offspring_needed(d: np.ndarray, shift: float) -> float:
    """The smallest M (up to MAX_POWER_OFFSPRING) with POWER at `shift` (nan: more are needed)."""
    if math.isnan(shift):
        return nan
    holds = lambda m: signed_rank_power(shifted_population(d, shift), int(m)) >= POWER  # noqa: E731
    return float(smallest(holds, 1, MAX_POWER_OFFSPRING, integer=True)) if holds(MAX_POWER_OFFSPRING) else nan


def tournament_median(fitness, size: int) -> float:
    """The median fitness of a tournament's winner (`size` drawn with replacement from `fitness`)."""
    values = np.sort(np.asarray(fitness, dtype=float))
    below = np.searchsorted(values, values, side="right") / len(values)  # F(v): share <= v
    return float(values[np.argmax(below ** size >= 0.5)])


def one_generation_power(rows: list[dict], studies: list[OneGenerationStudy], m: int) -> list[dict]:
    """one_generation_power.csv: per study and primary endpoint, what m offspring detect, and the M that
    detects POWER_TARGET of the median fitness of a tournament's winner over the study's pool."""
    out = []
    for study, study_rows in by_study(rows).items():
        mine = [s for s in studies if tuple(s.fields[f] for f in STUDY_FIELDS) == study]
        pool = [f for s in mine for f, _ in s.pool]
        target = POWER_TARGET * tournament_median(pool, mine[0].config["tournament"])
        used = [r for r in study_rows if r["parent_fitness"] != 0]  # a tournament picks a zero parent ~0.2 %
        for endpoint, a, b in PRIMARY_ENDPOINTS:
            d = paired(used, a, b)
            shift, at_target = detectable_shift(d, m), shift_for_median(d, target)
            out.append({**dict(zip(STUDY_FIELDS, study)), "endpoint": endpoint, "a": a, "b": b, "rows": len(d),
                        "zero_share": float(np.mean(d == 0)) if len(d) else nan, "offspring": m,
                        "alpha": POWER_ALPHA, "power": POWER, "shift": shift,
                        "median_detected": nan if math.isnan(shift) else float(np.median(shifted_population(d, shift))),
                        "target": target, "shift_target": at_target,
                        "power_at_target": nan if math.isnan(at_target) else
                        signed_rank_power(shifted_population(d, at_target), m),
                        "offspring_needed": offspring_needed(d, at_target)})
    return out


### Tables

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
                                "robots": robots, **dict(zip(FITNESS_STATISTICS, values))})
                per_cell.setdefault(cell, {}).setdefault(g, []).append(values)
    aggregated = []
    for cell, generations in per_cell.items():
        for g, values in sorted(generations.items()):
            values = np.array(values)  # (runs, statistics)
            q1, q3 = np.percentile(values, [25, 75], axis=0)
            row = {**dict(zip(CELL_FIELDS, cell)), "generation": g, "runs": len(values)}
            for k, statistic in enumerate(FITNESS_STATISTICS):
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
    """One line for all the runs that have no such study, with the command that makes it for them."""
    if not without:
        return []
    examples = ", ".join(run.name for run in without[:3]) + (", ..." if len(without) > 3 else "")
    folders = sorted({os.path.dirname(run.path) or "." for run in without})
    controllers = {run.config["controller"] for run in without}
    default = RUNS_CONTROLLER[study]
    controller = "" if default == "all" or controllers == {default} else \
        f" --controller {controllers.pop() if len(controllers) == 1 else 'all'}"
    return [f"no {study} study for {len(without)} of {n_runs} runs ({examples}): python reproduce.py --study "
            f"{study} --from {' '.join(shlex.quote(f) for f in folders)}{controller}"]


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


### Figures (optional: matplotlib is imported only in `plot`)

def rows_of(rows: list[dict], cell: tuple) -> list[dict]:
    return [row for row in rows if tuple(row[f] for f in CELL_FIELDS) == cell]


def panel_grid(plt, rows: list[dict], ylabel: str, per_panel: int = 1):
    """A figure (constrained layout: nothing is clipped) with one panel per (controller, terrain) present in
    `rows` (controllers down, terrains across), each panel `per_panel` axes side by side sharing their y axis,
    and (axes, controller, terrain, methods present) per panel: axes is one Axes, or a list of `per_panel`."""
    cells = {tuple(row[f] for f in CELL_FIELDS) for row in rows}
    controllers = sorted({c for c, _, _ in cells}, key=CONTROLLERS.index)
    terrains = sorted({t for _, t, _ in cells}, key=TERRAINS.index)
    columns = per_panel * len(terrains)
    width = max(MIN_FIGURE_WIDTH, PANEL_WIDTH * columns + LEGEND_WIDTH)
    figure, axes = plt.subplots(len(controllers), columns, squeeze=False, layout="constrained",
                                figsize=(width, PANEL_HEIGHT * len(controllers)))
    panels = []
    for r, c in enumerate(controllers):
        axes[r, 0].set_ylabel(ylabel)
        for k, t in enumerate(terrains):
            mine = list(axes[r, k * per_panel:(k + 1) * per_panel])
            for ax in mine[1:]:
                ax.sharey(mine[0])
            mine[0].set_title(f"{c}, {t}", fontsize=9)
            panels.append((mine[0] if per_panel == 1 else mine, c, t, [m for m in METHODS if (c, t, m) in cells]))
    return figure, panels


def legend_outside(figure, ax, title: str | None = None) -> None:
    """One legend for the whole figure, right of the panels (so it never covers data), from `ax`'s labels."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        figure.legend(handles, labels, loc="outside right upper", fontsize=7, title=title, title_fontsize=7)


def footnote(figure, text: str, colour: str = "black") -> None:
    """A note under the panels (part of the layout, wrapped to the figure's width)."""
    width = figure.get_figwidth()
    figure.supxlabel(textwrap.fill(text, width=int(width * NOTE_CHARS_PER_INCH)), fontsize=7, color=colour,
                     ha="left", x=0.01)


def plot_performance(plt, runs: list[dict], comparisons: list[dict]):
    """Boxplots of each run's best fitness per method, every run a point beside its box and n under it, a bracket
    with the paper's stars over each p < 0.05 (one run per method: points only, no comparison)."""
    figure, panels = panel_grid(plt, runs, "best fitness (m)")
    for ax, c, t, methods in panels:
        data = [[row["best_fitness"] for row in rows_of(runs, (c, t, m))] for m in methods]
        ax.boxplot(data, tick_labels=[f"{m}\n(n={len(d)})" for m, d in zip(methods, data)])
        for k, (m, d) in enumerate(zip(methods, data), 1):  # every run, spread a little across its box
            ax.scatter(k + np.linspace(-0.15, 0.15, len(d)) if len(d) > 1 else [k], d, s=12, color=COLOURS[m],
                       zorder=3)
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


FITNESS_MEASURES = {  # fitness.csv column -> what a fitness.png axes shows
    "best_so_far": "best so far (paper's measure)",
    "best": "population's current best",
}
FITNESS_NOTE = ("Best so far: the fittest robot born up to the generation (never falls). Population's current best: "
                "the fittest robot still in the population (falls when survivor selection removes the oldest). "
                "Each method starts from its own random initial population, so differences at generation 0 are chance.")


def plot_fitness(plt, rows: list[dict]):
    """Per panel, two measures side by side: the best so far and the population's current best, per generation:
    mean across runs, and the band between their 25th and 75th percentiles across runs, per method."""
    figure, panels = panel_grid(plt, rows, "fitness (m)", per_panel=len(FITNESS_MEASURES))
    for axes, c, t, methods in panels:
        for ax, (measure, title) in zip(axes, FITNESS_MEASURES.items()):
            for m in methods:
                cell = rows_of(rows, (c, t, m))
                g = [row["generation"] for row in cell]
                ax.plot(g, [row[f"{measure}_mean"] for row in cell], color=COLOURS[m], label=m)
                ax.fill_between(g, [row[f"{measure}_q1"] for row in cell], [row[f"{measure}_q3"] for row in cell],
                                color=COLOURS[m], alpha=0.2)
            ax.set_title(f"{c}, {t}: {title}", fontsize=8)
            ax.set_xlabel("generation")
            ax.set_ylabel("fitness (m)")
            ax.xaxis.set_major_locator(plt.MaxNLocator(integer=True))
    one_run = all(row.get("runs", 2) == 1 for row in rows)  # (rows made by hand may lack the count)
    legend_outside(figure, panels[0][0][0], "one run per method" if one_run else "mean of runs,\nband 25-75 %")
    footnote(figure, FITNESS_NOTE)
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
        ax.xaxis.set_major_locator(plt.MaxNLocator(integer=True))
    legend_outside(figure, panels[0][0], "mean ± std of runs")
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
        ax.set_xlabel("distance to the parent\n(authors' top-down tree distance)")
    legend_outside(figure, panels[0][0])
    footnote(figure, "Each offspring counted once (its birth), not once per generation it lives as the authors' figure "
                     "counts; parent_distance.csv has both countings (*_alive: the authors').")
    return figure


def plot_longer_budget(plt, rows: list[dict], runs: list[dict]):
    """Scaled improvement of BO over random search per iteration, every robot of a method pooled; a note names
    the methods of the analysed runs that have no longer-budget rows."""
    figure, ax = plt.subplots(figsize=(MIN_FIGURE_WIDTH, PANEL_HEIGHT + 0.6), layout="constrained")
    drawn = []
    for m in METHODS:
        cell = rows_of(rows, ("all", "all", m))
        if cell:
            drawn.append(m)
            t = [row["iteration"] for row in cell]
            ax.plot(t, [row["mean"] for row in cell], color=COLOURS[m], label=f"{m} ({cell[0]['robots']} robots)")
            ax.fill_between(t, [row["q25"] for row in cell], [row["q75"] for row in cell], color=COLOURS[m],
                            alpha=0.2)
    studied = {}  # controller -> its terrains with longer-budget rows
    for row in sorted(rows, key=lambda row: order_key(tuple(row[f] for f in CELL_FIELDS))):
        if row["controller"] != "all" and row["terrain"] not in studied.setdefault(row["controller"], []):
            studied[row["controller"]].append(row["terrain"])
    runs_of = "; ".join(f"{c} on {', '.join(terrains)}" for c, terrains in studied.items())
    ax.set_title(textwrap.fill(f"longer budget: all robots pooled (runs: {runs_of})",
                               int(figure.get_figwidth() * NOTE_CHARS_PER_INCH * 0.7)), fontsize=8)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("iteration")
    ax.xaxis.set_major_locator(plt.MaxNLocator(integer=True))
    ax.set_ylabel("scaled improvement:\n(BO − random) / best")
    legend_outside(figure, ax, "mean, band 25-75 %")
    missing = [m for m in METHODS if m in {row["method"] for row in runs} and m not in drawn]
    if missing:
        footnote(figure, f"not shown: {', '.join(missing)}: no longer-budget rows for its runs (python reproduce.py "
                         f"--study longer-budget --from RUNS)", colour="firebrick")
    return figure


def plot_one_generation(plt, rows: list[dict], summary: list[dict], endpoints: list[dict] = ()):
    """Per study (a row of panels, one learner each, the same scales down a column): the learning delta of each
    method on the same offspring (boxes, every offspring beyond the whiskers a point); the median paired
    difference against none for all offspring and at the authors' top-down distances 1, 2 and 3+ (E1, E2, E4);
    and at distance 0 on its own scale (few offspring, wide intervals). Bars are bootstrap 95 % intervals of the
    median. Each row's title says whether the study is final or an interim (its endpoints' look)."""
    studies = list(by_study(rows))
    looks = {tuple(e[f] for f in STUDY_FIELDS): e["look"] for e in endpoints}
    figure, axes = plt.subplots(len(studies), 3, squeeze=False, sharey="col", figsize=(10, 3.2 * len(studies)),
                                gridspec_kw={"width_ratios": (3, 3, 1)})
    for (left, right, zero), study in zip(axes, studies):
        fields = dict(zip(STUDY_FIELDS, study))
        mine = by_study(rows)[study]
        left.boxplot([[r[m] - r["random"] for r in mine] for m in METHODS],
                     flierprops={"marker": ".", "markersize": 3, "markerfacecolor": "black"})
        left.set_xticks(range(1, len(METHODS) + 1), METHODS)
        left.axhline(0.0, color="grey", linewidth=0.8)
        left.set_ylabel("fitness − best random (m)")
        left.set_title(f"{fields['controller']}, {fields['terrain']}, acquisition {fields['acquisition']}, "
                       f"{fields['duration']:g} s, pool {fields['pool']} ({fields['design']}): "
                       f"{looks.get(study, f'{len(mine)} offspring')} offspring", fontsize=8, loc="left")
        for k, (a, b) in enumerate(pair for pair in METHOD_PAIRS if pair[0] == "none"):
            cells = [s for s in summary if tuple(s[f] for f in STUDY_FIELDS) == study and s["a"] == a
                     and s["b"] == b and s["comparison"] == "paired difference"
                     and s["split_by"] in ("all", "distance_authors")]
            for panel, shown in ((right, [c for c in cells if c["split"] != "0"]), (zero, [c for c in cells if c["split"] == "0"])):
                x = np.arange(len(shown)) + (k - 0.5) * 0.3
                median = np.array([c["median"] for c in shown])
                error = np.array([[c["median"] - c["ci_low"] for c in shown], [c["ci_high"] - c["median"] for c in shown]])
                panel.errorbar(x, median, yerr=error.reshape(2, -1), fmt="o", color=COLOURS[b], label=f"{b} − {a}",
                               capsize=3)
                panel.set_xticks(range(len(shown)), [f"{c['split']}\n(n={c['n']})" for c in shown], fontsize=7)
        for panel in (right, zero):
            panel.axhline(0.0, color="grey", linewidth=0.8)
        right.set_xlabel("authors' top-down distance to the parent")
        right.set_ylabel("median paired difference (m)\nbars: bootstrap 95 % interval", fontsize=8)
        zero.set_xlabel("distance 0")
        right.legend(fontsize=7)
    return figure


def plot_locomotion(plt, rows: list[dict]):
    """The paper's figure of locomotion types: how many runs' best robots have each gait (a count, integer
    ticks), per method, one panel per (controller, terrain)."""
    from locomotion import LABELS  # its rows come from --locomotion, which loaded it
    figure, panels = panel_grid(plt, rows, "runs' best robots (count)")
    for ax, c, t, methods in panels:
        bottom = np.zeros(len(methods))
        for k, label in enumerate(LABELS):
            counts = np.array([sum(1 for r in rows_of(rows, (c, t, m)) if r["label"] == label) for m in methods])
            ax.bar(range(len(methods)), counts, bottom=bottom, color=f"C{k}", label=label)
            bottom += counts
        ax.set_xticks(range(len(methods)), methods, fontsize=8)
        ax.yaxis.set_major_locator(plt.MaxNLocator(integer=True))
        ax.set_ylim(top=max(bottom.max(), 1) * 1.05)
    legend_outside(figure, panels[0][0], "gait")
    return figure


COLOURS = {m: f"C{k}" for k, m in enumerate(METHODS)}
FIGURES = {  # file (as --format png names it) -> (table it draws, function)
    "performance.png": ("runs", lambda plt, tables: plot_performance(plt, tables["runs"], tables["comparisons"])),
    "fitness.png": ("fitness", lambda plt, tables: plot_fitness(plt, tables["fitness"])),
    "learning_delta.png": ("learning_delta", lambda plt, tables: plot_learning_delta(plt, tables["learning_delta"])),
    "longer_budget.png": ("longer_budget", lambda plt, tables: plot_longer_budget(plt, tables["longer_budget"],
                                                                                  tables["runs"])),
    "parent_distance.png": ("parent_distance",
                            lambda plt, tables: plot_parent_distance(plt, tables["parent_distance"])),
    "locomotion.png": ("locomotion", lambda plt, tables: plot_locomotion(plt, tables["locomotion"])),
    "one_generation.png": ("one_generation", lambda plt, tables: plot_one_generation(
        plt, tables["one_generation"], tables["one_generation_summary"], tables["one_generation_endpoints"])),
}


def figure_path(out: str, name: str, format: str) -> str:
    """Where figure `name` (a FIGURES key) goes in `format` (FORMATS)."""
    return os.path.join(out, f"{os.path.splitext(name)[0]}.{format}")


PLOTS_EXTRA = ("--plots needs the optional extra matplotlib: pip install -r requirements-extras.txt (or pip install "
               "matplotlib); without --plots the tables are written")


def plot(out: str, tables: dict[str, list[dict]], format: str = "png", dpi: int = FIGURE_DPI) -> list[str]:
    """The figures whose tables have rows, as `format` files (FORMATS) in `out` at `dpi` dots per inch (a
    PNG's pixels: its inches x dpi; at least 1000 px wide by default); returns their paths."""
    try:
        import matplotlib
    except ImportError:
        raise AnalysisError(PLOTS_EXTRA) from None
    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt
    written = []
    for name, (table, draw) in FIGURES.items():
        if tables[table]:
            figure = draw(plt, tables)
            if figure.get_layout_engine() is None:
                figure.tight_layout()
            path = figure_path(out, name, format)
            figure.savefig(path, dpi=dpi)
            plt.close(figure)
            written.append(path)
    return written


### Command line

TABLES = {  # name -> columns, in the order they are written
    "runs": RUNS_COLUMNS, "summary": SUMMARY_COLUMNS, "comparisons": COMPARISON_COLUMNS,
    "fitness_runs": FITNESS_RUN_COLUMNS, "fitness": FITNESS_COLUMNS,
    "learning_delta_runs": DELTA_RUN_COLUMNS, "learning_delta": DELTA_COLUMNS,
    "longer_budget": LONGER_COLUMNS, "parent_distance": DISTANCE_COLUMNS, "reasons": REASON_COLUMNS,
}
ONE_GENERATION_TABLES = {"one_generation": ONE_GENERATION_COLUMNS,
                         "one_generation_summary": ONE_GENERATION_SUMMARY_COLUMNS,
                         "one_generation_arms": ARM_COLUMNS, "one_generation_endpoints": ENDPOINT_COLUMNS}
POWER_TABLES = {"one_generation_power": POWER_COLUMNS}


def analyse(runs: list[Run]) -> tuple[dict[str, list[dict]], list[str]]:
    """Every table, and the notes about unfinished studies."""
    tables = dict(zip(("runs", "summary", "comparisons"), performance_tables(runs)))
    tables["fitness_runs"], tables["fitness"] = fitness_tables(runs)
    tables["learning_delta_runs"], tables["learning_delta"], delta_notes = learning_delta_tables(runs)
    tables["longer_budget"], longer_notes = longer_budget_table(runs)
    tables["parent_distance"] = parent_distance_table(runs)
    tables["reasons"] = reasons_table(runs)
    return tables, delta_notes + longer_notes


HELP = """The paper's statistics of stored runs as CSV tables, and its figures.

    python analysis.py runs/quick --out runs/quick/stats                       # the tables
    python analysis.py 'cluster/*/sine-*.sqlite' --out results/sine --generation 250 --plots
    python analysis.py data/one-generation-fields --out /tmp/og --plots          # the one-generation study

Reads, never writes, the runs (and the studies beside them) named by folders, files or quoted globs, up to
--generation or as far as each run has got; unfinished runs and studies are listed. Runs made with other
settings than each other (anything but controller, terrain, method, run, seed, generations) are refused in
one line (exit code 2).

Writes into --out, one header row each, every column defined in docs/analysis.md:
  runs.csv, summary.csv       each run's best fitness (m); per cell median, quartiles, mean, std
  comparisons.csv             methods pairwise per panel: Mann-Whitney U, the paper's stars, Holm, A12
  fitness_runs.csv, fitness.csv   the best so far and the population's best, mean, median per generation
  parent_distance.csv         offspring and fitter offspring per tree edit distance to the parent
  reasons.csv                 the share of evaluations scored ok, fell, outlier, unstable
  learning_delta*.csv, longer_budget.csv   the studies of stored runs (python reproduce.py --study ...)
  locomotion.csv              with --locomotion: each run's best robot's gait
  one_generation*.csv, one_generation_findings.md   the one-generation study: its endpoints, arms, power
With --plots (pip install matplotlib) also performance.png, fitness.png, learning_delta.png,
longer_budget.png, parent_distance.png, locomotion.png, one_generation.png.
"""


def parser() -> Parser:
    p = Parser(prog="python analysis.py", description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("paths", nargs="+", metavar="DIR_OR_GLOB", help="results files: folders, files or quoted globs")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the CSV tables (and figures)")
    p.add_argument("--generation", type=int, default=None, metavar="N",
                   help="analyse every run up to generation N (default: its configured generations, paper 500)")
    p.add_argument("--plots", action="store_true", help="also write the figures (needs matplotlib)")
    p.add_argument("--format", choices=FORMATS, default=None, help="the figures' file format (default png; "
                   "needs --plots)")
    p.add_argument("--dpi", type=int, default=None, metavar="N", help=f"the figures' dots per inch, "
                   f"{DPI_RANGE[0]}..{DPI_RANGE[1]} (default {FIGURE_DPI}; needs --plots)")
    p.add_argument("--locomotion", action="store_true", help="also classify each run's best robot's gait "
                   "(locomotion.csv; replays one episode per run)")
    p.add_argument("--offspring", type=int, default=None, metavar="M", help="one-generation studies: analyse "
                   "offspring 0..M-1 only (default: all with their four searches), e.g. an interim look")
    p.add_argument("--interim", action="store_true", help=f"an interim look at --offspring M: the endpoints "
                   f"hold at p_holm < {INTERIM_ALPHA} (Haybittle-Peto), not {ALPHA}")
    p.add_argument("--power", type=int, default=None, metavar="M", help="one-generation studies: what M offspring "
                   "detect, and the M needed (one_generation_power.csv; simulates from the stored differences)")
    return p


def flag_rules(args):
    """(holds, refusal) of the flags on their own, in the order they are checked, before any input is read."""
    yield args.generation is None or args.generation >= 0, f"--generation must not be negative, not {args.generation}"
    yield not args.format or args.plots, "--format is for the figures: add --plots"
    yield (args.power is None or 2 <= args.power <= MAX_POWER_OFFSPRING,
           f"--power must be in 2..{MAX_POWER_OFFSPRING}, not {args.power}")
    yield (not args.interim or args.offspring is not None,
           "--interim is a look at the first offspring: add --offspring M")
    yield args.offspring is None or args.offspring >= 1, f"--offspring must be at least 1, not {args.offspring}"
    yield not args.plots or importlib.util.find_spec("matplotlib") is not None, PLOTS_EXTRA  # before any work
    yield args.dpi is None or args.plots, "--dpi is for the figures: add --plots"
    yield (args.dpi is None or DPI_RANGE[0] <= args.dpi <= DPI_RANGE[1],
           f"--dpi must be in {DPI_RANGE[0]}..{DPI_RANGE[1]}, not {args.dpi}")


def study_flag_rules(args, study_files: list[str]):
    """(holds, refusal) of the one-generation studies' flags against the inputs named."""
    for flag, value in (("--offspring", args.offspring), ("--power", args.power)):
        yield (value is None or bool(study_files),
               f"{flag} is for one-generation studies: no *.onegen.sqlite in {' '.join(args.paths)}")


def run_flag_rules(args, runs: list[Run]):
    """(holds, refusal) of the runs' flags against the runs read."""
    for flag, given in (("--generation", args.generation is not None), ("--locomotion", args.locomotion)):
        yield not given or bool(runs), f"{flag} is for runs: no results file in {' '.join(args.paths)}"


def main(argv: list[str] | None = None) -> int:
    try:
        args = parser().parse_args(argv)
        out_folder(args.out)  # refused before any input is read
        refuse_broken(flag_rules(args), AnalysisError)
        study_files = one_generation_files(args.paths)
        refuse_broken(study_flag_rules(args, study_files), AnalysisError)
        runs, interrupted = read_runs(args.paths, args.generation, allow_none=bool(study_files))
        refuse_broken(run_flag_rules(args, runs), AnalysisError)
        studies, study_notes = read_one_generation(study_files, args.offspring)
        check_same_rules(studies, runs)
        check_distinct_studies(studies)
        for line in interrupted + status_lines(runs, args.generation):
            print(line)
        runs = analysable(runs)
        if not runs and not studies:
            raise AnalysisError("no run has a complete generation yet: nothing to analyse")
        if args.locomotion and runs:
            check_locomotion_episodes(runs)
        tables, written, notes = every_table(runs, studies, study_notes, args)
        for line in notes:
            print(line)
        figures = write_outputs(args, tables, written, bool(studies))
        what = [f"{len(runs)} runs in {len(tables['summary'])} cells"] if runs else []
        what += [f"{len(tables['one_generation'])} one-generation offspring"] if study_files else []
        drawn = f" and {len(figures)} figure{'s' * (len(figures) != 1)}" if figures else ""
        print(f"analysed {' and '.join(what)}; wrote {len(written)} tables{drawn} to {args.out}")
        command.simulator_notice()  # after the work: a refusal stays one line
        return 0
    except (AnalysisError, StoreError, UsageError, OSError) as error:  # OSError: e.g. an unwritable --out
        return one_line_error("analysis.py", error)


def check_locomotion_episodes(runs: list[Run]) -> None:
    """Refuse --locomotion on episodes too short to label (every run has the same duration: check_comparable)."""
    import locomotion  # simulates (MuJoCo): loaded only for --locomotion
    try:
        locomotion.check_episode_length(runs[0].config["duration"], "--locomotion")
    except ValueError as error:
        raise AnalysisError(f"{error}, or leave out --locomotion") from None


def every_table(runs: list[Run], studies, study_notes: list[str], args) -> tuple[dict, dict, list[str]]:
    """(tables by name, the columns of those to write, notes) of the runs' and the studies' analyses."""
    tables, notes, written = {name: [] for name in (*TABLES, "locomotion", *ONE_GENERATION_TABLES,
                                                    *POWER_TABLES)}, [], {}
    if runs:
        analysed, notes = analyse(runs)
        tables.update(analysed)
        written.update(TABLES)
    if runs and args.locomotion:
        tables["locomotion"] = locomotion_table(runs, log=lambda line: print(line, flush=True))
        written["locomotion"] = locomotion_columns()
    if studies:
        rows, coinciding = one_generation_rows(studies)
        alpha, looks = INTERIM_ALPHA if args.interim else ALPHA, study_looks(studies)
        tables.update(one_generation=rows, one_generation_summary=one_generation_summary(rows),
                      one_generation_arms=one_generation_arms(rows, studies),
                      one_generation_endpoints=one_generation_endpoints(rows, alpha, looks, args.interim))
        notes += study_notes + coinciding
        written.update(ONE_GENERATION_TABLES)
    if studies and args.power is not None:
        tables["one_generation_power"] = one_generation_power(tables["one_generation"], studies, args.power)
        written.update(POWER_TABLES)
    return tables, written, notes


def write_outputs(args, tables: dict, written: dict, studies: bool) -> list[str]:
    """Write the tables (and the findings of the studies, and with --plots the figures) into --out; the figures."""
    os.makedirs(args.out, exist_ok=True)
    for name, columns in written.items():
        write_csv(os.path.join(args.out, f"{name}.csv"), columns, tables[name])
    if studies:
        with open(os.path.join(args.out, FINDINGS), "w") as file:
            file.write(findings_markdown(tables["one_generation_endpoints"], INTERIM_ALPHA if args.interim else ALPHA,
                                         args.interim))
    return plot(args.out, tables, args.format or FORMATS[0], args.dpi or FIGURE_DPI) if args.plots else []


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.default_int_handler)  # loaded: a Ctrl-C is main's to report
    sys.exit(main())
