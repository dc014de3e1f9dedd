"""Fidelity study of a fast physics setting (issue 8), merged into test_all.py by the lead. The candidate
misses the bar, so there is no --physics fast and no fast-mode test (see bench_physics.py)."""

import pytest

import bench_physics
from bench_physics import CONTROLLER, BODY, episode_summary, read_rows, stream
from evolution import Config, body_evaluator
from genotype import gene_ids, random_genotype
from simulation import PHYSICS


def test_candidate_divides_the_control_period_and_stays_out_of_the_experiment():
    assert bench_physics.CANDIDATE.steps_per_call * bench_physics.CANDIDATE.timestep == pytest.approx(0.05)
    assert "fast" not in PHYSICS  # it misses the bar (README): --physics fast is refused
    with pytest.raises(ValueError, match="--physics"):
        Config(physics="fast")


def _rows(terrain, paper, fast, wall=(2.0, 0.5)):
    rows = []
    for i, (p, f) in enumerate(zip(paper, fast)):
        for physics, fitness, seconds in (("paper", p, wall[0]), ("fast", f, wall[1])):
            rows.append({"terrain": terrain, "body": i // 2, "controller_index": i % 2,
                         "controller": ("sine", "cpg")[i % 2], "physics": physics,
                         "fitness": fitness, "failed": fitness is None, "zeroed": fitness == 0.0,
                         "wall_s": seconds, "cpu_s": seconds / 2})
    for row in rows:
        row["fitness"] = row["fitness"] or 0.0
    return rows


def test_episode_summary_figures():
    paper = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    same_order = episode_summary(_rows("flat", paper, [2 * p for p in paper]))["flat"]
    assert same_order["spearman"] == pytest.approx(1.0)
    assert same_order["median_abs_diff"] == pytest.approx(0.35)
    assert same_order["wall_ratio"] == pytest.approx(4.0) and same_order["cpu_ratio"] == pytest.approx(4.0)
    assert same_order["bodies"] == 3 and same_order["episodes"] == 6 and same_order["passes"]
    reversed_order = episode_summary(_rows("hills", paper, paper[::-1]))["hills"]
    assert reversed_order["spearman"] == pytest.approx(-1.0) and not reversed_order["passes"]
    failing = episode_summary(_rows("steps", paper, [None, 0.0, 0.3, 0.4, 0.5, 0.6]))["steps"]
    assert failing["failed_paper"] == 0 and failing["failed_fast"] == pytest.approx(1 / 6)
    assert failing["zeroed_fast"] == pytest.approx(1 / 6) and not failing["passes"]
    assert failing["zero_flips"] == pytest.approx(2 / 6) and failing["spearman_scored"] == pytest.approx(1.0)
    assert same_order["spearman_sine"] == same_order["spearman_cpg"] == pytest.approx(1.0)
    slow = episode_summary(_rows("rugged", paper, paper, wall=(1.0, 0.5)))["rugged"]
    assert slow["spearman"] == pytest.approx(1.0) and not slow["passes"]  # only 2× faster


@pytest.mark.slow
def test_study_runs_end_to_end_on_a_tiny_sample(tmp_path, capsys):
    out = str(tmp_path / "physics.csv")
    lines = []
    episodes, learning = bench_physics.bench_physics(bodies=2, controllers=2, terrains=("flat", "steps"),
                                                     learning_bodies=1, budget=3, duration=1.0, workers=1,
                                                     out=out, log=lines.append)
    rows = read_rows(out)
    assert len(rows) == 2 * 2 * 2 * 2  # terrains × bodies × controllers × settings
    recomputed = episode_summary(rows)  # the figures can be recomputed from the CSV
    assert set(recomputed) == set(episodes) == {"flat", "steps"}
    for terrain, figures in recomputed.items():
        assert figures == pytest.approx(episodes[terrain], nan_ok=True)  # NaN: too few episodes to rank
    assert learning["bodies"] == 1
    assert lines[0].startswith("job 1/5") and "learning, 1 bodies" in lines[-1]
    # a row is the episode of its seeded body and controller through the experiment's evaluation path
    row = next(r for r in rows if r["physics"] == "paper" and r["terrain"] == "steps" and r["controller_index"] == 1)
    genotype = random_genotype(stream(0, BODY, row["body"]))
    x = stream(0, CONTROLLER, row["body"], 1).random(3 * len(gene_ids(genotype)))
    evaluate = body_evaluator(genotype, Config(controller="cpg", terrain="steps", duration=1.0))
    assert row["fitness"] == evaluate(x).fitness
    fast = next(r for r in rows if r["physics"] == "fast" and all(r[k] == row[k] for k in ("terrain", "body",
                                                                                           "controller_index")))
    assert fast["fitness"] != row["fitness"]  # the workers simulated the candidate …
    assert "fast" not in PHYSICS  # … which never reaches this process's experiment
    (learned,) = read_rows(bench_physics.learning_path(out))
    assert learned["budget"] == 3 and learned["controller"] == "sine"
    assert bench_physics.main(["--from", out]) == 0
    assert "learning, 1 bodies" in capsys.readouterr().out
