"""Analysis and study tests (issue 6), merged into test_all.py by the lead."""
import csv
import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest
from scipy.stats import mannwhitneyu

import analysis
import reproduce
import studies
from analysis import a12, holm, magnitude, mann_whitney, stars
from database import ResultsStore
from evolution import INHERITED, Config, body_evaluator, learn, stream
from genotype import from_json

HERE = os.path.dirname(os.path.abspath(__file__))
TINY = ["--population", "4", "--offspring", "2", "--generations", "2", "--budget", "4", "--reevaluated", "2",
        "--duration", "0.4", "--runs", "2", "--method", "all", "--workers", "1", "--quiet"]
RANDOM, ROBOTS, ITERATIONS = 3, 2, 5
LEARNING_DELTA = ["--study", "learning-delta", "--random", str(RANDOM), "--quiet"]
LONGER_BUDGET = ["--study", "longer-budget", "--robots", str(ROBOTS), "--iterations", str(ITERATIONS), "--quiet"]


# ### Statistics against known values

def test_mann_whitney_known_values():
    # no overlap, 5 + 5: U = 0 and the exact two-sided p = 2 / C(10, 5)
    assert mann_whitney([1, 2, 3, 4, 5], [6, 7, 8, 9, 10]) == (0.0, 2 / 252)
    # with ties: U of a counts a > b once and a = b half (1·½ + 1 + ½ + 2 = 4)
    U, p = mann_whitney([1, 2, 3, 4, 5], [3, 4, 6, 7, 8])
    assert U == 4.0
    assert p == pytest.approx(mannwhitneyu([3, 4, 6, 7, 8], [1, 2, 3, 4, 5], alternative="two-sided").pvalue)
    assert 0.05 < p < 0.2


def test_a12_hand_example_and_relation_to_U():
    # pairs of a=[1,2,3] with b=[2,2,4]: 1 wins none; 2 ties twice (2 × ½); 3 beats both 2s -> 3 / 9
    assert a12([1, 2, 3], [2, 2, 4]) == pytest.approx(1 / 3)
    assert a12([2, 2, 4], [1, 2, 3]) == pytest.approx(2 / 3)
    rng = np.random.default_rng(3)
    a, b = rng.integers(0, 5, 12), rng.integers(0, 5, 9)  # many ties
    assert a12(a, b) == pytest.approx(mann_whitney(a, b)[0] / (12 * 9))


def test_magnitude_labels_symmetric():
    for A, label in [(0.5, "negligible"), (0.559, "negligible"), (0.56, "small"), (0.639, "small"),
                     (0.64, "medium"), (0.709, "medium"), (0.71, "large"), (1.0, "large")]:
        assert magnitude(A) == label
        assert magnitude(1 - A) == label
    assert magnitude(1 / 3) == "medium"


def test_holm_hand_example():
    # sorted 0.01, 0.03, 0.04 -> 3·0.01, 2·0.03, max(1·0.04, 0.06): in input order
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5, 0.6]) == pytest.approx([1.0, 1.0])  # capped at 1
    assert holm([0.02]) == pytest.approx([0.02])


def test_paper_stars():
    assert [stars(p) for p in (0.0009, 0.001, 0.0099, 0.01, 0.049, 0.05, 0.9)] == \
        ["***", "**", "**", "*", "*", "ns", "ns"]


# ### A tiny real experiment, its studies and its analysis (once per module)

@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    root = tmp_path_factory.mktemp("analysis")
    runs = root / "runs"
    assert reproduce.main([*TINY, "--out", str(runs)]) == 0
    assert studies.main([*LEARNING_DELTA, "--from", str(runs), "--workers", "1"]) == 0
    assert studies.main([*LONGER_BUDGET, "--from", str(runs), "--workers", "1"]) == 0
    out = root / "tables"
    assert analysis.main([str(runs), "--out", str(out), "--plots"]) == 0
    return runs, out


def read_csv(path):
    with open(path, newline="") as file:
        rows = list(csv.reader(file))
    return rows[0], [dict(zip(rows[0], row)) for row in rows[1:]]


def run_files(runs):
    return sorted(str(runs / f) for f in os.listdir(runs) if f.endswith(".sqlite")
                  and not f.endswith(studies.STUDY_SUFFIX))


def cell(row):
    return row["controller"], row["terrain"], row["method"]


@pytest.mark.slow
def test_every_table_has_its_documented_columns(experiment):
    _, out = experiment
    for name, columns in analysis.TABLES.items():
        header, rows = read_csv(out / f"{name}.csv")
        assert tuple(header) == columns
        assert rows, f"{name}.csv is empty"
        for column in columns:
            assert column in analysis.__doc__, f"{name}.csv column {column} is not documented"


@pytest.mark.slow
def test_performance_tables_match_the_stored_runs(experiment):
    runs, out = experiment
    _, rows = read_csv(out / "runs.csv")
    assert len(rows) == 6
    best = {}
    for row in rows:
        store = ResultsStore.open(row["path"])
        individuals = [store.individual(i) for (i,) in store.db.execute("SELECT id FROM individuals")]
        own = sum(len([e for e in store.evaluations(i["id"]) if e["kind"] != INHERITED]) for i in individuals)
        store.close()
        assert float(row["best_fitness"]) == max(i["fitness"] for i in individuals)
        assert int(row["individuals"]) == len(individuals) == 4 + 2 * 2
        assert int(row["evaluations"]) == own
        assert row["complete"] == "1" and row["generation"] == "2"
        best.setdefault(cell(row), []).append(float(row["best_fitness"]))
    _, summary = read_csv(out / "summary.csv")
    assert len(summary) == 3
    for row in summary:
        values = best[cell(row)]
        assert int(row["n"]) == 2
        assert float(row["median"]) == pytest.approx(np.median(values))
        assert float(row["q1"]) == pytest.approx(np.percentile(values, 25))
        assert float(row["max"]) == max(values)
    _, comparisons = read_csv(out / "comparisons.csv")
    assert [(r["method_a"], r["method_b"]) for r in comparisons] == \
        [("none", "inherit"), ("none", "reevaluate"), ("inherit", "reevaluate")]
    ps = []
    for row in comparisons:
        a, b = best[row["controller"], row["terrain"], row["method_a"]], best[row["controller"], row["terrain"],
                                                                              row["method_b"]]
        expected = mannwhitneyu(a, b, alternative="two-sided")
        assert float(row["U"]) == expected.statistic and float(row["p"]) == pytest.approx(expected.pvalue)
        assert float(row["A12"]) == pytest.approx(float(row["U"]) / (len(a) * len(b)))
        assert row["stars"] == stars(float(row["p"])) and row["magnitude"] == magnitude(float(row["A12"]))
        ps.append(float(row["p"]))
    assert [float(r["p_holm"]) for r in comparisons] == pytest.approx(holm(ps))


@pytest.mark.slow
def test_learning_delta_matches_the_stored_samples(experiment):
    runs, out = experiment
    _, per_run = read_csv(out / "learning_delta_runs.csv")
    assert len(per_run) == 6 * 3  # every run, generations 0..2
    path = run_files(runs)[0]
    store = ResultsStore.open(path)
    config = store.config()
    study = sqlite3.connect(studies.study_path(path))
    for g in range(3):
        deltas = []
        for i in store.population(g):
            samples = [f for (f,) in study.execute("SELECT fitness FROM random_samples WHERE individual = ?", (i,))]
            assert len(samples) in (0, RANDOM)  # nothing for a body without hinges
            deltas.append(store.individual(i)["fitness"] - max(samples, default=0.0))
        row, = [r for r in per_run if (r["method"], r["run"], r["generation"]) ==
                (config["method"], str(config["run"]), str(g))]
        assert float(row["delta"]) == pytest.approx(np.mean(deltas)) and int(row["robots"]) == 4
    # the stored random controllers are the documented stream's draws, evaluated on the run's own body
    i, idx, fitness = study.execute("SELECT individual, idx, fitness FROM random_samples ORDER BY 1, 2").fetchone()
    row = store.individual(i)
    genotype, cfg = from_json(row["genotype"]), Config(**config)
    X = stream(cfg, row["generation"], i, studies.RANDOM_CONTROLLERS).random((RANDOM, 3 * row["hinges"]))
    assert body_evaluator(genotype, cfg)(X[idx]).fitness == fitness
    store.close()
    study.close()
    _, aggregated = read_csv(out / "learning_delta.csv")
    for row in aggregated:
        values = [float(r["delta"]) for r in per_run if cell(r) == cell(row) and r["generation"] == row["generation"]]
        assert int(row["runs"]) == len(values) == 2
        assert float(row["mean"]) == pytest.approx(np.mean(values))
        assert float(row["std"]) == pytest.approx(np.std(values, ddof=1))


@pytest.mark.slow
def test_longer_budget_matches_the_stored_samples(experiment):
    runs, out = experiment
    curves = {}
    for path in run_files(runs):
        method = json.loads(ResultsStore.open(path).meta()["config"])["method"]
        study = sqlite3.connect(studies.study_path(path))
        robots = study.execute("SELECT robot FROM longer_robots").fetchall()
        assert len(robots) == ROBOTS
        for (robot,) in robots:
            random = [f for (f,) in study.execute(
                "SELECT fitness FROM longer_samples WHERE robot = ? AND search = 'random' ORDER BY idx", (robot,))]
            bo = [f for (f,) in study.execute(
                "SELECT fitness FROM longer_samples WHERE robot = ? AND search = 'bo' ORDER BY idx", (robot,))]
            assert len(random) == len(bo) == ITERATIONS
            best = max(random + bo)
            if best > 0:
                curves.setdefault(method, []).append(
                    [(max(bo[:t]) - max(random[:t])) / best for t in range(1, ITERATIONS + 1)])
        study.close()
    _, rows = read_csv(out / "longer_budget.csv")
    for method, robots in curves.items():
        pooled = [r for r in rows if cell(r) == ("all", "all", method)]
        assert [int(r["iteration"]) for r in pooled] == list(range(1, ITERATIONS + 1))
        for r in pooled:
            values = np.array(robots)[:, int(r["iteration"]) - 1]
            assert int(r["robots"]) == len(values)
            assert float(r["mean"]) == pytest.approx(values.mean())
            assert float(r["q75"]) == pytest.approx(np.percentile(values, 75))


@pytest.mark.slow
def test_longer_budget_bo_is_evolution_learn_from_scratch(experiment):
    runs, _ = experiment
    path = run_files(runs)[0]
    store = ResultsStore.open(path)
    config = Config(**store.config())
    study = sqlite3.connect(studies.study_path(path))
    robot, i = study.execute("SELECT robot, individual FROM longer_robots ORDER BY robot").fetchone()
    stored = study.execute("SELECT params, fitness FROM longer_samples WHERE robot = ? AND search = 'bo'"
                           " ORDER BY idx", (robot,)).fetchall()
    learned = learn(studies.bo_search(config, robot, from_json(store.individual(i)["genotype"]), ITERATIONS))
    assert [(s.x.tolist(), s.fitness) for s in learned.individual.samples] == [(json.loads(p), f) for p, f in stored]
    assert i in store.population(store.last_generation())
    store.close()
    study.close()


@pytest.mark.slow
def test_parent_distance_counts_match_the_stored_individuals(experiment):
    runs, out = experiment
    _, rows = read_csv(out / "parent_distance.csv")
    expected = {}
    for path in run_files(runs):
        store = ResultsStore.open(path)
        method = store.config()["method"]
        individuals = {i["id"]: i for i in (store.individual(i) for (i,) in store.db.execute("SELECT id FROM individuals"))}
        store.close()
        counts = expected.setdefault(method, {d: [0, 0] for d in analysis.DISTANCES})
        for child in individuals.values():
            if child["parent"] is not None:
                d = analysis.DISTANCES[min(child["parent_distance"], 5)]
                counts[d][0] += 1
                counts[d][1] += child["fitness"] > individuals[child["parent"]]["fitness"]
    for row in rows:
        assert [int(row["offspring"]), int(row["fitter"])] == expected[row["method"]][row["distance"]]
    assert sum(int(r["offspring"]) for r in rows) == 6 * 2 * 2  # every offspring counted once


@pytest.mark.slow
def test_plots_are_non_empty_pngs(experiment):
    _, out = experiment
    for name in analysis.FIGURES:
        with open(out / name, "rb") as file:
            data = file.read()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


# ### Resuming the studies

def study_rows(path):
    db = sqlite3.connect(studies.study_path(path))
    tables = ("meta", "random_robots", "random_samples", "longer_robots", "longer_samples")
    rows = {table: db.execute(f"SELECT * FROM {table} ORDER BY 1, 2").fetchall() for table in tables}
    db.close()
    return rows


@pytest.mark.slow
def test_studies_resume_after_interruption_with_the_same_results(experiment, tmp_path):
    runs, _ = experiment
    path = run_files(runs)[0]
    copy = tmp_path / os.path.basename(path)
    shutil.copy(path, copy)
    shutil.copy(studies.study_path(path), studies.study_path(str(copy)))
    complete = study_rows(path)
    # what an interrupted study leaves: whole robots committed, the rest not (one transaction per robot)
    db = sqlite3.connect(studies.study_path(str(copy)))
    later = [i for (i,) in db.execute("SELECT individual FROM random_robots ORDER BY individual")][3:]
    db.executemany("DELETE FROM random_samples WHERE individual = ?", [(i,) for i in later])
    db.executemany("DELETE FROM random_robots WHERE individual = ?", [(i,) for i in later])
    db.execute("DELETE FROM longer_samples WHERE robot = 1 OR (robot = 0 AND search = 'bo')")
    db.commit()
    db.close()
    assert study_rows(str(copy)) != complete
    # resumed with a different worker count: the results do not depend on it
    assert studies.main([*LEARNING_DELTA, "--from", str(copy), "--workers", "2"]) == 0
    assert studies.main([*LONGER_BUDGET, "--from", str(copy), "--workers", "2"]) == 0
    assert study_rows(str(copy)) == complete
    # resuming with other parameters would mix two studies in one file
    assert studies.main(["--study", "learning-delta", "--random", "4", "--from", str(copy), "--quiet"]) == 2


@pytest.mark.slow
def test_killed_study_resumes_to_the_same_results(experiment, tmp_path):
    runs, _ = experiment
    copy = copy_runs(runs, tmp_path / "runs")
    command = [sys.executable, "reproduce.py", *LEARNING_DELTA, "--from", str(copy), "--workers", "1"]
    process = subprocess.Popen(command, cwd=HERE)
    first = studies.study_path(run_files(copy)[0])
    deadline = time.time() + 60
    while time.time() < deadline and stored_robots(first) < 1:
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)  # the hardest interruption: no clean-up at all
    assert process.wait() == -signal.SIGKILL
    assert stored_robots(first) >= 1
    assert not os.path.exists(studies.study_path(run_files(copy)[-1]))  # killed early: later runs not started
    assert studies.main([*LEARNING_DELTA, "--from", str(copy), "--workers", "1"]) == 0
    for original, resumed in zip(run_files(runs), run_files(copy)):
        a, b = study_rows(original), study_rows(resumed)
        assert a["random_samples"] == b["random_samples"] and a["random_robots"] == b["random_robots"]


def stored_robots(path):
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            return db.execute("SELECT COUNT(*) FROM random_robots").fetchone()[0]
        finally:
            db.close()
    except sqlite3.Error:  # not created yet
        return 0


def test_study_command_line_errors(tmp_path, capsys):
    assert studies.main(["--study", "learning-delta", "--from", str(tmp_path)]) == 2
    assert "no results files" in capsys.readouterr().err
    assert studies.main(["--study", "longer-budget", "--random", "3", "--from", str(tmp_path)]) == 2
    assert "does not apply" in capsys.readouterr().err
    assert studies.main(["--study", "physics", "--from", str(tmp_path)]) == 2
    assert reproduce.main(["--study", "nonsense", "--from", str(tmp_path)]) == 2


# ### Bad, incomplete and missing input

def test_empty_and_foreign_input_is_a_one_line_error(tmp_path, capsys):
    assert analysis.main([str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    assert "no results files" in capsys.readouterr().err
    (tmp_path / "notes.sqlite").write_text("not a database")
    assert analysis.main([str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "notes.sqlite" in err


def copy_runs(runs, target, keep=lambda name: True):
    os.makedirs(target)
    for path in run_files(runs):
        if keep(os.path.basename(path)):
            shutil.copy(path, target / os.path.basename(path))
    return target


@pytest.mark.slow
def test_different_physics_or_the_same_run_twice_is_refused(experiment, tmp_path, capsys):
    runs, _ = experiment
    mixed = copy_runs(runs, tmp_path / "mixed")
    db = sqlite3.connect(run_files(mixed)[0])
    config = json.loads(db.execute("SELECT value FROM meta WHERE key = 'config'").fetchone()[0])
    db.execute("UPDATE meta SET value = ? WHERE key = 'config'", (json.dumps({**config, "physics": "fast"}),))
    db.commit()
    db.close()
    assert analysis.main([str(mixed), "--out", str(tmp_path / "out")]) == 2
    assert "physics" in capsys.readouterr().err
    assert analysis.main([str(runs), run_files(mixed)[1], "--out", str(tmp_path / "out")]) == 2
    assert "same run" in capsys.readouterr().err


@pytest.mark.slow
def test_incomplete_and_missing_runs_are_reported_and_analysed_as_far_as_they_go(experiment, tmp_path, capsys):
    runs, _ = experiment
    partial = copy_runs(runs, tmp_path / "partial", keep=lambda name: name != "sine-flat-inherit-run01.sqlite")
    interrupted = str(partial / "sine-flat-none-run01.sqlite")
    db = sqlite3.connect(interrupted)  # as if killed during generation 2: its robots stored, the generation not
    db.execute("DELETE FROM populations WHERE generation = 2")
    db.execute("DELETE FROM generations WHERE generation = 2")
    db.commit()
    db.close()
    out = tmp_path / "out"
    assert analysis.main([str(partial), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "incomplete: sine-flat-none run 1: generation 1 of 2" in printed
    assert "missing: sine-flat-inherit run 1" in printed
    _, rows = read_csv(out / "runs.csv")
    row, = [r for r in rows if r["path"] == interrupted]
    store = ResultsStore.open(interrupted)
    born = store.db.execute("SELECT MAX(fitness), COUNT(*) FROM individuals WHERE generation <= 1").fetchone()
    store.close()
    assert (row["complete"], row["generation"]) == ("0", "1")
    assert (float(row["best_fitness"]), int(row["individuals"])) == born
    _, summary = read_csv(out / "summary.csv")
    assert {cell(r): int(r["n"]) for r in summary}[("sine", "flat", "inherit")] == 1
    # --generation analyses every run up to the generation asked
    assert analysis.main([str(runs), "--out", str(out), "--generation", "0"]) == 0
    _, rows = read_csv(out / "runs.csv")
    assert {r["generation"] for r in rows} == {"0"} and {r["individuals"] for r in rows} == {"4"}
