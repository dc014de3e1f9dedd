"""Benchmarks: every speed target of the package, measured side by side in one run, medians.

    python bench.py sim          # episode time per terrain, ratio to a bare mj_step loop, height fields vs boxes
    python bench.py gp           # one ask() at 60 points in D = 30; BO's share of a robot's learning
    python bench.py experiment   # --workers 2 vs 1, time outside the simulator, core-hours of a paper run
    python bench.py physics --from data/physics-study/*.csv   # the physics-fidelity study's figures
    python bench.py all          # sim, gp and experiment (the default)
    python bench.py experiment --help                          # a benchmark's own flags

The machine these figures are quoted for (README) is shared and noisy: every figure is a median or a
ratio of runs made alternately in the same process.
"""
import reproduce  # noqa: F401  first: it sets one BLAS thread per process before numpy is imported

import argparse
import csv
import dataclasses
import json
import os
import pathlib
import statistics
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
from scipy.optimize import Bounds, minimize
from scipy.stats import spearmanr

import gp
from controllers import JOINT_LIMIT, n_control_calls
from database import ResultsStore
from evolution import PAPER, config_json, evolve, executor_for
from simulation import compile_robot, episode_schedule, run_episode
from terrains import TERRAINS, terrain_mjcf


# ==================================================================================================
# Episode loop and terrains (SPEC §2-4)
# ==================================================================================================
# Speed of the episode loop and of the terrains, measured side by side in one run.
#
#     python bench.py sim            # penguin body, 30 s episodes, median of 5 per figure
#
# For every terrain: the time of run_episode (Revolve2's control instants, precomputed, stepped in
# chunks with mj_step(nstep=…)), of a bare loop of single mujoco.mj_step calls that writes the same
# targets at the same steps (identical physics), and their ratio (target ≤ 1.05). Times are CPU
# seconds of this process (the machine is shared), medians of alternating runs. Flat, hills and steps are also timed as height fields of the same surface, to show
# what the boxes and prisms save.

PENGUIN = pathlib.Path(__file__).with_name("data") / "penguin.json"
DURATION = 30.0  # s


def penguin_targets(n_hinges: int, n_calls: int) -> np.ndarray:
    """The reference fixture's open-loop controller: 0.8·sin(0.2·k + i·π/2), clipped."""
    k, i = np.arange(n_calls)[:, None], np.arange(n_hinges)
    return np.clip(0.8 * np.sin(0.2 * k + i * np.pi / 2), -JOINT_LIMIT, JOINT_LIMIT)


def bare_step_loop(robot, targets: np.ndarray, duration_s: float = DURATION) -> None:
    """The same episode as one mujoco.mj_step call per step and nothing else: the targets written
    at the episode's control steps (simulation.episode_schedule)."""
    model, data = robot.model, robot.data
    schedule = episode_schedule(duration_s, float(model.opt.timestep))
    call_at = dict(zip(schedule.control_steps.tolist(), targets))
    mujoco.mj_resetData(model, data)
    for step in range(schedule.n_steps):
        if step in call_at:
            data.ctrl[robot.position_actuators] = call_at[step]
        mujoco.mj_step(model, data)


def _cpu_time(function) -> float:
    start = time.process_time()  # CPU time of this process: robust to other jobs on the machine
    function()
    return time.process_time() - start


def _median_times(first, second, repeats: int) -> tuple[float, float]:
    """Median CPU times of two functions, run alternately so that drifts hit both alike."""
    times = [(_cpu_time(first), _cpu_time(second)) for _ in range(repeats)]
    return statistics.median(t for t, _ in times), statistics.median(t for _, t in times)


def bench_sim(repeats: int = 5, out=print) -> dict:
    """Print and return {terrain: (episode s, bare-loop s, ratio, fitness)} for the penguin body."""
    tree = json.loads(PENGUIN.read_text())["body"]
    variants = [(name, terrain_mjcf(name)) for name in TERRAINS]
    variants += [(f"{name}-hfield", terrain_mjcf(name, heightfield=True)) for name in ("flat", "hills", "steps")]
    results = {}
    for label, terrain in variants:
        robot = compile_robot(tree, terrain)
        targets = penguin_targets(robot.n_hinges, n_control_calls(DURATION))
        episode_s, bare_s = _median_times(lambda: run_episode(robot, targets, DURATION),
                                          lambda: bare_step_loop(robot, targets), repeats)
        fitness = run_episode(robot, targets, DURATION).fitness
        results[label] = (episode_s, bare_s, episode_s / bare_s, fitness)
        out(f"terrain {label:13s} episode {episode_s:6.3f} s  bare mj_step loop {bare_s:6.3f} s  "
            f"ratio {episode_s / bare_s:5.3f}  fitness {fitness:+.4f} m", flush=True)
    for name in ("flat", "hills", "steps"):
        out(f"height field / prisms+boxes on {name}: "
            f"{results[name + '-hfield'][0] / results[name][0]:.2f}x episode time")
    return results


# ==================================================================================================
# Gaussian process and acquisition (SPEC §7)
# ==================================================================================================
# Benchmark of gp.py (SPEC.md §7): the cost of ask() in the paper's largest case, its share
# of one robot's learning, and the acquisition maximiser against the authors' setting.
#
#     python bench.py gp
#
# Figures are medians (the machine is shared).
# BLAS threads: OpenBLAS's default of one thread per core makes these small matrix products up to
# 10× slower when the other core is busy (measured: 30 asks 4.3 s instead of 0.7 s), so the entry
# point pins it to 1 before numpy is imported; learning tasks run in parallel processes anyway.

DIM = 30                      # 10 hinges × 3 parameters: the paper's largest search space
BUDGET = 30                   # evaluations per robot (SPEC.md §8)
EPISODE_STEPS = 30_000        # 30 s at 0.001 s (SPEC.md §3)
CONTROL_EVERY = 50            # steps between control calls (20 Hz)
REFERENCE_XML = Path(__file__).parent / "data" / "penguin_revolve2.xml"  # 12 hinges


def ackley(x):
    """Negated Ackley function on [0, 1]^D rescaled from [−5, 5]^D (maximum 0 at x = 0.5)."""
    z = 10.0 * x - 5.0
    return -(-20.0 * np.exp(-0.2 * np.sqrt(np.mean(z * z))) - np.exp(np.mean(np.cos(2 * np.pi * z)))
             + 20.0 + np.e)


def parent_samples(rng, dim=DIM, objective=ackley):
    """The 30 own samples of a parent that learned from scratch: its (x, y) pairs."""
    parent = gp.BayesianOptimizer(dim, rng)
    samples = []
    for _ in range(BUDGET):
        x = parent.ask()
        samples.append((x, objective(x)))
        parent.tell(x, samples[-1][1])
    return samples


def inheriting_learner(samples, rng, dim=DIM):
    """An offspring optimiser holding the parent's samples as inherited points (noise 2)."""
    bo = gp.BayesianOptimizer(dim, rng)
    for x, y in samples:
        bo.tell(x, y, gp.INHERITED_NOISE)
    return bo


def time_learning(samples, seed, objective=ackley):
    """Wall time of the 30 asks of one inheriting robot (30 → 59 registered points), and the
    optimiser holding all 60 points at the end."""
    bo = inheriting_learner(samples, np.random.default_rng(seed))
    spent = 0.0
    for _ in range(BUDGET):
        start = time.perf_counter()
        x = bo.ask()
        spent += time.perf_counter() - start
        bo.tell(x, objective(x))
    return spent, bo


def time_ask_at_60(bo60, repeats=30):
    """Median wall time of one ask() with 60 registered points, including the factorisation
    (a fresh optimiser per repeat, so nothing is cached)."""
    X, y, noise = bo60._X, bo60._y, bo60._noise
    times = []
    for r in range(repeats):
        bo = gp.BayesianOptimizer(DIM, np.random.default_rng(r))
        for x_i, y_i, noise_i in zip(X, y, noise):
            bo.tell(x_i, y_i, noise_i)
        start = time.perf_counter()
        bo.ask()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def time_episode(steps=EPISODE_STEPS):
    """Wall time of a bare 30 s MuJoCo episode of the 12-hinge reference robot (RK4, 0.001 s),
    with sine targets written at 20 Hz to its position actuators (looked up by name)."""
    model = mujoco.MjModel.from_xml_path(str(REFERENCE_XML))
    data = mujoco.MjData(model)
    names = [model.actuator(i).name for i in range(model.nu)]
    position = [model.actuator(name).id for name in names if "actuator_position" in name]
    phase = np.linspace(0.0, np.pi, len(position))
    start = time.perf_counter()
    for step in range(steps):
        if step % CONTROL_EVERY == 0:
            data.ctrl[position] = 0.8 * np.sin(0.2 * step / CONTROL_EVERY + phase)
        mujoco.mj_step(model, data)
    return time.perf_counter() - start


def authors_maximise_ucb(post, rng, n_warmup=10_000, n_iter=10):
    """The authors' acquisition maximiser (bayesian-optimization's acq_max): best of n_warmup
    uniform random points and of n_iter L-BFGS-B runs from uniform random starts (here with our
    analytic gradient, which only helps it)."""
    dim = post.X.shape[1]
    warmup = rng.random((n_warmup, dim))
    values = gp.ucb(post, warmup)
    best_x, best_value = warmup[np.argmax(values)], values.max()
    for x0 in rng.random((n_iter, dim)):
        result = minimize(lambda x: tuple(-v[0] for v in gp.ucb_with_gradient(post, x[None, :])),
                          x0, jac=True, method="L-BFGS-B", bounds=Bounds(0.0, 1.0))
        if -result.fun > best_value:
            best_x, best_value = np.clip(result.x, 0.0, 1.0), -result.fun
    return best_x


def compare_maximisers(per_dim=7, seed=0, dims=(3, 12, 30)):
    """UCB(ours) − UCB(authors') on posteriors met along inheriting learners' runs: {D: gaps}."""
    rng = np.random.default_rng(seed)
    gaps = {}
    for dim in dims:
        for _ in range(per_dim):
            bo = inheriting_learner(parent_samples(rng, dim), rng, dim)
            for _ in range(int(rng.integers(0, 10))):
                x = bo.ask()
                bo.tell(x, ackley(x))
            post = bo.posterior()
            ours = gp.ucb(post, gp.maximise_ucb(post, rng)[None, :])[0]
            theirs = gp.ucb(post, authors_maximise_ucb(post, rng)[None, :])[0]
            gaps.setdefault(dim, []).append(ours - theirs)
    return {dim: np.array(g) for dim, g in gaps.items()}


def bench_gp():
    samples = parent_samples(np.random.default_rng(0))
    learning = [time_learning(samples, seed) for seed in range(5)]
    learning_s = float(np.median([spent for spent, _ in learning]))
    ask_s = time_ask_at_60(learning[0][1])
    episode_s = float(np.median([time_episode() for _ in range(3)]))
    share = learning_s / (BUDGET * episode_s)
    print(f"gp ask D={DIM} n=60: median {ask_s * 1e3:.1f} ms (target <= 20 ms)")
    print(f"gp learning: 30 asks (inherit case, 30->59 points, D={DIM}) median {learning_s:.3f} s; "
          f"30 episodes of the 12-hinge reference robot {BUDGET * episode_s:.1f} s "
          f"({episode_s:.2f} s each, bare mj_step loop); asks/episodes = {100 * share:.2f} % "
          f"(target <= 2 %)")
    gaps = compare_maximisers()
    print("gp maximiser vs authors' setting (10 000 random + 10 L-BFGS-B), UCB(ours) - UCB(authors'), "
          "standardised units: " + "; ".join(
              f"D={dim}: median {np.median(g):+.2g} min {g.min():+.2g} (n={len(g)})"
              for dim, g in gaps.items()))
    print(f"gp OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")


# ==================================================================================================
# The experiment: workers, overheads, projected cost (SPEC §9)
# ==================================================================================================
# Speed of the experiment: parallel speed-up, the share of everything outside the simulator,
# and the projected cost of one paper run.
#
#     python bench.py experiment [--offspring 10] [--budget 30] [--duration 10] [--method inherit]
#
# Runs the same one-generation experiment (population = offspring, so generation 0 and generation 1
# learn the same number of robots) with --workers 1 and --workers 2, side by side, and reads the
# wall-clock figures that the results store records (`timings`). "Outside the simulator" is the
# generation's wall time minus the time spent inside run_episode, with one worker: BO, compiling
# models, mutation, selection and storage. A shorter --duration than the paper's 30 s makes that
# share look larger than it is (the simulator's part scales with the duration), so it is an upper bound.

PAPER_DURATION = 30.0  # s of simulated time per paper evaluation


def timed_run(config, workers: int, folder: str) -> dict:
    """Run `config` with `workers` processes; return its recorded timings per generation."""
    store = ResultsStore.create(os.path.join(folder, f"workers{workers}.sqlite"), {"config": config_json(config)})
    with executor_for(workers) as pool:
        evolve(config, store, pool, log=None)
    timings, evaluations = store.generation_timings(), store.own_evaluations()
    store.close()
    return {"seconds": {g: wall for g, wall, _ in timings}, "simulated": {g: sim for g, _, sim in timings},
            "evaluations": evaluations}


def bench_experiment(offspring: int = 10, budget: int = 30, duration: float = 10.0, method: str = "inherit",
                     out=print) -> dict:
    config = dataclasses.replace(PAPER, population=offspring, offspring=offspring, generations=1, budget=budget,
                                 duration=duration, method=method)
    with tempfile.TemporaryDirectory() as folder:
        one, two = timed_run(config, 1, folder), timed_run(config, 2, folder)
    for generation in (0, 1):
        wall1, wall2 = one["seconds"][generation], two["seconds"][generation]
        outside = wall1 - one["simulated"][generation]
        out(f"experiment gen {generation}: workers 1 {wall1:7.1f} s  workers 2 {wall2:7.1f} s  "
            f"ratio {wall2 / wall1:.3f} (target <= 0.55)  outside simulator {outside:6.2f} s = "
            f"{100 * outside / wall1:.2f} % of the generation (target <= 5 %)", flush=True)
    wall = sum(one["seconds"].values())
    simulated = sum(one["simulated"].values())
    per_evaluation = (simulated * PAPER_DURATION / duration + (wall - simulated)) / one["evaluations"]
    out(f"experiment projection: {per_evaluation:.2f} core-s per {PAPER_DURATION:.0f} s evaluation -> "
        f"{PAPER.evaluations * per_evaluation / 3600:.0f} core-hours for one paper run "
        f"({PAPER.evaluations} evaluations, {method}, sine, flat)")
    return {"workers1": one, "workers2": two, "core_hours": PAPER.evaluations * per_evaluation / 3600}


def main_experiment(argv: list[str]) -> None:
    p = argparse.ArgumentParser(prog="bench.py experiment", description="--workers 2 vs 1 on one generation, "
                                "the time outside the simulator, and the projected cost of a paper run")
    p.add_argument("--offspring", type=int, default=10, help="population = offspring (default 10)")
    p.add_argument("--budget", type=int, default=30, help="evaluations per robot (default 30)")
    p.add_argument("--duration", type=float, default=10.0, help="simulated seconds per evaluation (default 10)")
    p.add_argument("--method", default="inherit", choices=("none", "inherit", "reevaluate"))
    args = p.parse_args(argv)
    bench_experiment(args.offspring, args.budget, args.duration, args.method)


# ==================================================================================================
# Fast physics: the fidelity study's figures, recomputed from its committed rows
# ==================================================================================================
# Does a cheaper integrator/timestep ("fast": implicitfast at 2 ms, the best of a screening of Euler,
# implicitfast and RK4 at 1-5 ms) rank robots and controllers as the paper's physics (SPEC §2: RK4 at
# 1 ms) does? The study ran 200 random bodies × 5 random controllers per terrain (sine and CPG
# alternating, 30 s episodes), each episode under both settings, and 20 random bodies learned by BO
# under each; its rows are in data/physics-study/. Result: 7× cheaper, but Spearman 0.898 / 0.881 /
# 0.899 / 0.807 on flat / hills / steps / rugged, below the 0.9 bar everywhere, so simulation.PHYSICS
# has only "paper". The code that simulated the rows is at commit 549ddd9 (`git show 549ddd9:bench.py`);
# what is left recomputes every figure:
#
#     python bench.py physics --from data/physics-study/bodies-000-099.csv data/physics-study/bodies-100-199.csv
#
# Episode rows: terrain, body, controller_index, controller, physics (paper | fast), fitness, failed,
# zeroed (fell off or > 1 outlier step), wall_s, cpu_s, ...; learning rows (FILE-learning.csv beside an
# episode file): learned_paper, learned_fast, fast_best_under_paper (fast's best controller re-run
# under paper), paper_seconds, fast_seconds. The bar: Spearman ≥ 0.9 on every terrain, no more
# failures than paper, ≥ 3× less time.

SETTINGS = ("paper", "fast")  # the reference first: compared setting = SETTINGS[1]
SPEARMAN_BAR = 0.9  # rank correlation of fitness on every terrain
SPEEDUP_BAR = 3.0  # paper / fast time per episode


def episode_summary(rows: list[dict]) -> dict[str, dict]:
    """{terrain: figures} from episode rows (as read back from the CSV)."""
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


def learning_summary(rows: list[dict]) -> dict:
    """Medians and rank correlation over the bodies with hinges (the others score 0 under both)."""
    rows = [r for r in rows if r["hinges"] > 0]
    judged, direct = (np.array([r[k] for r in rows], dtype=float) for k in ("fast_best_under_paper", "learned_paper"))
    return {"bodies": len(rows), "median_fast_under_paper": float(np.median(judged)),
            "median_paper": float(np.median(direct)), "median_difference": float(np.median(judged - direct)),
            "median_learned_fast": float(np.median([r["learned_fast"] for r in rows])),
            "spearman": _spearman(np.array([judged, direct])),
            "time_ratio": float(np.median([r["paper_seconds"] / r["fast_seconds"] for r in rows]))}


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


def main_physics(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="bench.py physics", description="the physics-fidelity study's figures "
                                "from its rows (data/physics-study/)")
    p.add_argument("--from", dest="source", nargs="+", required=True, metavar="FILE.csv",
                   help="episode rows (several files: their union); FILE-learning.csv beside one is read too")
    args = p.parse_args(argv)
    episodes = [row for path in args.source for row in read_rows(path)]
    learning = [row for path in args.source if os.path.exists(learning_path(path))
                for row in read_rows(learning_path(path))]
    print(report(episode_summary(episodes), learning_summary(learning) if learning else None))
    return 0


# ==================================================================================================
# Command line
# ==================================================================================================

def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="bench.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("benchmark", choices=("sim", "gp", "experiment", "physics", "all"), nargs="?", default="all",
                   help="which benchmark (default: all = sim, gp and experiment); BENCHMARK --help for its flags")
    p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    benches = {"sim": lambda rest: bench_sim(), "gp": lambda rest: bench_gp(), "experiment": main_experiment,
               "physics": main_physics}
    for name in (("sim", "gp", "experiment") if args.benchmark == "all" else (args.benchmark,)):
        benches[name](args.rest)
    return 0


if __name__ == "__main__":
    sys.exit(main())
