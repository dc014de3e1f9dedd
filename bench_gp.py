"""Benchmark of gp.py (issue 4; SPEC.md §7): the cost of ask() in the paper's largest case, its share
of one robot's learning, and the acquisition maximiser against the authors' setting.

    python bench_gp.py

Figures are medians (the machine is shared). bench_gp() is merged into bench.py by the lead.
BLAS threads: OpenBLAS's default of one thread per core makes these small matrix products up to
10× slower when the other core is busy (measured: 30 asks 4.3 s instead of 0.7 s), so the entry
point pins it to 1 before numpy is imported; learning tasks run in parallel processes anyway.
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # must precede the numpy import; see above

import time
from pathlib import Path

import mujoco
import numpy as np
from scipy.optimize import Bounds, minimize

import gp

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


if __name__ == "__main__":
    bench_gp()
