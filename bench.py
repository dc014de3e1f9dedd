"""Benchmarks: every speed target of the package, measured side by side in one run, medians.

    python bench.py              # lists the benchmarks, what each measures and how long it takes
    python bench.py sim          # one benchmark at its default sizes
    python bench.py experiment --help                          # a benchmark's own flags (prints them, runs nothing)
    python bench.py physics --from data/physics-study/*.csv   # the physics-fidelity study's figures
    python bench.py all          # sim, gp and experiment, each at its default sizes

The machine these figures are quoted for (README) is shared and noisy: every figure is a median or a
ratio of runs made alternately in the same process. Misused flags or unusable input files give one line
and exit code 2. Start reading at BENCHMARKS: each benchmark NAME is main_NAME (its flags), which calls
bench_NAME (the measurement, returning its figures; physics only reads committed rows).
"""
import os
import signal
import sys

import numeric_platform  # first of the package: pins the numeric platform before numpy is loaded

import command  # noqa: E402  (loads no numpy)

if __name__ == "__main__":
    command.stop_quietly_while_starting("bench.py")

import argparse
import contextlib
import csv
import dataclasses
import json
import multiprocessing
import pathlib
import statistics
import subprocess
import math
import tempfile
import time
from collections import Counter, deque
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import mujoco
import numpy as np
from scipy.stats import spearmanr, wilcoxon

import gp
from controllers import JOINT_LIMIT, SAMPLE_PERIOD, n_control_calls
from database import ResultsStore
from evolution import LIMITS, MAX_DURATION, MAX_GENERATIONS, MAX_POPULATION, MAX_RUNS, PAPER, config_json, evolution
from execution import Workers, check_workers, evolve, evolve_grid, executor_for
from genotype import (Genotype, Node, authors_keys, child_frame, develop, gene_ids, genotype_size, module_poses,
                      mutate, random_genotype, top_down_distance, walk)
from simulation import compile_robot, episode_schedule, run_episode
from terrains import TERRAINS


# ==================================================================================================
# Episode loop and terrains (SPEC §2-4)
# ==================================================================================================
# Speed of the episode loop and of the terrains, measured side by side in one run.
#
#     python bench.py sim            # penguin body, 30 s episodes, median of 5 per figure
#     python bench.py sim --repeats 1 --duration 1   # a quick look
#
# For every terrain: the time of run_episode (Revolve2's control instants, precomputed, stepped in
# chunks with mj_step(nstep=…)), of a bare loop of single mujoco.mj_step calls that writes the same
# targets at the same steps (identical physics), and their ratio (target ≤ 1.05). Times are CPU
# seconds of this process (the machine is shared), medians of alternating runs. Beside each of the
# authors' height fields, the box floor of rules version 3 (one box for flat, prisms on boxes for hills
# and steps; its rugged was already a field), rebuilt here only for this comparison: what the authors'
# fields cost.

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


### The box floors of rules version 3 (this comparison only): flat one box, hills and steps convex prisms
# extruded along the strip on boxes, their ridges and risers where the authors' field has them (world +y)

def _box(name: str, lo, hi) -> str:
    lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
    numbers = lambda v: " ".join(f"{x:.9g}" for x in v)  # noqa: E731
    return f'<geom name="{name}" type="box" pos="{numbers((lo + hi) / 2)}" size="{numbers((hi - lo) / 2)}"/>'


def _prism(name: str, profile_yz) -> tuple[str, str]:
    vertices = " ".join(f"{sx * 3.0:.9g} {y:.9g} {z:.9g}" for y, z in profile_yz for sx in (-1, 1))
    return f'<mesh name="{name}" vertex="{vertices}"/>', f'<geom name="{name}" type="mesh" mesh="{name}"/>'


def box_floor(name: str) -> tuple[str, str]:
    """(assets, geoms) of rules version 3's box floor for flat, hills or steps, along world +y."""
    spacing, length = 20 / 49, 19.0 if name != "flat" else 39.0
    assets, geoms = [], [_box("ground", (-3, -1, -0.1), (3, length, 0))]
    starts = 19.0 - spacing * np.arange(5, 46, 5)[::-1]  # the field's ridge / riser rows, nearest first
    for k, y in enumerate(starts if name != "flat" else []):
        if name == "hills":
            asset, geom = _prism(f"ridge{k}", [(y - spacing, 0.0), (y, 0.2), (y + spacing, 0.0)])
        else:
            low, high = 0.25 * k, 0.25 * (k + 1)
            asset, geom = _prism(f"ramp{k}", [(y - spacing, low), (y, high), (y, low)])
            geoms.append(_box(f"tread{k + 1}", (-3, y, low), (3, 19.0, high)))
        assets.append(asset)
        geoms.append(geom)
    return "\n".join(assets), "\n".join(geoms)


def box_floor_robot(tree: dict, name: str):
    """The body on rules version 3's box floor: the scene of simulation.robot_mjcf with its ground replaced."""
    import xml.etree.ElementTree as ET
    from simulation import robot_mjcf, spawned
    from terrains import SPAWN_HEIGHT
    mjcf = ET.fromstring(robot_mjcf(tree, "plane"))
    worldbody, asset = mjcf.find("worldbody"), mjcf.find("asset")
    worldbody.remove(worldbody.find("geom"))
    assets, geoms = box_floor(name)
    asset.extend(ET.fromstring(f"<asset>{assets}</asset>"))
    for index, geom in enumerate(ET.fromstring(f"<worldbody>{geoms}</worldbody>")):
        worldbody.insert(index, geom)
    return spawned(mujoco.MjModel.from_xml_string(ET.tostring(mjcf, encoding="unicode")), SPAWN_HEIGHT)


def bench_sim(repeats: int = 5, duration: float = DURATION, out=print) -> dict:
    """Print and return {terrain: (episode s, bare-loop s, ratio, fitness)} for the penguin body, on the
    authors' fields and on rules version 3's box floors."""
    tree = json.loads(PENGUIN.read_text())["body"]
    variants = [(name, lambda name=name: compile_robot(tree, name)) for name in TERRAINS]
    variants += [(f"{name}-boxes", lambda name=name: box_floor_robot(tree, name)) for name in ("flat", "hills", "steps")]
    results = {}
    for label, make in variants:
        robot = make()
        targets = penguin_targets(robot.n_hinges, n_control_calls(duration))
        episode_s, bare_s = _median_times(lambda: run_episode(robot, targets, duration),
                                          lambda: bare_step_loop(robot, targets, duration), repeats)
        fitness = run_episode(robot, targets, duration).fitness
        results[label] = (episode_s, bare_s, episode_s / bare_s, fitness)
        out(f"terrain {label:12s} episode {episode_s:6.3f} s  bare mj_step loop {bare_s:6.3f} s  "
            f"ratio {episode_s / bare_s:5.3f}  fitness {fitness:+.4f} m", flush=True)
    for name in ("flat", "hills", "steps"):
        out(f"the authors' height field / rules version 3's boxes on {name}: "
            f"{results[name][0] / results[name + '-boxes'][0]:.2f}x episode time")
    return results


def main_sim(argv: list[str]) -> None:
    p = command.Parser(prog="python bench.py sim", description="episode time of the penguin body on every "
                         "terrain, against a bare mj_step loop; the authors' height fields against rules version 3's boxes")
    p.add_argument("--repeats", type=int, default=5, help="timed episodes per figure, median (default 5)")
    p.add_argument("--duration", type=float, default=DURATION,
                   help=f"simulated seconds per episode, a multiple of {SAMPLE_PERIOD} up to {MAX_DURATION:g} "
                        f"(default {DURATION:g})")
    args = p.parse_args(argv)
    if args.repeats < 1:
        raise command.UsageError(f"--repeats must be at least 1, not {args.repeats}")
    try:  # the duration as a run's Config checks it: a multiple of SAMPLE_PERIOD up to MAX_DURATION
        dataclasses.replace(PAPER, duration=args.duration)
    except ValueError as error:
        p.error(str(error))
    bench_sim(args.repeats, args.duration)


# ==================================================================================================
# Gaussian process and acquisition (SPEC §7)
# ==================================================================================================
# Benchmark of gp.py (SPEC.md §7), both acquisition settings side by side: the cost of ask() in the
# paper's largest case and the share of one robot's learning it takes; (a) the exact maximiser's UCB
# against bayes_opt 2.0.4's procedure on the same posteriors; (b) BO with each maximiser on standard
# test functions (median best of 30 evaluations), next to random search.
#
#     python bench.py gp                                         # everything: about 7 min
#     python bench.py gp --seeds 5 --functions branin,hartmann6 --per-cell 5   # a smaller run
#     python bench.py gp --seeds 0 --per-cell 0                  # the timings only: about 1 min
#     python bench.py gp --timed 0                               # (a) and (b) only, no timings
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
SHORTFALL_DIMS = (2, 6, 10, 30)   # (a): search-space dimensions D ...
SHORTFALL_SIZES = (5, 30, 60)     # ... and numbers of registered points n of the random posteriors
SHORTFALL_TOLERANCE = 1e-9        # (a): UCB below bayes_opt 2.0.4's by more than this counts, standardised units
MAXIMISERS = {"exact": gp.exact_maximise_ucb, "authors": gp.authors_maximise_ucb,
              "bayes_opt 2.0.4": gp.bayes_opt_204_maximise_ucb}


### Test functions, maximised on [0, 1]^D (negated minimisation problems, rescaled domains)

def ackley(x, half_width=5.0):
    """Negated Ackley function on [0, 1]^D rescaled from [−half_width, half_width]^D (maximum 0 at
    x = 0.5); the literature's domain is half_width = 32.768."""
    z = half_width * (2.0 * x - 1.0)
    return -(-20.0 * np.exp(-0.2 * np.sqrt(np.mean(z * z))) - np.exp(np.mean(np.cos(2 * np.pi * z)))
             + 20.0 + np.e)


def branin(u):
    """Negated Branin on [0, 1]² rescaled from [−5, 10] × [0, 15] (maximum −0.397887)."""
    x1, x2 = 15 * u[0] - 5, 15 * u[1]
    b, c, t = 5.1 / (4 * np.pi ** 2), 5 / np.pi, 1 / (8 * np.pi)
    return -((x2 - b * x1 ** 2 + c * x1 - 6) ** 2 + 10 * (1 - t) * np.cos(x1) + 10)


HARTMANN6_A = np.array([[10, 3, 17, 3.5, 1.7, 8], [0.05, 10, 17, 0.1, 8, 14],
                        [3, 3.5, 1.7, 10, 17, 8], [17, 8, 0.05, 10, 0.1, 14]])
HARTMANN6_P = 1e-4 * np.array([[1312, 1696, 5569, 124, 8283, 5886], [2329, 4135, 8307, 3736, 1004, 9991],
                               [2348, 1451, 3522, 2883, 3047, 6650], [4047, 8828, 8732, 5743, 1091, 381]])


def hartmann6(u):
    """Negated Hartmann-6 on [0, 1]^6 (maximum 3.32237)."""
    alpha = np.array([1.0, 1.2, 3.0, 3.2])
    return float(alpha @ np.exp(-(HARTMANN6_A * (u - HARTMANN6_P) ** 2).sum(1)))


def levy(u):
    """Negated Levy function on [0, 1]^D rescaled from [−10, 10]^D (maximum 0 at x = 0.55)."""
    w = 1.0 + (20.0 * u - 11.0) / 4.0
    return -(np.sin(np.pi * w[0]) ** 2 + np.sum((w[:-1] - 1) ** 2 * (1 + 10 * np.sin(np.pi * w[:-1] + 1) ** 2))
             + (w[-1] - 1) ** 2 * (1 + np.sin(2 * np.pi * w[-1]) ** 2))


def rosenbrock(u):
    """Negated Rosenbrock function on [0, 1]^D rescaled from [−5, 10]^D (maximum 0 at x = 0.4)."""
    x = 15.0 * u - 5.0
    return -np.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2)


def styblinski_tang(u):
    """Negated Styblinski–Tang function on [0, 1]^D rescaled from [−5, 5]^D (maximum 39.166·D)."""
    x = 10.0 * u - 5.0
    return -0.5 * np.sum(x ** 4 - 16.0 * x ** 2 + 5.0 * x)


TEST_FUNCTIONS = {"branin": (branin, 2), "hartmann6": (hartmann6, 6), "ackley5": (lambda x: ackley(x, 32.768), 5),
                  "levy5": (levy, 5), "rosenbrock5": (rosenbrock, 5), "styblinski_tang5": (styblinski_tang, 5),
                  "levy10": (levy, 10)}  # name: (function, D), from the Virtual Library of Simulation Experiments


### The cost of asking, at paper scale

def parent_samples(rng, dim=DIM, objective=ackley, acquisition="exact"):
    """The 30 own samples of a parent that learned from scratch: its (x, y) pairs."""
    parent = gp.BayesianOptimizer(dim, rng, acquisition)
    samples = []
    for _ in range(BUDGET):
        x = parent.ask()
        samples.append((x, objective(x)))
        parent.tell(x, samples[-1][1])
    return samples


def inheriting_learner(samples, rng, dim=DIM, acquisition="exact"):
    """An offspring optimiser holding the parent's samples as inherited points (noise 2)."""
    bo = gp.BayesianOptimizer(dim, rng, acquisition)
    for x, y in samples:
        bo.tell(x, y, gp.INHERITED_NOISE)
    return bo


def time_learning(samples, seed, objective=ackley, acquisition="exact"):
    """Wall time of the 30 asks of one inheriting robot (30 → 59 registered points), and the
    optimiser holding all 60 points at the end."""
    bo = inheriting_learner(samples, np.random.default_rng(seed), acquisition=acquisition)
    spent = 0.0
    for _ in range(BUDGET):
        start = time.perf_counter()
        x = bo.ask()
        spent += time.perf_counter() - start
        bo.tell(x, objective(x))
    return spent, bo


def time_ask_at_60(bo60, repeats=30):
    """Median wall time of one ask() with 60 registered points, including the factorisation
    (a fresh optimiser per repeat, so nothing is cached), in bo60's acquisition setting."""
    X, y, noise = bo60._X, bo60._y, bo60._noise
    times = []
    for r in range(repeats):
        bo = gp.BayesianOptimizer(DIM, np.random.default_rng(r), bo60.acquisition)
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


### (a) The exact maximiser against bayes_opt 2.0.4's procedure, on the same posteriors

def random_posterior(rng, dim, n, clustered):
    """The GP on n points in [0, 1]^dim, uniform or (clustered) around three centres as BO leaves
    them; targets a random sine sum times a scale of 0.1, 1 or 10 (bayes_opt's L-BFGS-B works in
    fitness units); each point own (noise 1e-10) or inherited (noise 2) at random."""
    if clustered:
        centres = rng.random((3, dim))
        X = np.clip(centres[rng.integers(0, 3, n)] + rng.normal(0.0, 0.08, (n, dim)), 0.0, 1.0)
    else:
        X = rng.random((n, dim))
    y = rng.choice([0.1, 1.0, 10.0]) * (np.sin(3.0 * X + 6.0 * rng.random(dim)).sum(1) + rng.normal(0.0, 0.3, n))
    return gp.fit_posterior(X, y, rng.choice([gp.OWN_NOISE, gp.INHERITED_NOISE], size=n))


def ucb_shortfalls(per_cell, seed=0, dims=SHORTFALL_DIMS, sizes=SHORTFALL_SIZES):
    """{(D, n): (per_cell,) UCB at bayes_opt 2.0.4's point − UCB at the exact maximiser's}, standardised
    units, over per_cell random posteriors per cell (half uniform, half clustered); > 0: exact fell short."""
    shortfalls = {}
    for dim in dims:
        for n in sizes:
            gaps = []
            for i in range(per_cell):
                post = random_posterior(np.random.default_rng([seed, dim, n, i]), dim, n, clustered=i % 2 == 1)
                reference = gp.bayes_opt_204_maximise_ucb(post, np.random.default_rng([seed, dim, n, i, 0]))
                exact = gp.exact_maximise_ucb(post, np.random.default_rng([seed, dim, n, i, 1]))
                gaps.append(gp.ucb(post, reference[None, :])[0] - gp.ucb(post, exact[None, :])[0])
            shortfalls[dim, n] = np.array(gaps)
    return shortfalls


### (b) BO on test functions with each maximiser

def bo_best(objective, dim, seed, maximise, budget=BUDGET):
    """Best of `budget` evaluations of BO that asks maximise(posterior, rng) (gp's
    BayesianOptimizer.ask for its two settings; the first point uniform random, as ask does)."""
    rng = np.random.default_rng(seed)
    bo = gp.BayesianOptimizer(dim, rng, "exact")                     # for tell() and posterior() only
    best = -np.inf
    for i in range(budget):
        x = rng.random(dim) if i == 0 else maximise(bo.posterior(), rng)
        y = objective(x)
        bo.tell(x, y)
        best = max(best, y)
    return best


def random_search_best(objective, dim, seed, budget=BUDGET):
    """Best of `budget` uniform random points (the first one is BO's first point)."""
    return max(objective(x) for x in np.random.default_rng(seed).random((budget, dim)))


def bench_gp(seeds=20, functions=tuple(TEST_FUNCTIONS), per_cell=25, repeats=30, timed=5, out=print):
    episode_s = float(np.median([time_episode() for _ in range(3)])) if timed > 0 else 0.0
    for acquisition in gp.ACQUISITIONS if timed > 0 else ():
        samples = parent_samples(np.random.default_rng(0), acquisition=acquisition)
        learning = [time_learning(samples, seed, acquisition=acquisition) for seed in range(timed)]
        learning_s = float(np.median([spent for spent, _ in learning]))
        ask_s = time_ask_at_60(learning[0][1], repeats)
        target = "<= 25 ms" if acquisition == "exact" else "none"
        out(f"gp {acquisition}: one ask D={DIM} n=60 median {ask_s * 1e3:.1f} ms (target {target}); "
            f"30 asks (inherit case, 30->59 points) median {learning_s:.3f} s = "
            f"{100 * learning_s / (BUDGET * episode_s):.2f} % of 30 episodes of the 12-hinge reference robot "
            f"({episode_s:.2f} s each, bare mj_step loop) (target <= {2 if acquisition == 'exact' else 10} %)",
            flush=True)
    if per_cell > 0:
        shortfalls = ucb_shortfalls(per_cell)
        every = np.concatenate(list(shortfalls.values()))
        short = every > SHORTFALL_TOLERANCE
        out(f"gp (a) exact vs bayes_opt 2.0.4 on the same posteriors: UCB short by > {SHORTFALL_TOLERANCE:g} in "
            f"{short.sum()}/{len(every)} asks = {100 * short.mean():.1f} % (target <= 1 %); largest shortfall "
            f"{every.max():+.2g}; median UCB(exact) - UCB(2.0.4) {-np.median(every):+.2g}; per (D, n): " + " ".join(
                f"{dim},{n}:{(gaps > SHORTFALL_TOLERANCE).sum()}/{len(gaps)}" for (dim, n), gaps in shortfalls.items()),
            flush=True)
    if seeds > 0:
        out(f"gp (b) median best of {BUDGET} evaluations over {seeds} seeds (maximised; higher is better), and "
            f"exact against bayes_opt 2.0.4 seed by seed (same first point):")
        out(f"  {'function':<17} {'D':>2} " + " ".join(f"{name:>15}" for name in MAXIMISERS)
            + f" {'random search':>15}  exact vs 2.0.4")
        for name in functions:
            objective, dim = TEST_FUNCTIONS[name]
            best = {label: np.array([bo_best(objective, dim, seed, maximise) for seed in range(seeds)])
                    for label, maximise in MAXIMISERS.items()}
            best["random search"] = np.array([random_search_best(objective, dim, seed) for seed in range(seeds)])
            exact, reference = best["exact"], best["bayes_opt 2.0.4"]
            p_value = wilcoxon(exact, reference).pvalue if np.any(exact != reference) else 1.0
            out(f"  {name:<17} {dim:>2} " + " ".join(f"{np.median(b):>15.4g}" for b in best.values())
                + f"  higher in {np.sum(exact > reference)}/{seeds}, Wilcoxon p = {p_value:.2f}", flush=True)
    out(f"gp OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")


def main_gp(argv=None):
    p = command.Parser(prog="python bench.py gp", description="both acquisition settings: ask() cost, (a) UCB "
                                "against bayes_opt 2.0.4, (b) BO on standard test functions")
    p.add_argument("--seeds", type=int, default=20, help="BO runs per test function and maximiser in the "
                   "comparison on test functions (default 20; 0: skip it)")
    p.add_argument("--functions", default=",".join(TEST_FUNCTIONS), help="comma list of test functions (default: "
                   f"all {len(TEST_FUNCTIONS)}: " + ", ".join(TEST_FUNCTIONS) + ")")
    p.add_argument("--per-cell", type=int, default=25, help="random posteriors per (D, n) in the comparison of "
                   "the UCB maximisers (default 25; 0: skip it)")
    p.add_argument("--repeats", type=int, default=30, help="timed asks at n = 60 (default 30)")
    p.add_argument("--timed", type=int, default=5, help="inheriting robots whose 30 asks are timed, per "
                   "acquisition (default 5); 0: skip the timings")
    args = p.parse_args(argv)
    functions = tuple(f.strip() for f in args.functions.split(","))
    for name in functions:
        if name not in TEST_FUNCTIONS:
            p.error(f"--functions {name!r}: choose from {', '.join(TEST_FUNCTIONS)}")
    for name in ("seeds", "per_cell", "timed"):
        if getattr(args, name) < 0:
            p.error(f"--{name.replace('_', '-')} must not be negative, not {getattr(args, name)}")
    if args.repeats < 1:
        p.error(f"--repeats must be at least 1, not {args.repeats}")
    bench_gp(args.seeds, functions, args.per_cell, args.repeats, args.timed)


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
    path = os.path.join(folder, f"workers{workers}.sqlite")
    with ResultsStore.create(path, {"config": config_json(config)}) as store, executor_for(workers) as pool:
        evolve(config, store, pool, log=None)
        timings, evaluations = store.generation_timings(), store.own_evaluations()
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
    p = command.Parser(prog="python bench.py experiment", description="--workers 2 vs 1 on one generation, "
                                "the time outside the simulator, and the projected cost of a paper run")
    p.add_argument("--offspring", type=int, default=10, help="population = offspring (default 10)")
    p.add_argument("--budget", type=int, default=30, help="evaluations per robot (default 30)")
    p.add_argument("--duration", type=float, default=10.0, help="simulated seconds per evaluation (default 10)")
    p.add_argument("--method", default="inherit", choices=("none", "inherit", "reevaluate"),
                   help="the offspring's inheritance method (default inherit)")
    args = p.parse_args(argv)
    try:  # the flags as the run's Config checks them
        dataclasses.replace(PAPER, population=args.offspring, offspring=args.offspring, budget=args.budget,
                            duration=args.duration, method=args.method)
    except ValueError as error:
        p.error(str(error).replace("--population", "--offspring"))
    bench_experiment(args.offspring, args.budget, args.duration, args.method)


# The grid on one machine: how busy the workers are, one run at a time against one pool for all runs.
#
#     python bench.py grid [--runs 3] [--population 6] [--offspring 3] [--generations 2] [--budget 6]
#                          [--duration 1] [--workers 2] [--repeats 3]
#
# Runs the same small grid (RUNS repetitions of sine, flat, inherit) twice per repeat on one warm process
# pool, alternately: run after run with evolve (each generation a barrier: 3 offspring on 2 workers leave
# one idle for the second round), and all runs at once with evolve_grid. Busy fraction = the seconds the
# learning tasks took in the workers / (workers x the grid's wall time); medians of the repeats. Both
# ways must store identical results.

class CountingPool(ProcessPoolExecutor):
    """A spawn process pool that adds up the seconds its learning tasks took in the workers (Learned.seconds)."""

    def __init__(self, workers: int):
        super().__init__(workers, mp_context=multiprocessing.get_context("spawn"))
        self.task_seconds = 0.0

    def submit(self, function, *args, **kwargs):
        future = super().submit(function, *args, **kwargs)
        future.add_done_callback(self._count)
        return future

    def _count(self, future) -> None:
        if not future.cancelled() and future.exception() is None:
            self.task_seconds += getattr(future.result(), "seconds", 0.0)  # the warm-up's sleeps: none


def run_of(config, store):
    """The Runner of one run in `store`, silent."""
    return lambda learn_all: evolution(config, store, learn_all, log=None)


def timed_grid(configs: list, pool: CountingPool, workers: int, folder: str, shared: bool) -> dict:
    """Run `configs` in fresh files in `folder`, one at a time or on one pool: wall s, busy fraction, dumps."""
    with contextlib.ExitStack() as files:
        stores = [files.enter_context(ResultsStore.create(os.path.join(folder, f"run{c.run}.sqlite"),
                                                          {"config": config_json(c)})) for c in configs]
        on, before, started = Workers(pool, lambda: workers), pool.task_seconds, time.perf_counter()
        if shared:
            evolve_grid([(c, run_of(c, s)) for c, s in zip(configs, stores)], on, log=None)
        else:
            for config, store in zip(configs, stores):
                evolve(config, store, on, log=None)
        wall = time.perf_counter() - started
        dumps = [store.deterministic_dump() for store in stores]
    return {"wall": wall, "busy": (pool.task_seconds - before) / (workers * wall), "dumps": dumps}


def bench_grid(runs: int = 3, population: int = 6, offspring: int = 3, generations: int = 2, budget: int = 6,
               duration: float = 1.0, workers: int = 2, repeats: int = 3, out=print) -> dict:
    configs = [dataclasses.replace(PAPER, population=population, offspring=offspring, generations=generations,
                                   budget=budget, duration=duration, method="inherit", run=r) for r in range(runs)]
    results = {False: [], True: []}
    with CountingPool(workers) as pool, tempfile.TemporaryDirectory() as folder:
        list(pool.map(time.sleep, [1.0] * workers))  # start the workers (and their imports) before any timing
        for repeat in range(repeats):
            for shared in (False, True) if repeat % 2 == 0 else (True, False):
                os.makedirs(target := os.path.join(folder, f"{repeat}-{shared}"))
                results[shared].append(timed_grid(configs, pool, workers, target, shared))
    identical = all(r["dumps"] == results[False][0]["dumps"] for r in results[False] + results[True])
    wall = {shared: statistics.median(r["wall"] for r in rs) for shared, rs in results.items()}
    busy = {shared: statistics.median(r["busy"] for r in rs) for shared, rs in results.items()}
    out(f"grid {runs} runs (population {population}, offspring {offspring}, {generations} generations, budget "
        f"{budget}, {duration:g} s episodes) on {workers} workers, median of {repeats}: one run at a time "
        f"wall {wall[False]:.1f} s busy {100 * busy[False]:.1f} %  |  one pool for the grid wall {wall[True]:.1f} s "
        f"busy {100 * busy[True]:.1f} % (target >= 90 %)  |  identical results: {'yes' if identical else 'NO'}",
        flush=True)
    return {"wall": wall, "busy": busy, "identical": identical}


def main_grid(argv: list[str]) -> None:
    p = command.Parser(prog="python bench.py grid", description="busy fraction of the workers on a small grid: "
                                "one run at a time vs one pool for all runs")
    defaults = {"runs": 3, "population": 6, "offspring": 3, "generations": 2, "budget": 6, "workers": 2, "repeats": 3}
    for name, default in defaults.items():
        p.add_argument(f"--{name}", type=int, default=default, help=f"default {default}")
    p.add_argument("--duration", type=float, default=1.0, help="simulated seconds per evaluation (default 1)")
    args = p.parse_args(argv)
    try:  # the flags as the runs' Config and reproduce.py's --workers check them
        dataclasses.replace(PAPER, population=args.population, offspring=args.offspring, budget=args.budget,
                            generations=args.generations, duration=args.duration)
        check_workers(args.workers)
    except ValueError as error:
        p.error(str(error))
    check_limits(args, {"runs": (1, MAX_RUNS)})  # reproduce.py's --runs
    if args.repeats < 1:
        p.error(f"--repeats must be at least 1, not {args.repeats}")
    bench_grid(args.runs, args.population, args.offspring, args.generations, args.budget, args.duration,
               args.workers, args.repeats)


# ==================================================================================================
# Fast physics: the fidelity study's figures, recomputed from its committed rows
# ==================================================================================================
# Does a cheaper integrator/timestep ("fast": implicitfast at 2 ms, the best of a screening of Euler,
# implicitfast and RK4 at 1-5 ms) rank robots and controllers as the paper's physics (SPEC §2: RK4 at
# 1 ms) does? The study ran 200 random bodies × 5 random controllers per terrain (sine and CPG
# alternating, 30 s episodes), each episode under both settings, and 20 random bodies learned by BO
# under each; its rows are in data/physics-study/. Result: 7× cheaper, but Spearman 0.898 / 0.881 /
# 0.899 / 0.807 on flat / hills / steps / rugged, below the 0.9 bar everywhere, so controllers.PHYSICS
# has only "paper". The code that simulated the rows is at commit 549ddd9 (`git show 549ddd9:bench.py`);
# what is left recomputes every figure:
#
#     python bench.py physics --from data/physics-study/bodies-000-099.csv data/physics-study/bodies-100-199.csv
#     python bench.py physics --from data/physics-study/*.csv    # the same: each file is told apart by its columns
#
# Episode rows: terrain, body, controller_index, controller, physics (paper | fast), fitness, failed,
# zeroed (fell off or > 1 outlier step), wall_s, cpu_s, ...; learning rows (FILE-learning.csv beside an
# episode file): learned_paper, learned_fast, fast_best_under_paper (fast's best controller re-run
# under paper), paper_seconds, fast_seconds. The bar: Spearman ≥ 0.9 on every terrain, no more
# failures than paper, ≥ 3× less time.
# A row cut short (as a study stopped while writing leaves its last one), with extra fields or with a value the
# figures cannot use (COLUMN_KINDS) is refused: one line naming its file and line, exit code 2, the file untouched.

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


EPISODE_COLUMNS = ("terrain", "body", "controller_index", "controller", "physics", "fitness", "failed", "zeroed",
                   "wall_s", "cpu_s")  # what episode_summary reads
LEARNING_COLUMNS = ("hinges", "learned_paper", "learned_fast", "fast_best_under_paper", "paper_seconds",
                    "fast_seconds")  # what learning_summary reads


def learning_path(out: str) -> str:
    return os.path.splitext(out)[0] + "-learning.csv"


def physics_inputs(paths: list[str]) -> tuple[list[str], list[str]]:
    """(episode files, learning files) among `paths`, told apart by their columns (a glob such as
    data/physics-study/*.csv names both kinds), plus the FILE-learning.csv beside each episode file; each file
    once. UsageError for a file of neither kind or no episode file; OSError for one that cannot be read."""
    episodes, learning = [], []
    for path in paths:
        try:
            with open(path, newline="") as handle:
                header = set(next(csv.reader(handle), []))
        except (UnicodeDecodeError, csv.Error) as error:
            raise command.UsageError(f"{path}: not a CSV file ({error})") from None
        if header >= set(EPISODE_COLUMNS):
            episodes.append(path)
        elif header >= set(LEARNING_COLUMNS):
            learning.append(path)
        else:
            raise command.UsageError(f"{path}: neither episode rows (columns {', '.join(EPISODE_COLUMNS)}) nor "
                                       f"learning rows ({', '.join(LEARNING_COLUMNS)}) of the physics study")
    if not episodes:
        raise command.UsageError(f"--from {' '.join(paths)}: no episode rows among them (the bodies-*.csv files "
                                   f"of data/physics-study)")
    learning += [learning_path(path) for path in episodes if os.path.exists(learning_path(path))]
    unique = lambda files: list({os.path.realpath(f): f for f in files}.values())  # noqa: E731
    return unique(episodes), unique(learning)


def _real_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


INTEGER = ("an integer", lambda value: isinstance(value, int) and not isinstance(value, bool))
COLUMN_KINDS = {  # column: (what the summaries need of its values, test of the parsed value)
    **dict.fromkeys(("body", "controller_index", "hinges"), INTEGER),
    **dict.fromkeys(("failed", "zeroed"), ("True or False", lambda value: isinstance(value, bool))),
    **dict.fromkeys(("fitness", "learned_paper", "learned_fast", "fast_best_under_paper"), ("a number", _real_number)),
    **dict.fromkeys(("wall_s", "cpu_s", "paper_seconds", "fast_seconds"),  # the summaries divide by them
                    ("a positive number of seconds", lambda value: _real_number(value) and value > 0)),
}


def csv_value(text: str):
    """A CSV field as bench_physics wrote it: a flag, an integer, a float, or else the text."""
    if text in ("True", "False"):
        return text == "True"
    try:
        return int(text)
    except ValueError:
        try:
            return float(text)
        except ValueError:
            return text


def parsed_row(row: dict, header: list[str]) -> dict:
    """A row of csv.DictReader with its values parsed (csv_value); ValueError for a row that is cut short, has
    more fields than the header, or holds a value the summaries cannot use (COLUMN_KINDS)."""
    if None in row:
        raise ValueError(f"{len(header) + len(row[None])} fields, its header has {len(header)}")
    if None in row.values():
        raise ValueError(f"{sum(v is not None for v in row.values())} fields, its header has {len(header)} (cut "
                         f"short, as a study stopped while writing leaves its last row: delete that line to use the "
                         f"others)")
    parsed = {column: csv_value(text) for column, text in row.items()}
    for column, (kind, test) in COLUMN_KINDS.items():
        if column in parsed and not test(parsed[column]):
            raise ValueError(f"{column} {row[column]!r} is not {kind}")
    return parsed


def read_rows(path: str) -> list[dict]:
    """Rows of a CSV written by bench_physics, with numbers and flags parsed back; UsageError naming the file
    and line of a row that cannot be read (parsed_row) and of a file that is not CSV."""
    with open(path, newline="") as handle:
        reader, rows = csv.DictReader(handle), []
        try:
            for row in reader:
                rows.append(parsed_row(row, reader.fieldnames))
        except (UnicodeDecodeError, csv.Error) as error:
            raise command.UsageError(f"{path} line {reader.line_num}: not a CSV file ({error})") from None
        except ValueError as error:
            raise command.UsageError(f"{path} line {reader.line_num}: {error}") from None
    return rows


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
    p = command.Parser(prog="python bench.py physics", description="the physics-fidelity study's figures "
                                "from its rows (data/physics-study/)")
    p.add_argument("--from", dest="source", nargs="+", required=True, metavar="FILE.csv",
                   help="the study's CSV files: episode rows (several files: their union) and learning rows, told "
                        "apart by their columns; FILE-learning.csv beside an episode file is read too")
    args = p.parse_args(argv)
    episode_files, learning_files = physics_inputs(args.source)
    episodes = {path: read_rows(path) for path in episode_files}
    learning = {path: read_rows(path) for path in learning_files}
    print("; ".join(f"{what}: " + ", ".join(f"{path} ({len(rows)} rows)" for path, rows in files.items())
                    for what, files in (("episode rows", episodes), ("learning rows", learning)) if files))
    learning_rows = [row for rows in learning.values() for row in rows]
    print(report(episode_summary([row for rows in episodes.values() for row in rows]),
                 learning_summary(learning_rows) if learning_rows else None))
    return 0


# ==================================================================================================
# The numeric platform (numeric_platform.py): what pinning the kernels costs
# ==================================================================================================
# The pinned kernels (OpenBLAS Haswell, numpy's dispatch up to AVX2) against the machine's own, in fresh
# processes (the platform is fixed when numpy loads), started alternately so that drifts hit both alike:
#
#     python bench.py platform [--repeats 5]
#
# Each process times one inheriting robot's 30 asks (30 -> 59 points, D = 30, the paper's authors
# acquisition) and one 30 s sine episode of the penguin on flat ground (CPU seconds). On a machine whose
# own platform is the pinned one (an AVX2 CPU without AVX-512) both columns run the same code.

def platform_times() -> dict:
    """CPU seconds of one robot's asks and of one episode, in this process's numeric platform."""
    samples = parent_samples(np.random.default_rng(0), acquisition="authors")
    robot = compile_robot(json.loads(PENGUIN.read_text())["body"], "flat")
    targets = penguin_targets(robot.n_hinges, n_control_calls(DURATION))
    start = time.process_time()
    time_learning(samples, 1, acquisition="authors")
    asks = time.process_time() - start
    return {"asks": asks, "episode": _cpu_time(lambda: run_episode(robot, targets, DURATION)),
            "platform": numeric_platform.describe()}


def bench_platform(repeats: int = 5, out=print) -> dict:
    script = f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); import json, bench; " \
             "print(json.dumps(bench.platform_times()))"
    times = {"pinned": [], "native": []}
    for _ in range(repeats):
        for name in times:
            environ = {key: value for key, value in os.environ.items()  # this process's pin left out
                       if name == "pinned" or key not in numeric_platform.PINNED_ENVIRONMENT}
            environ[numeric_platform.SWITCH] = name
            result = subprocess.run([sys.executable, "-c", script], env=environ, capture_output=True, text=True,
                                    check=True)
            times[name].append(json.loads(result.stdout.splitlines()[-1]))
    medians = {name: {part: statistics.median(t[part] for t in runs) for part in ("asks", "episode")}
               for name, runs in times.items()}
    for name, runs in times.items():
        described = runs[0]["platform"]
        out(f"platform {name:6s} numpy {described['numpy_simd']:8s} {described['numpy_blas']}, scipy "
            f"{described['scipy_blas']}: 30 asks {medians[name]['asks']:6.2f} s  30 s episode "
            f"{medians[name]['episode']:6.2f} s  (CPU, median of {repeats})")
    for part in ("asks", "episode"):
        out(f"platform pinned / native, {part}: {medians['pinned'][part] / medians['native'][part]:.3f}")
    return medians


def main_platform(argv: list[str]) -> None:
    p = command.Parser(prog="python bench.py platform", description="pinned numeric platform vs this machine's own")
    p.add_argument("--repeats", type=int, default=5, help="processes per platform, started alternately "
                   "(default 5)")
    args = p.parse_args(argv)
    if args.repeats < 1:
        raise command.UsageError(f"--repeats must be at least 1, not {args.repeats}")
    bench_platform(args.repeats)


# ==================================================================================================
# Body rules (SPEC §5, §11): random bodies, mutation sizes, parent distances, moved nodes
# ==================================================================================================
# The figures of the body rules, beside the authors' (README, "Body rules measured"):
#
#     python bench.py bodies [--bodies 500] [--pool 50] [--generations 20] [--seed 0]
#
# Random bodies: developed modules, physical hinges and controller keys (genotype hinges: the BO search
# space) of --bodies random initial bodies. Drifting pool: --pool random genotypes, each replaced by its
# offspring every generation for --generations generations without selection (pool x generations
# offspring per controller): the modules one body mutation puts in or takes out of the genotype
# (|Δ module count|, mirrored copies counted twice), the authors' top-down distance of every offspring to
# its parent, and the offspring whose removes moved a node across the mirror plane (SPEC §5: flags are
# never updated). For those, `authors_development` transcribes the authors' BodyDeveloper
# (body_genotype_direct.py, branch alife2025) onto this package's genotype and frames: it places each
# copy of a mirrored node on its own (so one copy can be placed without its twin) and reads a mirrored
# copy's slots through the authors' face tables. Where it builds a body that is not mirror-symmetric
# although both copies of every pair were placed and no off-plane node sits on a single slot, the body
# is one that this package's development (second copy = reflection of the first) cannot express.

MUTATION_SIZE_BINS = 7  # offspring with 0, 1, …, 5 and 6 or more modules changed
DISTANCE_BINS = 6  # top-down distance 0, 1, …, 4 and 5 or more
AUTHORS_MAX_GRID = 20  # the authors' developer stops placing once its cell list holds more than 20 cells
AUTHORS_NOT_STRAIGHT = {"left": "up", "up": "left", "right": "down", "down": "right"}  # a central module rolled 90°
AUTHORS_MIRROR_ROLLED = {"up": "down", "down": "up"}  # a mirrored copy below a rolled spine
AUTHORS_MIRROR = {"left": "right", "right": "left"}  # a mirrored copy


def drifting_pool(rng: np.random.Generator, controller: str, pool_size: int,
                  generations: int) -> list[tuple[Genotype, Genotype, str]]:
    """(parent, offspring, kind of body mutation) of a pool of random genotypes evolving without
    selection: every generation each member is replaced by its offspring."""
    pool, triples = [random_genotype(rng) for _ in range(pool_size)], []
    for _ in range(generations):
        offspring = [mutate(parent, rng, controller) for parent in pool]
        triples += [(parent, child, kind) for parent, (child, kind) in zip(pool, offspring)]
        pool = [child for child, _ in offspring]
    return triples


def modules_changed(parent: Genotype, child: Genotype) -> int:
    """Modules a body mutation put into or took out of the genotype: |genotype_size(child) −
    genotype_size(parent)|, mirrored copies counted twice."""
    return abs(genotype_size(child) - genotype_size(parent))


def binned(values, bins: int) -> tuple[int, ...]:
    """Counts of 0, 1, …, bins − 2 and bins − 1 or more."""
    row = [0] * bins
    for value in values:
        row[min(value, bins - 1)] += 1
    return tuple(row)


def mutation_size_table(triples) -> dict[str, tuple[int, ...]]:
    """Per body-mutation kind, the number of offspring with 0, 1, …, 5 and 6 or more modules changed."""
    kinds = sorted({kind for _, _, kind in triples})
    return {kind: binned([modules_changed(a, b) for a, b, k in triples if k == kind], MUTATION_SIZE_BINS)
            for kind in kinds}


def _slot_sorted(node: Node) -> Node:
    """`node` with every node's children sorted by slot name (the order before RULES_VERSION 3)."""
    return dataclasses.replace(node, children=tuple(sorted((slot, _slot_sorted(child)) for slot, child in node.children)))


def moved_nodes(genotype: Genotype) -> dict[str, bool]:
    """Whether a remove moved a node across the mirror plane (its flag is not its place's): an off-plane
    node on a single-copy place (built once, with its own faces), a central node below the core's pair
    (built twice, as reflections)."""
    places = [(node.central, copies == 1) for _, node, copies in walk(genotype.body)]
    return {"off-plane on the plane": any(single and not central for central, single in places),
            "central in the pair": any(central and not single for central, single in places)}


def authors_development(genotype: Genotype) -> tuple[dict[tuple[int, int, int], str], int]:
    """The authors' BodyDeveloper on our genotype: {grid cell: module type}, and the number of genotype
    nodes of which some copies but not all were placed (our development places all or none). Breadth-
    first in insertion order; each copy is placed on its own (cell free, fewer than 21 cells placed);
    a mirrored copy has its rotation reversed (π/2 -> 3π/2) and reads its slots through the authors'
    tables: a central module below an odd number of rolled central hinges through AUTHORS_NOT_STRAIGHT
    (mirrored or not), a mirrored copy through AUTHORS_MIRROR_ROLLED below such hinges, else
    AUTHORS_MIRROR; when a pair's first copy is not placed the second is built unmirrored (their loop
    skips the toggle). Their faces are the physical faces, as genotype.develop's (which is now
    their developer too: this transcription is kept as an independent check of it)."""
    cells = {(0, 0, 0): "core"}
    tried, placed = Counter(), Counter()  # genotype path -> copies tried, copies placed
    queue = deque([(genotype.body, (), np.eye(3, dtype=int), (0, 0, 0), False, True)])  # ..., mirror, straight
    while queue:
        node, path, frame, cell, mirror, straight = queue.popleft()
        keys = authors_keys(node)
        for slot, child in node.children:
            direction_mirror = mirror
            for direction in keys[slot].split(","):
                tried[path + (slot,)] += 1
                rotation = (3 * math.pi / 2 if child.rotation else 0.0) if direction_mirror else child.rotation
                if node.central and not straight:
                    face = AUTHORS_NOT_STRAIGHT.get(direction, direction)
                else:
                    face = (AUTHORS_MIRROR_ROLLED if not straight else AUTHORS_MIRROR).get(direction, direction) if mirror else direction
                child_frame_ = child_frame(frame, face, rotation)
                child_cell = tuple(int(v) for v in np.add(cell, child_frame_[:, 0]))
                if child_cell in cells or len(cells) > AUTHORS_MAX_GRID:
                    continue
                cells[child_cell] = child.type
                placed[path + (slot,)] += 1
                rolled = child.central and child.rotation != 0.0
                queue.append((child, path + (slot,), child_frame_, child_cell, direction_mirror, straight != rolled))
                direction_mirror = not direction_mirror
    return cells, sum(0 < placed[path] < n for path, n in tried.items())


def mirror_symmetric(cells: dict[tuple[int, int, int], str]) -> bool:
    """Whether the cells are symmetric under x -> -x, the plane of the core's pair (front, back)."""
    return all(cells.get((-x, y, z)) == kind for (x, y, z), kind in cells.items())


def random_body_figures(rng: np.random.Generator, n: int) -> dict:
    """Developed modules, physical hinges and controller keys of n random bodies (and the modules and
    hinges the authors' developer places for the same genotypes)."""
    rows = []
    for _ in range(n):
        genotype = random_genotype(rng)
        body, (theirs, _) = develop(genotype), authors_development(genotype)
        ours = {cell: node["type"] for node, cell, _ in module_poses(body.tree)}
        rows.append((genotype_size(genotype), body.n_modules, len(body.hinges), len(gene_ids(genotype)),
                     len(theirs), sum(kind == "hinge" for kind in theirs.values()), theirs == ours))
    size, modules, hinges, keys, their_modules, their_hinges, same = np.array(rows).T
    return {"genotype": (int(size.min()), int(size.max())), "modules": (int(modules.min()), int(modules.max())),
            "mean_modules": modules.mean(), "mean_hinges": hinges.mean(), "mean_keys": keys.mean(),
            "authors_modules": (int(their_modules.min()), int(their_modules.max())),
            "authors_mean_modules": their_modules.mean(), "authors_mean_hinges": their_hinges.mean(),
            "authors_same_cells": int(same.sum())}


def pool_figures(triples) -> dict:
    """Mutation sizes, top-down distances (all offspring, per kind; single removes also with children
    sorted by slot), and moved nodes of a drifting pool's (parent, offspring, kind) triples."""
    distances = [top_down_distance(a, b) for a, b, _ in triples]
    removes = [(a, b) for a, b, kind in triples if kind == "remove"]
    sorted_distances = [top_down_distance(Genotype(_slot_sorted(a.body), a.alternating, a.next_gene),
                                          Genotype(_slot_sorted(b.body), b.alternating, b.next_gene)) for a, b in removes]
    moved = Counter(dict.fromkeys(("moved", "off-plane on the plane", "central in the pair"), 0))
    for _, child, _ in triples:
        where = moved_nodes(child)
        theirs, half_placed = authors_development(child)
        ours = {cell: node["type"] for node, cell, _ in module_poses(develop(child).tree)}
        moved["moved"] += any(where.values())
        moved.update(key for key, value in where.items() if value)
        moved["authors: the same cells as ours"] += theirs == ours
        moved["authors: a copy placed without its twin"] += half_placed > 0
        moved["authors: asymmetric, every copy with its twin, no off-plane node on the plane (ours cannot express)"] += (
            not half_placed and not where["off-plane on the plane"] and not mirror_symmetric(theirs))
    return {"sizes": mutation_size_table(triples), "distances": binned(distances, DISTANCE_BINS),
            "distances_by_kind": {kind: binned([d for d, (_, _, k) in zip(distances, triples) if k == kind], DISTANCE_BINS)
                                  for kind in sorted({k for _, _, k in triples})},
            "remove_distances": binned([d for d, (_, _, k) in zip(distances, triples) if k == "remove"], DISTANCE_BINS),
            "remove_distances_sorted": binned(sorted_distances, DISTANCE_BINS),
            "removes_changed_by_order": sum(top_down_distance(a, b) != d for (a, b), d in zip(removes, sorted_distances)),
            "moved": dict(moved), "n": len(triples)}


def bench_bodies(bodies: int = 500, pool: int = 50, generations: int = 20, seed: int = 0, out=print) -> dict:
    random_bodies = random_body_figures(np.random.default_rng(seed), bodies)
    f = random_bodies
    out(f"bodies {bodies} random: genotype {f['genotype'][0]}-{f['genotype'][1]} modules; developed "
        f"{f['modules'][0]}-{f['modules'][1]}, mean {f['mean_modules']:.2f}; physical hinges {f['mean_hinges']:.2f}; "
        f"controller keys {f['mean_keys']:.2f}  |  the authors' developer: {f['authors_modules'][0]}-"
        f"{f['authors_modules'][1]}, mean {f['authors_mean_modules']:.2f}, hinges {f['authors_mean_hinges']:.2f}, "
        f"the same cells as ours {f['authors_same_cells']}  "
        f"(authors' code: 10-20, 4.6 hinges, 3.25 keys)")
    figures = {"random": random_bodies}
    for controller in ("sine", "cpg"):
        pooled = pool_figures(drifting_pool(np.random.default_rng(seed), controller, pool, generations))
        figures[controller] = pooled
        n = pooled["n"]
        out(f"pool {controller} ({pool} x {generations} = {n} offspring): modules changed 0, 1, ..., 5, 6+ "
            + "  ".join(f"{kind} {row}" for kind, row in pooled["sizes"].items()))
        d = pooled["distances"]
        out(f"pool {controller} top-down distance 0, 1, ..., 4, 5+: {d}  distance 1: {100 * d[1] / n:.0f} %  "
            f">= 3: {100 * sum(d[3:]) / n:.0f} %  by kind "
            + "  ".join(f"{kind} {row}" for kind, row in pooled["distances_by_kind"].items()))
        out(f"pool {controller} removes' top-down distance, children in insertion order {pooled['remove_distances']} "
            f"/ sorted by slot {pooled['remove_distances_sorted']}: {pooled['removes_changed_by_order']} of "
            f"{sum(pooled['remove_distances'])} differ")
        out(f"pool {controller} offspring (of {n}) with "
            + ",  ".join(f"{key} {value}" for key, value in pooled["moved"].items()), flush=True)
    return figures


def main_bodies(argv: list[str]) -> None:
    p = command.Parser(prog="python bench.py bodies", description="the body rules' figures: random bodies, "
                         "mutation sizes, top-down distances and moved nodes on a drifting pool")
    for name, default in {"bodies": 500, "pool": 50, "generations": 20, "seed": 0}.items():
        p.add_argument(f"--{name}", type=int, default=default, help=f"default {default}")
    args = p.parse_args(argv)
    check_limits(args, {"bodies": (1, MAX_POPULATION), "pool": (1, MAX_POPULATION),  # initial bodies: a population
                        "generations": (1, MAX_GENERATIONS), "seed": LIMITS["seed"]})  # a run's bounds (evolution.py)
    bench_bodies(args.bodies, args.pool, args.generations, args.seed)


# ==================================================================================================
# Command line
# ==================================================================================================

def check_limits(args, limits: dict[str, tuple[int, int]]) -> None:
    """UsageError for the first flag outside its (lowest, highest) (bounds of evolution.py, as reproduce.py
    applies them), in the words of Config's refusal."""
    for name, (lowest, highest) in limits.items():
        if not lowest <= getattr(args, name) <= highest:
            raise command.UsageError(f"--{name} must be in {lowest}..{highest}, not {getattr(args, name)}")


BENCHMARKS = {  # name: (its command line, argv after the name; what it measures; s of CPU at its default sizes)
    "sim": (main_sim, "episode time per terrain, ratio to a bare mj_step loop, the authors' fields vs boxes",
            236),
    "gp": (main_gp, "ask() cost and share of learning, exact vs authors; UCB and BO vs bayes_opt 2.0.4", 464),
    "experiment": (main_experiment, "--workers 2 vs 1, time outside the simulator, core-hours of a paper run",
                   991),
    "grid": (main_grid, "busy fraction of the workers: a grid run by run vs on one pool", 103),
    "physics": (main_physics, "the physics-fidelity study's figures, from its committed rows (--from)", 1.7),
    "platform": (main_platform, "the pinned numeric platform's cost: its kernels vs this machine's own", 58),
    "bodies": (main_bodies, "random bodies, mutation sizes, parent distances, moved nodes (SPEC §5, §11)", 3.9),
}
ALL = ("sim", "gp", "experiment")  # what `all` runs
MEASURED_WITH = ("CPU time of all its processes (/usr/bin/time), MuJoCo 2.3.7, on the 2-core development machine "
                 "beside other work: docs/measured.md")


def about(seconds: float) -> str:
    """A measured duration, rounded for reading: "4 s", "2 min"."""
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.0f} min"


def listing() -> str:
    """What `python bench.py` prints: each benchmark, what it measures and how long it takes."""
    lines = ["python bench.py NAME runs one benchmark at its default sizes (NAME --help: its flags):", ""]
    lines += [f"  {name:<11} {about(cpu):>7}  {what}" for name, (_, what, cpu) in BENCHMARKS.items()]
    lines += [f"  {'all':<11} {about(sum(BENCHMARKS[name][2] for name in ALL)):>7}  {', '.join(ALL)}, one after "
              f"another", "", f"Times: {MEASURED_WITH}."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = command.Parser(prog="python bench.py", description=__doc__,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("benchmark", choices=(*BENCHMARKS, "all"), nargs="?", default=None,
                   help=f"which benchmark (none: list them, with their times; all = {', '.join(ALL)}); "
                        f"BENCHMARK --help for its flags")
    p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    name = "bench.py"
    try:
        args = p.parse_args(argv)
        if args.benchmark is None:
            print(listing(), end="")
            return 0
        if args.benchmark == "all":
            if args.rest in (["--help"], ["-h"]):
                p.print_help()
                return 0
            if args.rest:
                raise command.UsageError(f"all takes no flags ({' '.join(args.rest)}): run one benchmark with "
                                           f"its flags, e.g. python bench.py gp --seeds 5")
        for benchmark in ALL if args.benchmark == "all" else (args.benchmark,):
            name = f"bench.py {benchmark}"
            BENCHMARKS[benchmark][0](args.rest)
        command.simulator_notice()  # after the figures: a refusal stays one line
        return 0
    except (command.UsageError, OSError) as error:  # OSError: e.g. a --from file that cannot be read
        return command.one_line_error(name, error)


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.default_int_handler)  # loaded: a Ctrl-C is main's to report
    sys.exit(main())
