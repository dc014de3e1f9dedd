"""Speed of the episode loop and of the terrains (issue 2), measured side by side in one run.

    python bench_sim.py            # penguin body, 30 s episodes, median of 5 per figure

For every terrain: the time of run_episode, of a bare loop of single mujoco.mj_step calls
that writes the same targets at the same steps (identical physics), and their ratio (target
≤ 1.05). Times are CPU seconds of this process (the machine is shared), medians of
alternating runs. Flat, hills and steps are also timed as height fields of the same surface, to show
what the boxes and prisms save.
"""

import json
import pathlib
import statistics
import time

import mujoco
import numpy as np

from controllers import JOINT_LIMIT, n_control_calls
from simulation import compile_robot, run_episode
from terrains import TERRAINS, terrain_mjcf

PENGUIN = pathlib.Path(__file__).with_name("data") / "penguin.json"
DURATION = 30.0  # s


def penguin_targets(n_hinges: int, n_calls: int) -> np.ndarray:
    """The reference fixture's open-loop controller: 0.8·sin(0.2·k + i·π/2), clipped."""
    k, i = np.arange(n_calls)[:, None], np.arange(n_hinges)
    return np.clip(0.8 * np.sin(0.2 * k + i * np.pi / 2), -JOINT_LIMIT, JOINT_LIMIT)


def bare_step_loop(robot, targets: np.ndarray) -> None:
    """The same episode as one mujoco.mj_step call per step and nothing else."""
    model, data = robot.model, robot.data
    mujoco.mj_resetData(model, data)
    for step in range(robot.steps_per_call * (len(targets) + 1)):
        call, offset = divmod(step, robot.steps_per_call)
        if offset == 0 and call > 0:
            data.ctrl[robot.position_actuators] = targets[call - 1]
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


if __name__ == "__main__":
    bench_sim()
