"""Fidelity study of a fast physics setting (issue 8): does a cheaper integrator/timestep (CANDIDATE,
implicitfast at 2 ms, called "fast" in the rows) rank robots and controllers as the paper's physics
(SPEC §2: RK4 at 1 ms) does, and how much cheaper is it? Result (README; 99 bodies × 5 controllers
per terrain): 7× cheaper, but Spearman 0.911 / 0.897 / 0.908 / 0.781 on flat / hills / steps / rugged,
below 0.9 on hills and rugged, so the experiment has no --physics fast.

    python bench_physics.py                                    # the full study: 4 terrains × 200 bodies × 5 controllers
    python bench_physics.py --bodies 50 --out physics.csv      # smaller; per-episode rows in physics.csv
    python bench_physics.py --from physics.csv                 # recompute the figures from stored rows

Part 1, episodes: per terrain, random bodies (genotype.random_genotype, seeded by body index)
× random controllers (x uniform in [0, 1]^(3·genotype hinges); sine and CPG alternate), each episode run
under both settings through evolution.body_evaluator, the experiment's one evaluation path. Per
terrain: Spearman rank correlation of fitness, median |difference|, the rate of failed episodes
(unstable simulation) and of zeroed ones (fell off, or > 1 outlier step) under each, and the
median per-episode ratio of wall time and of CPU time (paper / fast, the same episode).
Part 2, learning: for a few random bodies, best-of-budget BO learned under fast and re-evaluated
under paper, against learning under paper directly (evolution.learn with the same seeds).

The bar (issue 8): Spearman ≥ 0.9 on every terrain, no more failures than paper, ≥ 3× less time.
Start reading at bench_physics; episode_rows and learning_row are what the workers run.
"""
from __future__ import annotations

import argparse
import csv
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

for variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # parallelism is across bodies
    os.environ.setdefault(variable, "1")

import numpy as np
from scipy.stats import spearmanr

from evolution import CONTROLLERS, Config, LearningTask, body_evaluator, format_duration, learn
from genotype import develop, gene_ids, params_vector, random_genotype
from simulation import FELL_OFF_Z, MAX_OUTLIERS, PHYSICS, Physics, outlier_count
from terrains import TERRAINS

SETTINGS = ("paper", "fast")  # the reference first: compared setting = SETTINGS[1]
# The candidate: the cheapest setting with ≥ 3× speed-up and the best fidelity in a screening of
# Euler, implicitfast and RK4 at 1-5 ms. It misses the Spearman bar, so simulation.PHYSICS leaves it
# out and the experiment cannot select it; only this study's worker processes add it (add_candidate).
CANDIDATE = Physics(timestep=0.002, integrator="implicitfast")
SPEARMAN_BAR = 0.9  # issue 8: rank correlation of fitness on every terrain
SPEEDUP_BAR = 3.0  # issue 8: paper / fast time per episode
BODY, CONTROLLER, LEARNING_BODY = 0, 1, 2  # purposes of the random streams, as in evolution.stream


def stream(seed: int, purpose: int, *index: int) -> np.random.Generator:
    return np.random.default_rng([seed, purpose, *index])


def add_candidate() -> None:
    """Initialiser of the study's workers: the candidate as PHYSICS["fast"], unless the experiment has one."""
    PHYSICS.setdefault("fast", CANDIDATE)


### Part 1: the same random episodes under both settings

EPISODE_COLUMNS = ("terrain", "body", "modules", "hinges", "controller_index", "controller", "physics",
                   "fitness", "failed", "fell_off", "outliers", "zeroed", "wall_s", "cpu_s")


def episode_rows(terrain: str, body: int, controllers: int, duration: float, seed: int) -> list[dict]:
    """Body `body` on `terrain` with `controllers` random controllers, each run under every setting
    (alternately, so that a drift of the machine's load hits both alike)."""
    genotype = random_genotype(stream(seed, BODY, body))
    body_plan, n_genes = develop(genotype), len(gene_ids(genotype))
    rows = []
    for c in range(controllers):
        controller = CONTROLLERS[c % len(CONTROLLERS)]
        x = stream(seed, CONTROLLER, body, c).random(3 * n_genes)
        for physics in SETTINGS:
            evaluate = body_evaluator(genotype, Config(controller=controller, terrain=terrain, duration=duration,
                                                       physics=physics))
            if evaluate is None:  # no hinges: nothing to compare
                return []
            wall, cpu = time.perf_counter(), time.process_time()
            episode = evaluate(x)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            fell_off = bool(episode.trajectory[-1, 2] < FELL_OFF_Z)
            outliers = 0 if episode.failed else outlier_count(episode.trajectory)
            rows.append({"terrain": terrain, "body": body, "modules": body_plan.n_modules,
                         "hinges": len(body_plan.hinges), "controller_index": c, "controller": controller, "physics": physics,
                         "fitness": episode.fitness, "failed": episode.failed, "fell_off": fell_off,
                         "outliers": outliers, "zeroed": not episode.failed and (fell_off or outliers > MAX_OUTLIERS),
                         "wall_s": wall, "cpu_s": cpu})
    return rows


def episode_summary(rows: list[dict]) -> dict[str, dict]:
    """{terrain: figures} from episode rows (as returned, or as read back from the CSV)."""
    summary = {}
    for terrain in dict.fromkeys(r["terrain"] for r in rows):
        by = {s: {(r["body"], r["controller_index"]): r for r in rows if r["terrain"] == terrain and r["physics"] == s}
              for s in SETTINGS}
        keys = sorted(by[SETTINGS[0]].keys() & by[SETTINGS[1]].keys())
        paper, fast = ([by[s][k] for k in keys] for s in SETTINGS)
        fitness = np.array([[r["fitness"] for r in paper], [r["fitness"] for r in fast]])  # (2, n)
        controller = np.array([r["controller"] for r in paper])
        moved = (fitness != 0).all(axis=0)  # scored under both: neither zeroed nor failed
        figures = {"episodes": len(keys), "bodies": len({k[0] for k in keys}), "spearman": _spearman(fitness),
                   "median_abs_diff": float(np.median(np.abs(fitness[0] - fitness[1]))),
                   "spearman_sine": _spearman(fitness[:, controller == "sine"]),
                   "spearman_cpg": _spearman(fitness[:, controller == "cpg"]),
                   "spearman_scored": _spearman(fitness[:, moved]),  # the rank order apart from the zeroing rules
                   "zero_flips": float(np.mean((fitness[0] == 0) != (fitness[1] == 0)))}  # 0 under one setting only
        for setting, episodes in zip(SETTINGS, (paper, fast)):
            figures[f"failed_{setting}"] = float(np.mean([r["failed"] for r in episodes]))
            figures[f"zeroed_{setting}"] = float(np.mean([r["zeroed"] for r in episodes]))
        for clock in ("wall", "cpu"):
            figures[f"{clock}_ratio"] = float(np.median([p[f"{clock}_s"] / f[f"{clock}_s"] for p, f in zip(paper, fast)]))
            figures[f"{clock}_paper_s"] = float(np.median([p[f"{clock}_s"] for p in paper]))
        figures["passes"] = bool(figures["spearman"] >= SPEARMAN_BAR and figures["wall_ratio"] >= SPEEDUP_BAR
                                 and figures["failed_fast"] <= figures["failed_paper"]
                                 and figures["zeroed_fast"] + figures["failed_fast"]
                                 <= figures["zeroed_paper"] + figures["failed_paper"])
        summary[terrain] = figures
    return summary


def _spearman(fitness: np.ndarray) -> float:
    """Rank correlation of the two rows of (2, n) fitness; NaN for fewer than 3 episodes."""
    return float(spearmanr(fitness[0], fitness[1])[0]) if fitness.shape[1] > 2 else float("nan")


### Part 2: learning under fast, judged under paper

LEARNING_COLUMNS = ("terrain", "body", "hinges", "controller", "budget", "learned_fast", "fast_best_under_paper",
                    "learned_paper", "fast_seconds", "paper_seconds")


def learning_row(terrain: str, body: int, controller: str, budget: int, duration: float, seed: int) -> dict:
    """One random body learned under each setting with the same BO seed; fast's best re-run under paper."""
    genotype = random_genotype(stream(seed, LEARNING_BODY, body))
    row = {"terrain": terrain, "body": body, "hinges": len(develop(genotype).hinges), "controller": controller,
           "budget": budget}
    best = {}
    for physics in SETTINGS:
        config = Config(controller=controller, terrain=terrain, budget=budget, duration=duration, physics=physics,
                        seed=seed)
        learned = learn(LearningTask(config, body, 0, body, None, genotype, first=(params_vector(genotype),)))
        best[physics] = max(learned.individual.own_samples, key=lambda s: s.fitness, default=None)
        row[f"learned_{physics}"] = learned.individual.fitness
        row[f"{physics}_seconds"] = learned.seconds
    evaluate = body_evaluator(genotype, Config(controller=controller, terrain=terrain, duration=duration))
    row["fast_best_under_paper"] = 0.0 if evaluate is None else evaluate(best["fast"].x).fitness
    return row


def learning_summary(rows: list[dict]) -> dict:
    """Medians and rank correlation over the bodies with hinges (the others score 0 under both)."""
    rows = [r for r in rows if r["hinges"] > 0]
    judged, direct = (np.array([r[k] for r in rows], dtype=float) for k in ("fast_best_under_paper", "learned_paper"))
    return {"bodies": len(rows), "median_fast_under_paper": float(np.median(judged)),
            "median_paper": float(np.median(direct)), "median_difference": float(np.median(judged - direct)),
            "median_learned_fast": float(np.median([r["learned_fast"] for r in rows])),
            "spearman": _spearman(np.array([judged, direct])),
            "time_ratio": float(np.median([r["paper_seconds"] / r["fast_seconds"] for r in rows]))}


### Running, in parallel

def bench_physics(bodies: int = 200, controllers: int = 5, terrains=TERRAINS, learning_bodies: int = 20,
                  budget: int = 30, duration: float = 30.0, workers: int = 2, seed: int = 0,
                  out: str | None = None, log=None) -> tuple[dict, dict | None]:
    """Run both parts, writing per-episode rows to `out` (and learning rows beside it) as they
    arrive; print (or pass each line to `log`) and return (episode summary per terrain, learning summary)."""
    log = log or (lambda line: print(line, flush=True))
    jobs = [(learning_row, (terrains[b % len(terrains)], b, CONTROLLERS[b % len(CONTROLLERS)], budget, duration,
                             seed)) for b in range(learning_bodies)]  # the long jobs first
    jobs += [(episode_rows, (t, b, controllers, duration, seed)) for b in range(bodies) for t in terrains]
    episodes, learning = [], []
    writers = _csv_writers(out)
    started = time.perf_counter()
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=add_candidate) as pool:
        futures = [pool.submit(function, *arguments) for function, arguments in jobs]
        try:
            for done, future in enumerate(as_completed(futures), 1):
                result = future.result()
                rows, kind = (result, "episodes") if isinstance(result, list) else ([result], "learning")
                (episodes if kind == "episodes" else learning).extend(rows)
                if writers:
                    writers[kind](rows)
                elapsed = time.perf_counter() - started
                log(f"job {done}/{len(jobs)}  episodes {len(episodes)}  learned {len(learning)}  "
                    f"{elapsed:.0f} s  eta {format_duration(elapsed / done * (len(jobs) - done))}")
        except BaseException:
            for future in futures:
                future.cancel()
            raise
    summary = episode_summary(episodes), (learning_summary(learning) if learning else None)
    log(report(*summary))
    return summary


def _csv_writers(out: str | None) -> dict | None:
    """{kind: write(rows)} appending to OUT and OUT-learning.csv, each with a header."""
    if out is None:
        return None
    writers = {}
    for kind, path, columns in (("episodes", out, EPISODE_COLUMNS),
                                ("learning", learning_path(out), LEARNING_COLUMNS)):
        handle = open(path, "w", newline="")
        writer = csv.DictWriter(handle, columns)
        writer.writeheader()

        def write(rows, writer=writer, handle=handle):
            writer.writerows(rows)
            handle.flush()
        writers[kind] = write
    return writers


def learning_path(out: str) -> str:
    return os.path.splitext(out)[0] + "-learning.csv"


def read_rows(path: str) -> list[dict]:
    """Rows of a CSV written by bench_physics, with numbers and flags parsed back."""
    def value(text: str):
        if text in ("True", "False"):
            return text == "True"
        try:
            return int(text)
        except ValueError:
            try:
                return float(text)
            except ValueError:
                return text
    with open(path, newline="") as handle:
        return [{k: value(v) for k, v in row.items()} for row in csv.DictReader(handle)]


def report(episodes: dict, learning: dict | None) -> str:
    lines = [f"{'terrain':<8} {'bodies':>6} {'episodes':>8} {'spearman':>8} {'med|Δ| m':>9} "
             f"{'failed p/f':>11} {'zeroed p/f':>11} {'wall ×':>7} {'cpu ×':>6} {'paper s':>8}  bar"]
    for terrain, f in episodes.items():
        lines.append(f"{terrain:<8} {f['bodies']:>6} {f['episodes']:>8} {f['spearman']:>8.3f} "
                     f"{f['median_abs_diff']:>9.4f} {f['failed_paper']:>5.3f}/{f['failed_fast']:<5.3f} "
                     f"{f['zeroed_paper']:>5.3f}/{f['zeroed_fast']:<5.3f} {f['wall_ratio']:>7.2f} "
                     f"{f['cpu_ratio']:>6.2f} {f['wall_paper_s']:>8.2f}  {'pass' if f['passes'] else 'FAIL'}")
    lines.append("spearman by controller, and over the episodes scored under both settings (the zeroing rules "
                 "aside); zero flips = fitness 0 under one setting only:")
    for terrain, f in episodes.items():
        lines.append(f"  {terrain:<8} sine {f['spearman_sine']:.3f}  cpg {f['spearman_cpg']:.3f}  "
                     f"scored {f['spearman_scored']:.3f}  zero flips {f['zero_flips']:.3f}")
    if learning:
        lines.append(f"learning, {learning['bodies']} bodies: median best learned under paper "
                     f"{learning['median_paper']:.4f} m; learned under fast {learning['median_learned_fast']:.4f} m, "
                     f"re-evaluated under paper {learning['median_fast_under_paper']:.4f} m "
                     f"(median paired difference {learning['median_difference']:+.4f} m); "
                     f"Spearman {learning['spearman']:.3f}; paper/fast learning time {learning['time_ratio']:.2f}×")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bodies", type=int, default=200, help="random bodies per terrain (issue 8: at least 200)")
    p.add_argument("--controllers", type=int, default=5, help="random controllers per body, sine and CPG alternating")
    p.add_argument("--terrains", default=",".join(TERRAINS), help="comma list of terrains")
    p.add_argument("--learning-bodies", type=int, default=20, help="bodies learned under both settings (part 2)")
    p.add_argument("--budget", type=int, default=30, help="BO evaluations per learned body (paper: 30)")
    p.add_argument("--duration", type=float, default=30.0, help="simulated seconds per episode (paper: 30)")
    p.add_argument("--workers", type=int, default=2, help="worker processes")
    p.add_argument("--seed", type=int, default=0, help="seed of the random bodies and controllers")
    p.add_argument("--out", default=None, metavar="FILE.csv", help="per-episode rows (learning rows: FILE-learning.csv)")
    p.add_argument("--from", dest="source", default=None, metavar="FILE.csv", help="only recompute the figures")
    args = p.parse_args(argv)
    if args.source:
        learning = learning_path(args.source)
        learning = read_rows(learning) if os.path.exists(learning) else []
        print(report(episode_summary(read_rows(args.source)), learning_summary(learning) if learning else None))
        return 0
    terrains = tuple(t.strip() for t in args.terrains.split(","))
    for terrain in terrains:
        if terrain not in TERRAINS:
            p.error(f"--terrains {terrain!r}: choose from {', '.join(TERRAINS)}")
    bench_physics(args.bodies, args.controllers, terrains, args.learning_bodies, args.budget, args.duration,
                  args.workers, args.seed, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
