"""Experiment tests (issue 5), merged into test_all.py by the lead."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import evolution
import reproduce
from database import ResultsStore
from genotype import from_json, gene_ids, params_vector

HERE = os.path.dirname(os.path.abspath(__file__))
TINY = ["--population", "4", "--offspring", "2", "--generations", "2", "--budget", "6", "--duration", "1.0",
        "--quiet"]


def run_tiny(out, *flags, workers=1):
    code = reproduce.main([*TINY, "--workers", str(workers), "--out", str(out), *flags])
    assert code == 0
    return sorted(os.path.join(out, f) for f in os.listdir(out) if f.endswith(".sqlite"))


def dump(path):
    store = ResultsStore.open(path)
    try:
        return store.deterministic_dump()
    finally:
        store.close()


def read_run(path):
    store = ResultsStore.open(path)
    config = store.config()
    individuals = {i: store.individual(i) for (i,) in store.db.execute("SELECT id FROM individuals")}
    evaluations = {i: store.evaluations(i) for i in individuals}
    populations = {g: store.population(g) for g in range(store.last_generation() + 1)}
    store.close()
    return config, individuals, evaluations, populations


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["sine", "cpg"])
def test_tiny_run_invariants(tmp_path, controller):
    paths = run_tiny(tmp_path, "--controller", controller, "--method", "all")
    assert len(paths) == 3
    for path in paths:
        config, individuals, evaluations, populations = read_run(path)
        method = config["method"]
        assert config["controller"] == controller
        for i, row in individuals.items():
            own = [e for e in evaluations[i] if e["kind"] != evolution.INHERITED]
            inherited = [e for e in evaluations[i] if e["kind"] == evolution.INHERITED]
            # the budget is spent exactly (or nothing at all without physical hinges)
            assert len(own) in (0, config["budget"])
            # fitness is the best own evaluation; inherited values never count
            assert row["fitness"] == max((e["fitness"] for e in own), default=0.0)
            assert all(len(e["params"]) == 3 * row["hinges"] for e in evaluations[i])
            assert all(0.0 <= p <= 1.0 for e in evaluations[i] for p in e["params"])
            if method != "inherit":
                assert not inherited
            parent = row["parent"]
            if parent is None or not own:
                continue
            parent_own = [e for e in evaluations[parent] if e["kind"] != evolution.INHERITED]
            if not parent_own:
                continue
            child_genotype, parent_genotype = from_json(row["genotype"]), from_json(individuals[parent]["genotype"])
            expected = [remapped(e["params"], parent_genotype, child_genotype) for e in parent_own]
            if method == "inherit":  # the parent's own samples with the parent's values, noise-2 priors
                assert [e["fitness"] for e in inherited] == [e["fitness"] for e in parent_own]
                assert [e["params"] for e in inherited] == expected
                assert all(e["kind"] == evolution.OWN for e in own)
            elif method == "reevaluate":  # evaluations 1-5 are the parent's 5 best, remapped
                order = sorted(range(len(parent_own)), key=lambda k: -parent_own[k]["fitness"])[:5]
                assert [e["params"] for e in own[:5]] == [expected[k] for k in order]
                assert all(e["kind"] == evolution.REEVALUATED for e in own[:5])
            else:  # evaluation 1 is the offspring genotype's own controller
                assert own[0]["params"] == params_vector(child_genotype).tolist()
        # constant population size; each generation removes the oldest
        sizes = {len(p) for p in populations.values()}
        assert sizes == {config["population"]}
        for g in range(1, len(populations)):
            before = populations[g - 1]
            born = [i for i, r in individuals.items() if r["generation"] == g]
            assert set(born) <= set(populations[g])
            removed = set(before) - set(populations[g])
            kept_old = set(before) & set(populations[g])
            assert len(removed) == config["offspring"]
            for r in removed:
                for k in kept_old:
                    a, b = individuals[r], individuals[k]
                    assert (a["generation"], a["fitness"]) <= (b["generation"], b["fitness"])


def remapped(params, parent_genotype, child_genotype):
    """Independent statement of SPEC §8's remapping, gene by gene."""
    parent_values = dict(zip(gene_ids(parent_genotype), np.reshape(params, (-1, 3)).tolist()))
    child_values = dict(zip(gene_ids(child_genotype), params_vector(child_genotype).reshape(-1, 3).tolist()))
    return [v for g in gene_ids(child_genotype) for v in parent_values.get(g, child_values[g])]


@pytest.mark.slow
def test_workers_do_not_change_results(tmp_path):
    one = run_tiny(tmp_path / "one", "--method", "inherit", workers=1)
    two = run_tiny(tmp_path / "two", "--method", "inherit", workers=2)
    assert dump(one[0]) == dump(two[0])


@pytest.mark.slow
def test_killed_run_resumes_identically(tmp_path):
    flags = [*TINY, "--method", "reevaluate", "--generations", "4", "--workers", "1"]
    reference = run_tiny(tmp_path / "reference", "--method", "reevaluate", "--generations", "4")[0]
    out = tmp_path / "killed"
    command = [sys.executable, os.path.join(HERE, "reproduce.py"), *flags, "--out", str(out)]
    process = subprocess.Popen(command, cwd=HERE)
    path = os.path.join(out, os.path.basename(reference))
    rng = np.random.default_rng()
    deadline = time.time() + 60
    while not os.path.exists(path) and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(rng.uniform(0.5, 3.0))
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert subprocess.run([*command, "--resume"], cwd=HERE).returncode == 0
    assert dump(path) == dump(reference)


@pytest.mark.slow
def test_dask_cluster_gives_identical_results(tmp_path):
    distributed = pytest.importorskip("distributed", reason="the optional extra 'distributed' is not installed")
    local = run_tiny(tmp_path / "local", "--method", "reevaluate")[0]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                                  processes=True) as cluster:
        dask = run_tiny(tmp_path / "dask", "--method", "reevaluate", "--scheduler", cluster.scheduler_address)[0]
    assert dump(local) == dump(dask)


@pytest.mark.parametrize("flags, message", [
    (["--terrain", "moon"], "moon"),
    (["--method", "inherit,copy"], "copy"),
    (["--controller", "neat"], "neat"),
    (["--population", "0"], "population"),
    (["--offspring", "50", "--population", "10"], "offspring"),
    (["--budget", "3", "--method", "reevaluate"], "budget"),
    (["--generations", "-1"], "generations"),
    (["--workers", "0"], "workers"),
    (["--duration", "nan"], "duration"),
    (["--population", "many"], "population"),
])
def test_bad_input_exits_2_with_one_line(flags, message, tmp_path):
    result = subprocess.run([sys.executable, os.path.join(HERE, "reproduce.py"), *flags, "--out", str(tmp_path)],
                            capture_output=True, text=True, cwd=HERE)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and message in result.stderr
    assert "Traceback" not in result.stderr
    assert not os.listdir(tmp_path)


def test_existing_and_foreign_results_are_refused_and_kept(tmp_path):
    foreign = tmp_path / "sine-flat-none-run00.sqlite"
    foreign.write_bytes(b"not a database, but somebody's data")
    for flags in ([], ["--resume"]):
        result = subprocess.run([sys.executable, os.path.join(HERE, "reproduce.py"), *TINY, "--method", "none",
                                 "--out", str(tmp_path), *flags], capture_output=True, text=True, cwd=HERE)
        assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
        assert foreign.read_bytes() == b"not a database, but somebody's data"


@pytest.mark.slow
def test_resume_refuses_other_flags_and_skips_complete_runs(tmp_path):
    path = run_tiny(tmp_path, "--method", "none")[0]
    before = dump(path)
    assert reproduce.main([*TINY, "--method", "none", "--out", str(tmp_path), "--resume", "--budget", "7"]) == 2
    assert reproduce.main([*TINY, "--method", "none", "--out", str(tmp_path)]) == 2
    assert reproduce.main([*TINY, "--method", "none", "--out", str(tmp_path), "--resume"]) == 0
    assert dump(path) == before
