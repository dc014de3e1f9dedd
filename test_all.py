"""Every test of the package, in one file: oracle tests (the robot model against Revolve2's compiled
model, the GP against a naive dense implementation, statistics against known values), exact
regressions (same seed, same results; a resumed run equals an uninterrupted one; results do not
depend on the number of workers) and smoke tests (tiny configurations end to end).

    python -m pytest test_all.py              # everything (a few minutes on 2 cores)
    python -m pytest test_all.py -m "not slow"  # the fast part while iterating

Sections follow the modules: simulation, genotype, gp, the experiment, analysis, rendering, physics.
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: the GP's small products, one thread

import csv
import hashlib
import json
import math
import pathlib
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from collections import Counter
from functools import lru_cache

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import minimize
from scipy.spatial.distance import cdist
from scipy.stats import mannwhitneyu

import analysis
import bench
import evolution
import genotype
import gp
import render
import reproduce
import studies
from analysis import a12, holm, magnitude, mann_whitney, stars
from bench import BODY, CONTROLLER, episode_summary, read_rows
from controllers import (CONTROL_PERIOD, JOINT_LIMIT, cpg_states, cpg_targets, cpg_weights, episode_targets,
    hinge_params, n_control_calls, neighbours, sine_targets)
from database import ResultsStore
from evolution import Config, INHERITED, body_evaluator, config_json, learn, load_individual, stream
from genotype import (Genotype, MAX_MODULES, MIRROR, Node, child_frame, develop, from_json, gene_ids,
    genotype_size, module_poses, mutate, params_of, params_vector, random_genotype, random_walk_add,
    remove_node, to_json, tree_edit_distance)
from simulation import PHYSICS, compile_robot, fitness, lowest_point, run_episode
from terrains import TERRAINS, ridge_peaks, rugged_heights, terrain_mjcf

HERE = os.path.dirname(os.path.abspath(__file__))


# ==================================================================================================
# Robot model, terrains, episodes and controllers (SPEC §2-4, §6): oracle against Revolve2
# ==================================================================================================

DATA = pathlib.Path(__file__).with_name("data")
PENGUIN = json.loads((DATA / "penguin.json").read_text())
REVOLVE2_TO_OURS = np.diag([-1.0, -1.0, 1.0])  # Revolve2's frame is ours rotated 180° about z


def penguin_fixture_targets(n_hinges, n_calls):
    k, i = np.arange(n_calls)[:, None], np.arange(n_hinges)
    return np.clip(0.8 * np.sin(k * 0.05 * 4.0 + i * np.pi / 2), -JOINT_LIMIT, JOINT_LIMIT)


@pytest.fixture(scope="module")
def penguin_on_plane():
    return compile_robot(PENGUIN["body"], "plane")


@pytest.fixture(scope="module")
def revolve2():
    model = mujoco.MjModel.from_xml_path(str(DATA / "penguin_revolve2.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def spawned(robot):
    mujoco.mj_resetData(robot.model, robot.data)
    mujoco.mj_forward(robot.model, robot.data)
    return robot.model, robot.data


### Robot model against the Revolve2 oracle

def test_penguin_masses_match_revolve2(penguin_on_plane):
    reference = PENGUIN["compiled_model_from_revolve2"]
    model = penguin_on_plane.model
    robot_bodies = [b for b in range(model.nbody) if model.body_rootid[b] == model.body("core").id]
    masses = model.body_mass[robot_bodies]
    assert len(masses) == len(reference["body_masses_kg"]) == 1 + PENGUIN["hinges"]
    np.testing.assert_allclose(sorted(masses), sorted(reference["body_masses_kg"]), rtol=0, atol=1e-6)
    assert abs(masses.sum() - reference["total_robot_mass_kg"]) < 1e-6
    assert abs(model.body("core").mass[0] - reference["body_masses_kg"][0]) < 1e-6  # density-derived root


def _world_boxes(model, data):
    """(centre, axis-aligned half extents) of every box not on the world body."""
    boxes = []
    for g in range(model.ngeom):
        if model.geom_bodyid[g] > 0:
            R = data.geom_xmat[g].reshape(3, 3)
            boxes.append((data.geom_xpos[g].copy(), np.abs(R) @ model.geom_size[g]))
    return boxes


def test_penguin_geometry_and_centres_of_mass_match_revolve2(penguin_on_plane, revolve2):
    model, data = spawned(penguin_on_plane)
    ref_model, ref_data = revolve2
    ours = _world_boxes(model, data)
    theirs = [(REVOLVE2_TO_OURS @ p, e) for p, e in _world_boxes(ref_model, ref_data)]
    assert len(ours) == len(theirs) == PENGUIN["compiled_model_from_revolve2"]["ngeom"] - 1
    for centre, extent in ours:  # every box of ours is one of theirs, in the same place
        mismatch = min(np.abs(centre - c).max() + np.abs(extent - e).max() for c, e in theirs)
        assert mismatch < 1e-9
    ours_com = sorted(tuple(np.round(data.xipos[b], 9)) + (round(model.body_mass[b], 9),)
                      for b in range(1, model.nbody))
    theirs_com = sorted(tuple(np.round(REVOLVE2_TO_OURS @ ref_data.xipos[b], 9)) + (round(ref_model.body_mass[b], 9),)
                        for b in range(1, ref_model.nbody) if ref_model.body_mass[b] > 0)
    np.testing.assert_allclose(ours_com, theirs_com, atol=1e-7)  # Revolve2 wrote 6 significant digits


def test_penguin_joints_and_actuators(penguin_on_plane):
    model = penguin_on_plane.model
    assert penguin_on_plane.n_hinges == PENGUIN["hinges"] == model.njnt - 1
    for i in range(penguin_on_plane.n_hinges):
        joint = model.joint(f"hinge{i}")
        assert math.isclose(joint.range[1], JOINT_LIMIT) and math.isclose(joint.armature[0], 0.02)
        assert joint.damping[0] == 0.0 and joint.frictionloss[0] == 0.0
        position, velocity = model.actuator(f"hinge{i}_position"), model.actuator(f"hinge{i}_velocity")
        assert position.trnid[0] == velocity.trnid[0] == joint.id
        assert position.id == penguin_on_plane.position_actuators[i]
        assert position.gainprm[0] == 5.0 and position.biasprm[1] == -5.0
        assert velocity.gainprm[0] == 0.05 and velocity.biasprm[2] == -0.05
        assert not position.ctrllimited and not position.forcelimited
    assert model.opt.timestep == PHYSICS["paper"].timestep == 0.001
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert PHYSICS["paper"].steps_per_call == 50


def test_hinge_order_is_depth_first_preorder_and_axes_follow_rotation():
    tree = {"type": "core", "children": {
        "front": {"type": "hinge", "rotation": 0.0, "gene": 7, "children": {
            "attachment": {"type": "hinge", "rotation": math.pi / 2}}},
        "left": {"type": "hinge", "rotation": 0.0}}}
    model, data = spawned(compile_robot(tree, "plane"))
    core = data.body("core").xpos
    joint = lambda i: data.joint(f"hinge{i}")
    np.testing.assert_allclose(joint(0).xanchor - core, [0.0445 + 0.034525, 0, 0], atol=1e-12)
    np.testing.assert_allclose(joint(1).xanchor - core, [0.0445 + 2 * 0.034525 + 0.04915, 0, 0], atol=1e-12)
    np.testing.assert_allclose(joint(2).xanchor - core, [0, 0.0445 + 0.034525, 0], atol=1e-12)
    np.testing.assert_allclose(np.abs(joint(0).xaxis), [0, 1, 0], atol=1e-12)  # pitches up and down
    np.testing.assert_allclose(np.abs(joint(1).xaxis), [0, 0, 1], atol=1e-12)  # rolled π/2: swings sideways
    np.testing.assert_allclose(np.abs(joint(2).xaxis), [1, 0, 0], atol=1e-12)


@pytest.mark.parametrize("terrain,clearance", [("plane", 0.0)] + [(t, 0.1) for t in TERRAINS])
def test_spawn_lowest_point_and_joints_at_zero(terrain, clearance):
    robot = compile_robot(PENGUIN["body"], terrain)
    model, data = spawned(robot)
    assert abs(lowest_point(model, data) - clearance) < 1e-12
    np.testing.assert_array_equal(data.qpos[7:], 0.0)
    np.testing.assert_allclose(data.body("core").xpos[:2], 0.0)


@pytest.mark.slow
def test_penguin_displacement_on_plane_matches_revolve2(penguin_on_plane):
    """Recorded with mujoco 4.0.1: 1.539050 m here vs 1.559297 m from Revolve2 (−1.3 %). The
    Revolve2 XML itself under this episode loop gives 1.5264 m: the gap is chaos-amplified detail
    (body order, Revolve2's rotated-box inertias, its float-time control schedule), not geometry."""
    targets = penguin_fixture_targets(penguin_on_plane.n_hinges, n_control_calls(30.0))
    episode = run_episode(penguin_on_plane, targets)
    assert episode.trajectory.shape == (151, 3) and not episode.failed
    start = np.array(PENGUIN["episode"]["start_core_position_m"])
    np.testing.assert_allclose(episode.trajectory[0], start, atol=1e-12)
    displacement = np.linalg.norm(episode.trajectory[-1, :2] - episode.trajectory[0, :2])
    expected = PENGUIN["episode"]["xy_displacement_m"]["mujoco_" + mujoco.__version__]
    assert abs(displacement - expected) / expected < 0.05, displacement


### Terrains (measured on the compiled MuJoCo geometry with rays)

def _surface(terrain_name):
    terrain = terrain_mjcf(terrain_name)
    model = mujoco.MjModel.from_xml_string(
        f"<mujoco><asset>{terrain.assets}</asset><worldbody>{terrain.worldbody}</worldbody></mujoco>")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geom = np.zeros(1, dtype=np.int32)

    def height(x, y, top=10.0):
        distance = mujoco.mj_ray(model, data, np.array([x, y, top]), np.array([0, 0, -1.0]), None, 1, -1, geom)
        return top - distance if distance >= 0 else -np.inf
    return height


def test_flat_strip_extent():
    height = _surface("flat")
    for x, y in [(-0.99, 0), (0, 2.99), (0, -2.99), (38.99, 0), (20, 1)]:
        assert height(x, y) == pytest.approx(0.0, abs=1e-12)
    for x, y in [(0, 3.01), (0, -3.01), (-1.01, 0), (39.01, 0)]:
        assert height(x, y) == -np.inf  # nothing there: a robot can fall off


MESH_TOLERANCE = 1e-6  # m; MuJoCo stores mesh vertices in single precision


def test_hills_ridges():
    height = _surface("hills")
    peaks = 0.633 + 2.041 * np.arange(10)
    np.testing.assert_allclose(ridge_peaks(), peaks)
    for y in (-2.9, 0.0, 2.9):
        for peak in peaks[:9]:
            assert height(peak, y) == pytest.approx(0.2, abs=MESH_TOLERANCE)
            assert height(peak - 0.204, y) == pytest.approx(0.1, abs=MESH_TOLERANCE)  # triangular flanks
            assert height(peak + 0.204, y) == pytest.approx(0.1, abs=MESH_TOLERANCE)
            assert height(peak + 1.0, y) == pytest.approx(0.0, abs=MESH_TOLERANCE)  # flat between ridges
    assert height(0.0, 0.0) == pytest.approx(0.0, abs=MESH_TOLERANCE)
    assert height(18.9, 0.0) == pytest.approx(0.2 * (1 - (19.002 - 18.9) / 0.408), abs=MESH_TOLERANCE)  # cut at x = 19
    assert height(0.0, 3.1) == -np.inf


def test_steps_staircase():
    height = _surface("steps")
    starts = 0.633 + 2.041 * np.arange(9)
    assert height(0.0, 0.0) == pytest.approx(0.0, abs=MESH_TOLERANCE)
    assert height(0.6, 0.0) == pytest.approx(0.0, abs=MESH_TOLERANCE)
    for k, start in enumerate(starts):
        assert height(start + 0.204, 1.0) == pytest.approx(0.25 * k + 0.125, abs=MESH_TOLERANCE)  # mid-ramp
        assert height(start + 0.408 + 0.8, -1.0) == pytest.approx(0.25 * (k + 1), abs=MESH_TOLERANCE)  # tread
    assert height(18.0, 0.0) == pytest.approx(2.25, abs=MESH_TOLERANCE)
    assert height(18.99, 2.9) == pytest.approx(2.25, abs=MESH_TOLERANCE)


def test_rugged_height_field():
    x, y, heights = rugged_heights()
    assert heights.shape == (100, 100) and x[0] == -1 and x[-1] == 19 and y[0] == -10 and y[-1] == 10
    np.testing.assert_array_equal(heights, rugged_heights()[2])  # deterministic
    walls = [int(np.argmin(np.abs(y - w))) for w in (-3.13, 2.93)]
    np.testing.assert_allclose(y[walls], [-3.13, 2.93], atol=0.005)
    np.testing.assert_array_equal(heights[walls], 0.6)
    noise_rows = np.setdiff1d(np.arange(100), walls)
    assert np.all(heights[noise_rows][:, x < 0.62] == 0.0)  # flat start zone
    noise = heights[noise_rows][:, x >= 0.62]
    assert np.abs(noise).max() < 0.2 and noise.min() < -0.1 and noise.max() > 0.1
    assert 0.035 < noise.std() < 0.055  # SPEC: ≈ 0.042 m
    lag = np.corrcoef(noise[:, :-1].ravel(), noise[:, 1:].ravel())[0, 1]
    assert abs(lag) < 0.5  # neighbouring vertices nearly uncorrelated
    height = _surface("rugged")  # the compiled surface passes through every vertex
    for j in range(1, 99, 7):
        for i in range(1, 99, 7):
            assert height(x[i], y[j]) == pytest.approx(heights[j, i], abs=1e-6)
    assert height(5.0, y[walls[0]]) == pytest.approx(0.6, abs=1e-6)


### Episodes

@pytest.fixture(scope="module")
def penguin_on_flat():
    return compile_robot(PENGUIN["body"], "flat")


def test_episode_repeats_bit_identically(penguin_on_flat):
    duration = 2.0
    targets = penguin_fixture_targets(penguin_on_flat.n_hinges, n_control_calls(duration))
    first = run_episode(penguin_on_flat, targets, duration)
    other = run_episode(penguin_on_flat, -targets, duration)  # in between, to dirty the MjData
    again = run_episode(penguin_on_flat, targets, duration)
    assert first.trajectory.shape == (11, 3) and not first.failed
    np.testing.assert_array_equal(first.trajectory, again.trajectory)
    assert first.fitness == again.fitness == first.trajectory[-1, 0] - first.trajectory[0, 0]
    assert not np.array_equal(first.trajectory, other.trajectory)


def test_control_schedule_and_clipping(penguin_on_flat):
    duration = 0.2  # calls at 0.05, 0.10, 0.15 s
    targets = np.full((n_control_calls(duration), penguin_on_flat.n_hinges), 0.3)
    targets[-1] = 5.0
    run_episode(penguin_on_flat, targets, duration)
    assert n_control_calls(duration) == 3 and n_control_calls(30.0) == 599
    assert penguin_on_flat.data.time == pytest.approx(duration)
    np.testing.assert_array_equal(penguin_on_flat.data.ctrl[penguin_on_flat.position_actuators], JOINT_LIMIT)
    with pytest.raises(ValueError):
        run_episode(penguin_on_flat, targets[:-1], duration)


def test_robot_pushed_off_the_strip_scores_zero():
    robot = compile_robot(PENGUIN["body"], "flat")
    robot.model.qpos0[robot.root_qpos.start + 1] = 3.6  # beside the strip (y ∈ [−3, 3])
    robot.model.opt.gravity[0] = 3.0  # and pushed forward while it falls
    duration = 1.6
    episode = run_episode(robot, np.zeros((n_control_calls(duration), robot.n_hinges)), duration)
    assert episode.trajectory[-1, 2] < -1.0 and episode.trajectory[-1, 0] > 1.0
    assert episode.fitness == 0.0 and not episode.failed


def test_unstable_model_is_flagged_not_raised(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo's default printer would append its warnings to ./MUJOCO_LOG.TXT
    robot = compile_robot(PENGUIN["body"], "flat")
    robot.model.actuator_gainprm[robot.position_actuators, 0] = 1e12  # absurd position gains
    robot.model.actuator_biasprm[robot.position_actuators, 1] = -1e12
    duration = 2.0
    targets = penguin_fixture_targets(robot.n_hinges, n_control_calls(duration))
    episode = run_episode(robot, targets, duration)
    assert episode.failed and episode.fitness == 0.0
    nan = run_episode(compile_robot(PENGUIN["body"], "flat"), np.full_like(targets, np.nan), duration)
    assert nan.failed and nan.fitness == 0.0
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()  # flagged in the episode, not littered into the folder


def test_fitness_rules():
    t = np.linspace(0.0, 1.0, 151)
    # a smooth forward walk; its first sample one regular step from the origin
    walk = np.stack([t + t[1], 0.1 * np.sin(7 * t), np.full_like(t, 0.05)], axis=1)
    assert fitness(walk) == pytest.approx(1.0)
    one_jump, two_jumps = walk.copy(), walk.copy()
    one_jump[80:, 0] += 0.5
    two_jumps[80:, 0] += 0.5
    two_jumps[120:, 0] += 0.5
    assert fitness(one_jump) == pytest.approx(1.5)  # a single outlier step is tolerated
    assert fitness(two_jumps) == 0.0
    fell = walk.copy()
    fell[-1, 2] = -1.01
    assert fitness(fell) == 0.0
    assert fitness(-walk * [1, 1, -1]) == pytest.approx(-1.0)  # signed


### Controllers

def test_sine_targets_mirrored_pair():
    params = np.array([[0.5, 0.0, 0.5], [0.5, 0.0, 0.5], [0.5, 0.25, 0.6]])
    mirrored = np.array([False, True, False])
    same = sine_targets(params, mirrored, alternating=False, n_calls=6)
    alternating = sine_targets(params, mirrored, alternating=True, n_calls=6)
    assert same.shape == (6, 3)
    assert same[5, 0] == same[5, 1] == pytest.approx(0.5 * math.sin(1.0))  # k = 5: 0.2·k = 1 rad
    assert alternating[5, 0] == pytest.approx(0.42073549240394825)
    assert alternating[5, 1] == pytest.approx(-0.42073549240394825)  # phase offset π
    assert same[0, 2] == alternating[0, 2] == pytest.approx(0.5 + 0.1)  # P = π/2, O = 0.1
    clipped = sine_targets(np.array([[1.0, 0.25, 1.0]]), np.array([False]), False, 1)
    assert clipped[0, 0] == JOINT_LIMIT


def test_neighbours_by_manhattan_distance():
    cells = [(0, 0, 0), (1, 0, 0), (0, 2, 0), (3, 0, 0), (1, 1, 0), (0, 0, 1)]
    assert neighbours(cells) == [(0, 1, 1), (0, 2, 2), (0, 4, 2), (0, 5, 1), (1, 3, 2), (1, 4, 1),
                                 (1, 5, 2), (2, 4, 2)]  # (0,3), (1,2), (4,5) … are 3 or more apart


def test_cpg_weight_matrix():
    params = np.array([[1.0, 0.5, 0.0], [0.75, 0.25, 1.0], [0.0, 1.0, 0.5]])
    W = cpg_weights(params, [(0, 0, 0), (1, 0, 0), (2, 0, 0)])  # pairs (0,1,1), (0,2,2), (1,2,1)
    x, y = [0, 1, 2], [3, 4, 5]
    np.testing.assert_array_equal(W[x, y], [4.0, 2.0, -4.0])
    np.testing.assert_array_equal(W[y, x], [-4.0, -2.0, 4.0])
    assert W[0, 1] == 0.0 and W[1, 0] == -0.0  # w_0^1 = 8·0.5 − 4
    assert W[0, 2] == -4.0 and W[2, 0] == 4.0  # w_0^2
    assert W[1, 2] == -2.0 and W[2, 1] == 2.0  # w_1^1
    assert not W[3:, 3:].any()  # y neurons are not coupled to each other


def test_cpg_rk4_matches_solve_ivp():
    rng = np.random.default_rng(3)
    params = rng.uniform(0.3, 0.7, size=(4, 3))  # moderate weights
    cells = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (3, 1, 0)]
    W = cpg_weights(params, cells)
    n_calls = 40
    states = cpg_states(W, n_calls, clip=False)
    times = CONTROL_PERIOD * np.arange(1, n_calls + 1)
    exact = solve_ivp(lambda t, s: W @ s, (0, times[-1]), np.full(8, 0.5 * math.sqrt(2)),
                      t_eval=times, rtol=1e-12, atol=1e-12, method="DOP853").y.T
    np.testing.assert_allclose(states, exact, atol=1e-4)
    assert np.abs(exact).max() > 0.1
    targets = cpg_targets(params, cells, n_calls)
    clipped = cpg_states(W, n_calls)
    assert np.abs(clipped).max() <= 1.0
    np.testing.assert_allclose(targets, clipped[:, :4] * JOINT_LIMIT)


def test_episode_targets_and_hinge_params():
    class Hinge:
        def __init__(self, gene, mirrored, cell):
            self.gene, self.mirrored, self.cell = gene, mirrored, cell

    class Body:
        hinges = (Hinge(4, False, (1, 0, 0)), Hinge(9, False, (0, 1, 0)), Hinge(9, True, (0, -1, 0)))

    vector = np.array([0.1, 0.2, 0.3, 0.5, 0.0, 0.5])  # gene_ids (4, 9)
    params = hinge_params(vector, (4, 9), [h.gene for h in Body.hinges])
    np.testing.assert_array_equal(params, [[0.1, 0.2, 0.3], [0.5, 0.0, 0.5], [0.5, 0.0, 0.5]])
    sine = episode_targets("sine", params, Body, True, 10)
    np.testing.assert_allclose(sine[:, 1], -sine[:, 2], atol=1e-12)  # mirrored copy in anti-phase
    cpg = episode_targets("cpg", params, Body, True, 10)
    np.testing.assert_array_equal(cpg, cpg_targets(params, [h.cell for h in Body.hinges], 10))
    with pytest.raises(ValueError):
        episode_targets("ann", params, Body, True, 10)


# ==================================================================================================
# Body genotype (SPEC §5): development, symmetry, mutations, JSON, tree edit distance
# ==================================================================================================

PENGUIN_JSON = os.path.join(HERE, "data", "penguin.json")
PENGUIN_XML = os.path.join(HERE, "data", "penguin_revolve2.xml")


### helpers


def hinge(gene, rotation=0.0, **children):
    return Node("hinge", rotation, gene, (0.1 * gene, 0.5, 0.9), _ordered(children))


def brick(**children):
    return Node("brick", children=_ordered(children))


def core(alternating=False, **children):
    genes = [n.gene for _, n, _ in genotype._walk(Node("core", children=_ordered(children))) if n.gene is not None]
    return Genotype(Node("core", children=_ordered(children)), alternating, max(genes, default=-1) + 1)


def _ordered(children):
    return tuple(sorted(children.items(), key=lambda item: genotype.SLOT_ORDER.index(item[0])))


def shape(node):
    """Structure without controller parameters."""
    return (node.type, node.rotation, node.gene, tuple((s, shape(c)) for s, c in node.children))


def check_body(g):
    """Every property a developed body must have; returns the body."""
    body = develop(g)
    poses = module_poses(body.tree)
    cells = [cell for _, cell, _ in poses]
    assert len(poses) == body.n_modules <= MAX_MODULES
    assert len(set(cells)) == len(cells)  # one module per cell
    # mirror symmetry in the core frame: types and positions under y -> -y
    by_cell = {cell: (node, frame) for node, cell, frame in poses}
    for node, (x, y, z), frame in poses:
        twin, twin_frame = by_cell[(x, -y, z)]
        assert twin["type"] == node["type"]
        assert np.array_equal(twin_frame[:, 0], MIRROR @ frame[:, 0])
        if node["type"] == "hinge" and y != 0:  # exact reflection: equal targets, mirror motions
            assert np.array_equal(twin_frame, MIRROR @ frame @ MIRROR)
        assert round(node["rotation"] / (math.pi / 2)) * math.pi / 2 == pytest.approx(node["rotation"])
    # hinge list: pre-order of the tree, genes and cells of the tree nodes
    hinge_nodes = [(node, cell) for node, cell, _ in poses if node["type"] == "hinge"]
    assert [h.gene for h in body.hinges] == [node["gene"] for node, _ in hinge_nodes]
    assert [h.cell for h in body.hinges] == [cell for _, cell in hinge_nodes]
    assert all(h.mirrored == (h.cell[1] < 0) for h in body.hinges)
    # every physical hinge maps to exactly one parameter set, none is orphaned
    genes = gene_ids(g)
    n_genotype_hinges = sum(n.type == "hinge" for _, n, _ in genotype._walk(g.body))
    assert len(genes) == len(set(genes)) == n_genotype_hinges
    assert set(params_of(g)) == set(genes)
    assert params_vector(g).shape == (3 * len(genes),)
    assert all(0.0 <= p <= 1.0 for params in params_of(g).values() for p in params)
    copies = Counter((h.gene, h.mirrored) for h in body.hinges)
    assert set(gene for gene, _ in copies) <= set(genes) and max(copies.values(), default=1) == 1
    assert all(g.next_gene > gene for gene in genes)
    return body


### frames: oracle = the MJCF Revolve2 compiled for data/penguin.json

CORE_HALF, BRICK_HALF = 0.0445, 0.03015  # m, SPEC §2
JOINT_OFFSET, HINGE_LENGTH = 0.034525, 0.083675  # m beyond the parent face: joint, attachment face


def test_face_frames_reproduce_revolve2_joints():
    """Joint anchors and axes (with sign) from genotype's face frames and rolls match the model
    Revolve2 compiled for the penguin."""
    with open(PENGUIN_JSON) as f:
        tree = json.load(f)["body"]
    ours = []

    def visit(node, entry, frame):  # entry: centre of the parent face the module sits on
        centre = {"core": entry, "brick": entry + BRICK_HALF * frame[:, 0]}.get(node["type"])
        if node["type"] == "hinge":
            ours.append((entry + JOINT_OFFSET * frame[:, 0], frame[:, 1]))
        for face, child in node.get("children", {}).items():
            f = child_frame(frame, face, child["rotation"])
            if node["type"] == "hinge":
                child_entry = entry + HINGE_LENGTH * frame[:, 0]
            else:
                child_entry = centre + {"core": CORE_HALF, "brick": BRICK_HALF}[node["type"]] * f[:, 0]
            visit(child, child_entry, f)

    visit(tree, np.zeros(3), np.eye(3))
    model = mujoco.MjModel.from_xml_path(PENGUIN_XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    core_body = data.body("mbs1/")
    R, p = core_body.xmat.reshape(3, 3), core_body.xpos
    theirs = [(R.T @ (data.xanchor[j] - p), R.T @ data.xaxis[j])
              for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert len(theirs) == len(ours) == 12
    for anchor, axis in theirs:
        distance, our_axis = min((np.linalg.norm(a - anchor), ax) for a, ax in ours)
        assert distance < 1e-4
        np.testing.assert_allclose(our_axis, axis, atol=1e-6)


def test_module_poses_of_penguin_are_distinct_cells():
    with open(PENGUIN_JSON) as f:
        poses = module_poses(json.load(f)["body"])
    assert len(poses) == 1 + 6 + 12 and len({cell for _, cell, _ in poses}) == len(poses)


### development on hand-built genotypes


def test_mirrored_hinge_rotation_and_faces():
    body = develop(core(sides=hinge(0, math.pi / 2, attachment=brick())))
    children = body.tree["children"]
    assert list(children) == ["left", "right"]
    assert children["left"]["rotation"] == pytest.approx(math.pi / 2)
    assert children["right"]["rotation"] == pytest.approx(3 * math.pi / 2)
    assert [(h.gene, h.mirrored, h.cell) for h in body.hinges] == [(0, False, (0, 1, 0)), (0, True, (0, -1, 0))]
    assert body.tree["children"]["left"]["gene"] == 0


def test_pair_stays_lateral_below_a_rolled_spine_hinge():
    """core front -> hinge(π/2) -> central brick with sides and up: sides at y = ±1, up at z = +1."""
    g = core(front=hinge(0, math.pi / 2, attachment=brick(sides=brick(), up=brick())))
    body = check_body(g)
    cells = {cell: node["type"] for node, cell, _ in module_poses(body.tree)}
    assert cells == {(0, 0, 0): "core", (1, 0, 0): "hinge", (2, 0, 0): "brick",
                     (2, 1, 0): "brick", (2, -1, 0): "brick", (2, 0, 1): "brick"}
    spine_brick = body.tree["children"]["front"]["children"]["attachment"]
    assert spine_brick["rotation"] == pytest.approx(3 * math.pi / 2)  # undoes the hinge's roll


def test_back_spine_pair_first_copy_is_on_the_left():
    body = check_body(core(back=brick(sides=hinge(0))))
    assert [(h.mirrored, h.cell) for h in body.hinges] == [(False, (-1, 1, 0)), (True, (-1, -1, 0))]


def test_collision_skips_the_node_and_its_subtree():
    # core sides: brick at (0, 1, 0) facing +y; its right face points +x: (1, 1, 0); that brick's
    # right face points -y: (1, 0, 0), where both copies would meet, so it is not placed.
    g = core(sides=brick(right=brick(right=brick(front=hinge(0)))))
    body = check_body(g)
    assert body.n_modules == 5 and body.hinges == ()
    # breadth-first: the front brick's pair takes (1, ±1, 0) before the side brick's child
    g = core(front=brick(sides=hinge(0)), sides=brick(right=brick()))
    body = check_body(g)
    assert body.n_modules == 6 and [h.cell for h in body.hinges] == [(1, 1, 0), (1, -1, 0)]


def brick_chain(n):
    """n bricks, each in the front slot of the previous one."""
    chain = brick()
    for _ in range(n - 1):
        chain = brick(front=chain)
    return chain


def test_module_cap():
    assert check_body(core(front=brick_chain(30))).n_modules == MAX_MODULES
    # 3 central modules + 9 mirrored pairs: the 9th pair would make 21, so it is not placed
    assert check_body(core(front=brick_chain(2), sides=brick_chain(9))).n_modules == 19


### random bodies and mutation chains


@pytest.mark.slow
def test_random_bodies():
    rng = np.random.default_rng(3)
    sizes = Counter()
    for _ in range(500):
        g = random_genotype(rng)
        body = check_body(g)
        assert 15 <= body.n_modules <= 20 and body.n_modules == genotype_size(g)
        sizes[body.n_modules] += 1
    assert set(sizes) == set(range(15, 21)) and min(sizes.values()) > 40  # uniform target size


@pytest.mark.slow
def test_mutation_chains():
    """1 000 successive mutations from each of 5 random bodies; every body is valid; gene
    identities are never reused along the lineage."""
    for seed in range(5):
        rng = np.random.default_rng(seed)
        parent = random_genotype(rng)
        seen = set(gene_ids(parent))
        for _ in range(1000):
            child = mutate(parent, rng)
            assert genotype_size(child) <= MAX_MODULES
            check_body(child)
            new = set(gene_ids(child)) - set(gene_ids(parent))
            assert not new & seen and all(gene >= parent.next_gene for gene in new)
            seen |= new
            parent = child


def _lineage(seed, n):
    rng = np.random.default_rng(seed)
    g = random_genotype(rng)
    out = [g]
    for _ in range(n - 1):
        g = mutate(g, rng)
        out.append(g)
    return out


def test_body_mutations_keep_parameters_by_identity():
    rng = np.random.default_rng(11)
    kinds = Counter()
    for parent in _lineage(5, 40):
        for _ in range(25):
            child = genotype._mutate_body(parent, rng)
            if child is None:  # a remove drawn for a bare core: mutate() draws again
                assert genotype_size(parent) == 1
                kinds["remove"] += 1
                continue
            before, after = params_of(parent), params_of(child)
            if child.alternating != parent.alternating:  # phase switch changes nothing else
                kinds["phase"] += 1
                assert child.body == parent.body and child.next_gene == parent.next_gene
            elif genotype_size(child) > genotype_size(parent) or child.next_gene > parent.next_gene:
                kinds["add"] += 1
                assert set(before) <= set(after)
                assert {k: after[k] for k in before} == before
                new = set(after) - set(before)
                assert new == set(range(parent.next_gene, child.next_gene))
            else:
                kinds["remove"] += 1
                assert set(after) <= set(before)
                assert after == {k: before[k] for k in after}
                assert genotype_size(child) < genotype_size(parent)
    n = sum(kinds.values())
    assert abs(kinds["phase"] / n - 0.10) < 0.03 and abs(kinds["add"] / n - 0.45) < 0.05


def test_a_bare_core_always_gets_a_body_mutation():
    bare = core()
    for seed in range(200):
        child = mutate(bare, np.random.default_rng(seed))
        assert genotype_size(child) > 1 or child.alternating != bare.alternating


def test_remove_splices_a_hinge_and_drops_exactly_its_parameters():
    g = core(front=hinge(0, attachment=hinge(1, attachment=brick())), back=hinge(2))
    child = remove_node(g, ("front",))
    assert shape(child.body.child("front")) == shape(hinge(1, attachment=brick()))
    assert params_of(child) == {k: v for k, v in params_of(g).items() if k != 0}


def test_remove_drops_children_that_would_change_slot_type():
    # the pair below a central brick cannot move into the core's single front slot
    g = core(front=brick(sides=hinge(0), up=hinge(1)))
    assert shape(remove_node(g, ("front",)).body) == shape(core(front=hinge(1)).body)
    g = core(front=brick(sides=hinge(0)))
    assert remove_node(g, ("front",)).body == Node("core") and gene_ids(remove_node(g, ("front",))) == ()
    # off the plane any child fits: the first one in slot order takes the place
    g = core(sides=brick(left=hinge(0), up=brick()))
    assert shape(remove_node(g, ("sides",)).body) == shape(core(sides=hinge(0)).body)


def test_random_walk_add_puts_one_fresh_leaf():
    rng = np.random.default_rng(2)
    g = core(front=brick(), sides=hinge(0))
    for _ in range(200):
        child = random_walk_add(g, rng)
        assert tree_edit_distance(g, child) == 1
        assert genotype_size(child) - genotype_size(g) in (1, 2)
        assert child.next_gene - g.next_gene == len(gene_ids(child)) - len(gene_ids(g))


def test_controller_mutation_noise_and_clipping():
    rng = np.random.default_rng(4)
    g = core(front=hinge(0, attachment=hinge(1)), sides=hinge(2))
    before = params_vector(g)
    deltas = []
    for _ in range(300):
        child = mutate(g, rng)
        after = np.array([params_of(child)[k] for k in gene_ids(g) if k in params_of(child)])
        kept = np.array([params_of(g)[k] for k in gene_ids(g) if k in params_of(child)])
        assert np.all((0 <= after) & (after <= 1))
        deltas.append((after - kept)[(after > 0) & (after < 1)])
    deltas = np.concatenate(deltas)
    assert abs(deltas.std() - 0.1) < 0.01 and abs(deltas.mean()) < 0.01
    assert np.array_equal(before, params_vector(g))  # the parent is not changed


def test_same_seed_same_offspring():
    parent = random_genotype(np.random.default_rng(8))
    assert random_genotype(np.random.default_rng(8)) == parent
    a = mutate(parent, np.random.default_rng(9))
    b = mutate(parent, np.random.default_rng(9))
    assert a == b and to_json(a) == to_json(b)
    assert mutate(parent, np.random.default_rng(10)) != a


### JSON


def test_json_round_trip():
    for g in _lineage(1, 50):
        text = to_json(g)
        assert from_json(text) == g and to_json(from_json(text)) == text
        assert json.dumps(develop(from_json(text)).tree) == json.dumps(develop(g).tree)


def test_seeded_regression():
    """A fixed seed gives a fixed genotype, body and offspring (pinned once, sha256 of the JSON)."""
    rng = np.random.default_rng(2025)
    g = random_genotype(rng)
    child = mutate(g, rng)
    assert (genotype_size(g), gene_ids(g), g.alternating) == (17, (0, 1, 2, 3, 4), True)
    assert _sha256(to_json(g)) == "1d6efe9f03a24db760b95e86f66ea49607ae5e4354fd6dcfe3c7db4507283a99"
    assert _sha256(json.dumps(develop(g).tree)) == "abcb48b797da2480d5c0d81a979bc498681ae8541dc798b13437ef26493ec3a3"
    assert _sha256(to_json(child)) == "999c11eb83bf07625d414cd6a885d18ef724ecef727dc3e1d0baa15ebeb598f1"


def _sha256(text):
    return hashlib.sha256(text.encode()).hexdigest()


### tree edit distance


def _as_tree(node):
    return (node.type, tuple(_as_tree(c) for _, c in node.children))


@lru_cache(maxsize=None)
def _forest_distance(f, g):
    """Naive recursive ordered forest edit distance (unit costs): the oracle."""
    if not f and not g:
        return 0
    if not f:
        return 1 + _forest_distance((), g[:-1] + g[-1][1])
    if not g:
        return 1 + _forest_distance(f[:-1] + f[-1][1], ())
    (a, a_children), (b, b_children) = f[-1], g[-1]
    return min(
        1 + _forest_distance(f[:-1] + a_children, g),
        1 + _forest_distance(f, g[:-1] + b_children),
        (a != b) + _forest_distance(a_children, b_children) + _forest_distance(f[:-1], g[:-1]),
    )


def oracle_distance(a, b):
    return _forest_distance((_as_tree(a.body),), (_as_tree(b.body),))


def test_tree_edit_distance_hand_computed():
    chain = core(front=brick(front=brick(front=brick())))
    star = core(front=brick(), back=brick(), sides=brick())
    cases = [
        (core(front=brick(front=hinge(0))), core(front=hinge(0, attachment=brick())), 2),  # 2 relabels
        (core(front=brick(), back=brick()), core(sides=brick()), 1),  # one brick deleted
        (chain, star, 4),  # a chain and a star share only one brick under the core
        (core(front=brick()), core(back=brick()), 0),  # ordered trees: slot names are not labels
        (core(), core(front=brick(up=hinge(0), down=hinge(1))), 3),
        (core(front=hinge(0), sides=brick()), core(front=hinge(0, math.pi / 2), sides=brick()), 0),
    ]
    for a, b, expected in cases:
        assert tree_edit_distance(a, b) == expected == oracle_distance(a, b)


def test_tree_edit_distance_properties():
    lineage = _lineage(6, 30)
    rng = np.random.default_rng(0)
    others = [random_genotype(rng) for _ in range(10)]
    pool = lineage + others
    for g in pool:
        assert tree_edit_distance(g, g) == 0
        flipped = Genotype(g.body, not g.alternating, g.next_gene)
        assert tree_edit_distance(g, flipped) == 0
    for _ in range(100):
        a, b, c = (pool[i] for i in rng.choice(len(pool), 3, replace=False))
        ab, bc, ac = tree_edit_distance(a, b), tree_edit_distance(b, c), tree_edit_distance(a, c)
        assert ab == tree_edit_distance(b, a)
        assert ac <= ab + bc
    # a single leaf removed
    for g in lineage[:5]:
        leaves = [path for path, node, _ in genotype._walk(g.body) if path and not node.children]
        assert leaves and all(tree_edit_distance(g, remove_node(g, leaf)) == 1 for leaf in leaves)


def test_tree_edit_distance_matches_oracle_on_small_trees():
    rng = np.random.default_rng(12)
    for _ in range(150):
        a, b = core(), core()
        for _ in range(rng.integers(0, 7)):
            a = random_walk_add(a, rng)
        for _ in range(rng.integers(0, 7)):
            b = random_walk_add(b, rng)
        assert tree_edit_distance(a, b) == oracle_distance(a, b)


### cross-check with the robot model (simulation.py, through the interface contract)


def test_equal_targets_give_mirror_image_motion():
    """Bodies whose central hinges all pitch are mirror-symmetric in motion too: with equal
    targets on every hinge the core never leaves the mirror plane."""
    from controllers import n_control_calls
    from simulation import compile_robot, run_episode

    rng = np.random.default_rng(3)
    duration_s, checked = 2.0, 0
    while checked < 3:
        body = develop(random_genotype(rng))
        sideways_on_plane = [node for node, cell, frame in module_poses(body.tree)
                             if node["type"] == "hinge" and cell[1] == 0 and frame[1, 1] == 0]
        if sideways_on_plane or not body.hinges:
            continue
        k = np.arange(n_control_calls(duration_s))[:, None]  # (n_calls, 1)
        targets = np.repeat(0.8 * np.sin(0.2 * k), len(body.hinges), axis=1)  # (n_calls, H)
        trajectory = run_episode(compile_robot(body.tree, "flat"), targets, duration_s).trajectory
        assert np.abs(trajectory[:, 1]).max() < 1e-9
        assert np.abs(trajectory[:, [0, 2]] - trajectory[0, [0, 2]]).max() > 1e-3  # it did move
        checked += 1


# ==================================================================================================
# Gaussian process and Bayesian optimiser (SPEC §7): against a naive dense GP
# ==================================================================================================

### A naive dense GP (explicit inverse), independent of gp.py

def naive_matern52(A, B, length_scale=0.2):
    r = cdist(A, B)
    return (1 + np.sqrt(5) * r / length_scale + 5 * r ** 2 / (3 * length_scale ** 2)) \
        * np.exp(-np.sqrt(5) * r / length_scale)


def naive_posterior(X, y, noise, Xs):
    """De-standardised posterior mean and standard deviation, textbook formulas."""
    mean, std = y.mean(), y.std()
    std = std if std > 0 else 1.0
    K_inv = np.linalg.inv(naive_matern52(X, X) + np.diag(noise))
    Ks = naive_matern52(Xs, X)
    mu = Ks @ K_inv @ ((y - mean) / std)
    var = 1.0 - np.einsum("ij,jk,ik->i", Ks, K_inv, Ks)
    return mean + std * mu, std * np.sqrt(np.maximum(var, 0.0))


def naive_ucb(X, y, noise, Xs, kappa=3.0):
    """Standardised UCB (the de-standardised one is a positive affine map of it)."""
    mean, std = y.mean(), y.std()
    std = std if std > 0 else 1.0
    mu, sigma = naive_posterior(X, y, noise, Xs)
    return (mu - mean) / std + kappa * sigma / std


def told(dim, X, y, noise, seed=0, acquisition="exact"):
    bo = gp.BayesianOptimizer(dim, np.random.default_rng(seed), acquisition)
    for x_i, y_i, noise_i in zip(X, y, noise):
        bo.tell(x_i, y_i, noise_i)
    return bo


def random_problem(rng, dim, n):
    """Random inputs, targets with an offset and a scale, own and inherited noise mixed."""
    X = rng.random((n, dim))
    y = 5.0 + 3.0 * np.sin(3 * X).sum(1) + rng.normal(0, 0.5, n)
    noise = rng.choice([gp.OWN_NOISE, gp.INHERITED_NOISE], size=n)
    return X, y, noise


### Posterior

@pytest.mark.parametrize("dim, n", [(1, 1), (2, 8), (3, 20), (6, 30), (30, 60)])
def test_posterior_equals_naive_dense(dim, n):
    rng = np.random.default_rng(dim * 100 + n)
    X, y, noise = random_problem(rng, dim, n)
    Xs = np.concatenate([rng.random((200, dim)), X + rng.normal(0, 0.05, X.shape)])
    mu, sigma = told(dim, X, y, noise).predict(Xs)
    mu_ref, sigma_ref = naive_posterior(X, y, noise, Xs)
    np.testing.assert_allclose(mu, mu_ref, rtol=0, atol=1e-8)
    np.testing.assert_allclose(sigma, sigma_ref, rtol=0, atol=1e-8)


def test_single_point_standardisation_uses_unit_scale():
    bo = told(3, [[0.2, 0.4, 0.6]], [7.5], [gp.OWN_NOISE])
    mu, sigma = bo.predict([[0.2, 0.4, 0.6], [0.9, 0.9, 0.9]])
    assert mu[0] == pytest.approx(7.5, abs=1e-8)           # interpolated, prior mean 7.5 - 0
    assert sigma[1] == pytest.approx(np.sqrt(1 - naive_matern52([[0.2, 0.4, 0.6]], [[0.9] * 3])[0, 0] ** 2
                                             / (1 + gp.OWN_NOISE)), abs=1e-8)


def test_empty_optimizer_predicts_prior_and_asks_uniform():
    bo = gp.BayesianOptimizer(4, np.random.default_rng(3))
    mu, sigma = bo.predict(np.zeros((2, 4)))
    assert np.all(mu == 0) and np.all(sigma == 1)
    np.testing.assert_array_equal(bo.ask(), np.random.default_rng(3).random(4))


def test_noisy_points_move_the_posterior_less():
    rng = np.random.default_rng(1)
    X, y, _ = random_problem(rng, 4, 15)
    noise = np.full(15, gp.OWN_NOISE)
    x_new, y_new = rng.random(4), y.max() + 5.0
    before = told(4, X, y, noise).predict([x_new])[0][0]
    moved = {}
    for label, noise_new in (("own", gp.OWN_NOISE), ("inherited", gp.INHERITED_NOISE)):
        bo = told(4, np.vstack([X, x_new]), np.append(y, y_new), np.append(noise, noise_new))
        mu, sigma = bo.predict([x_new])
        moved[label] = (abs(mu[0] - before), sigma[0])
    assert moved["inherited"][0] < 0.8 * moved["own"][0]     # mean pulled less towards y_new
    assert moved["inherited"][1] > 10 * moved["own"][1]      # and less certain there
    assert moved["own"][0] == pytest.approx(abs(y_new - before), rel=1e-6)


def test_exact_points_are_interpolated():
    rng = np.random.default_rng(2)
    X, y, _ = random_problem(rng, 5, 25)
    mu, sigma = told(5, X, y, np.full(25, gp.OWN_NOISE)).predict(X)
    np.testing.assert_allclose(mu, y, rtol=0, atol=1e-6 * np.ptp(y))
    assert np.all(sigma < 1e-4 * np.std(y))


### Duplicates and near-duplicates (K + diag(1e-10) nearly singular)

def check_usable(bo, dim):
    x = bo.ask()
    assert x.shape == (dim,) and np.all((0 <= x) & (x <= 1))
    mu, sigma = bo.predict(np.random.default_rng(0).random((50, dim)))
    assert np.all(np.isfinite(mu)) and np.all(np.isfinite(sigma))


def test_exact_duplicates_of_own_points():
    rng = np.random.default_rng(4)
    X, y, _ = random_problem(rng, 6, 10)
    X_dup, y_dup = np.vstack([X, X[:3], X[:3]]), np.append(y, np.tile(y[:3], 2))
    bo = told(6, X_dup, y_dup, np.full(len(y_dup), gp.OWN_NOISE))
    check_usable(bo, 6)
    mu, sigma = bo.predict(X)
    np.testing.assert_allclose(mu, y, rtol=0, atol=1e-6 * np.ptp(y))
    # the same point evaluated twice with different values: the mean passes through their average
    bo = told(6, np.vstack([X, X[0]]), np.append(y, y[0] + 1.0), np.full(11, gp.OWN_NOISE))
    check_usable(bo, 6)
    assert bo.predict(X[:1])[0][0] == pytest.approx(y[0] + 0.5, abs=1e-5)


def test_near_duplicates_and_noise_zero_use_jitter():
    rng = np.random.default_rng(5)
    X, y, _ = random_problem(rng, 3, 8)
    X_near = np.vstack([X, X[0] + 1e-9, X[0] - 1e-9])
    y_near = np.append(y, [y[0], y[0]])
    bo = told(3, X_near, y_near, np.full(10, gp.OWN_NOISE))
    check_usable(bo, 3)
    assert bo.predict(X[:1])[0][0] == pytest.approx(y[0], abs=1e-5 * np.ptp(y))
    bo = told(3, np.vstack([X, X[:2]]), np.append(y, y[:2]), np.zeros(10))   # singular K
    check_usable(bo, 3)
    assert bo.posterior().jitter > 0
    np.testing.assert_allclose(bo.predict(X)[0], y, rtol=0, atol=1e-4 * np.ptp(y))


def test_own_point_coinciding_with_an_inherited_one():
    rng = np.random.default_rng(6)
    X, y, _ = random_problem(rng, 9, 30)
    inherited_noise = np.full(30, gp.INHERITED_NOISE)
    y_own = y[:5] + rng.normal(0, 2.0, 5)                     # the offspring re-evaluated 5 of them
    X_all, y_all = np.vstack([X, X[:5]]), np.append(y, y_own)
    bo = told(9, X_all, y_all, np.append(inherited_noise, np.full(5, gp.OWN_NOISE)))
    check_usable(bo, 9)
    np.testing.assert_allclose(bo.predict(X[:5])[0], y_own, rtol=0, atol=1e-6 * np.ptp(y_all))


### Acquisition

def test_ucb_gradient_matches_finite_differences():
    rng = np.random.default_rng(7)
    for dim, n in ((1, 3), (4, 12), (30, 60)):
        X, y, noise = random_problem(rng, dim, n)
        post = told(dim, X, y, noise).posterior()
        Xs = np.clip(X[:4] + rng.normal(0, 0.1, (min(4, n), dim)), 0, 1)
        _, gradient = gp.ucb_with_gradient(post, Xs)
        h = 1e-6
        for j in range(dim):
            step = np.zeros(dim)
            step[j] = h
            numeric = (gp.ucb_with_gradient(post, Xs + step)[0]
                       - gp.ucb_with_gradient(post, Xs - step)[0]) / (2 * h)
            np.testing.assert_allclose(gradient[:, j], numeric, rtol=1e-5, atol=1e-6)


@pytest.mark.slow
def test_maximiser_beats_best_of_10000_random_points():
    # The posterior is checked against the naive GP above; here the maximiser is checked on the
    # UCB it maximises (the naive explicit inverse loses ~1e-6 on ill-conditioned draws).
    rng = np.random.default_rng(8)
    for trial in range(50):
        dim = int(rng.choice([1, 2, 3, 6, 12, 30]))
        X, y, noise = random_problem(rng, dim, int(rng.integers(1, 61)))
        bo = told(dim, X, y, noise, seed=trial)
        x = bo.ask()
        best_random = gp.ucb(bo.posterior(), rng.random((10_000, dim))).max()
        assert gp.ucb(bo.posterior(), x[None, :])[0] >= best_random - 1e-9, (trial, dim, len(y))


### Optimisation on standard test functions rescaled to [0, 1]^D

branin, hartmann6 = bench.branin, bench.hartmann6  # negated, on [0, 1]^D


def bo_best(objective, dim, seed, budget=30):
    bo = gp.BayesianOptimizer(dim, np.random.default_rng(seed))
    best = -np.inf
    for _ in range(budget):
        x = bo.ask()
        y = objective(x)
        bo.tell(x, y)
        best = max(best, y)
    return best


@pytest.mark.slow
@pytest.mark.parametrize("objective, dim", [(branin, 2), (hartmann6, 6)])
def test_bo_beats_random_search(objective, dim):
    seeds = range(20)
    bo = [bo_best(objective, dim, seed) for seed in seeds]
    random = [max(objective(x) for x in np.random.default_rng(1000 + seed).random((30, dim)))
              for seed in seeds]
    assert np.median(bo) > np.median(random)


def test_same_seed_same_asks():
    def asks(seed):
        rng = np.random.default_rng(99)
        bo = gp.BayesianOptimizer(6, np.random.default_rng(seed))
        for _ in range(10):
            x = rng.random(6)
            bo.tell(x, hartmann6(x), gp.INHERITED_NOISE)
        xs = []
        for _ in range(8):
            xs.append(bo.ask())
            bo.tell(xs[-1], hartmann6(xs[-1]))
        return np.array(xs)
    np.testing.assert_array_equal(asks(1), asks(1))
    assert not np.array_equal(asks(1), asks(2))


# ==================================================================================================
# The experiment (SPEC §8-10): invariants, workers, resume, Dask, bad input
# ==================================================================================================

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
    (["--duration", "1.1"], "duration"),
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


# ==================================================================================================
# Analysis and studies (SPEC §11): statistics, CSVs, resume
# ==================================================================================================

ANALYSIS_TINY = ["--population", "4", "--offspring", "2", "--generations", "2", "--budget", "4", "--reevaluated", "2",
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
    assert reproduce.main([*ANALYSIS_TINY, "--out", str(runs)]) == 0
    assert studies.main([*LEARNING_DELTA, "--from", str(runs), "--workers", "1"]) == 0
    assert studies.main([*LONGER_BUDGET, "--from", str(runs), "--workers", "1"]) == 0
    out = root / "tables"
    assert analysis.main([str(runs), "--out", str(out)]) == 0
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
def test_plots_are_non_empty_pngs(experiment, tmp_path):
    pytest.importorskip("matplotlib", reason="the optional extra 'matplotlib' is not installed")
    runs, _ = experiment
    out = tmp_path / "figures"
    assert analysis.main([str(runs), "--out", str(out), "--plots"]) == 0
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


# ==================================================================================================
# Rendering stored robots
# ==================================================================================================

RENDER_SIZE = ["--width", "160", "--height", "120"]


@pytest.fixture(scope="module")
def render_run(tmp_path_factory):
    """A real run small enough for a test: 4 + 2 robots, 4 evaluations of 1 s each."""
    out = tmp_path_factory.mktemp("run")
    assert reproduce.main(["--population", "4", "--offspring", "2", "--generations", "1", "--budget", "4",
                           "--duration", "1.0", "--method", "inherit", "--quiet", "--workers", "1",
                           "--out", str(out)]) == 0
    (path,) = out.glob("*.sqlite")
    return str(path)


@pytest.fixture(scope="module")
def gl_backend():
    """The OpenGL backend render.py picks; skips (saying why) only where none can start."""
    try:
        backend = render.choose_gl_backend()
        with mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 8, 8):
            pass
    except Exception as error:  # noqa: BLE001 (any failure to make a context means no GL here)
        pytest.skip(f"no OpenGL backend can start (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {error}. "
                    f"{render.NO_GL}")
    return backend


def show_args(*argv):
    return render.parser().parse_args(["--show", *map(str, argv)])


def stored_fitness_rows(path):
    store = ResultsStore.open(path)
    rows = store.db.execute("SELECT id, fitness FROM individuals ORDER BY id").fetchall()
    individuals = {i: load_individual(store, i) for i, _ in rows}
    store.close()
    return rows, individuals


### Replay = the stored evaluation

@pytest.mark.slow
def test_replay_gives_every_stored_fitness_exactly(render_run):
    rows, individuals = stored_fitness_rows(render_run)
    assert len(rows) == 6 and any(f != 0 for _, f in rows)
    for individual, stored in rows:
        subject = render.stored_subject(render_run, individual, None)
        assert render.evaluate(subject).fitness == stored == subject.stored_fitness, individual
        samples = individuals[individual].samples
        assert samples[render.best_own_sample(samples)].kind != "inherited"
    best = render.stored_subject(render_run, None, None)
    assert best.stored_fitness == max(f for _, f in rows)


@pytest.mark.slow
def test_genotype_json_with_its_own_controller_is_the_first_evaluation(render_run, tmp_path):
    """Initial robots spend evaluation 1 on their genotype's own controller: --show GENOTYPE.json gives it."""
    _, individuals = stored_fitness_rows(render_run)
    for individual in (i for i in individuals.values() if i.generation == 0):
        path = tmp_path / f"genotype{individual.id}.json"
        path.write_text(to_json(individual.genotype))
        subject = render.load_subject(show_args(path, "--duration", 1.0))
        assert render.evaluate(subject).fitness == individual.samples[0].fitness


@pytest.mark.parametrize("controller, fps", [("sine", 20), ("cpg", 5), ("cpg", 2)])
def test_filmed_poses_are_the_episode_at_its_frame_times(controller, fps):
    subject = render.load_subject(show_args(DATA / "penguin.json", "--controller", controller, "--duration", 2.0))
    every = render.periods_per_frame(fps)
    episode, poses = render.record(subject, every)
    assert len(poses) == 2.0 * fps + 1
    robot = compile_robot(subject.tree, subject.config.terrain, subject.config.physics)
    at_samples = np.array([q[robot.root_qpos] for i, q in enumerate(poses) if (i * every) % 4 == 0])
    step = np.lcm(every, 4) // 4  # trajectory rows (5 Hz) between sample-aligned poses
    np.testing.assert_array_equal(at_samples, episode.trajectory[::step])


def test_body_tree_params_random_is_seeded_and_zero_is_still():
    first, again, other = (render.load_subject(show_args(DATA / "penguin.json", "--duration", 1.0, "--seed", s))
                           for s in (3, 3, 4))
    assert np.array_equal(first.targets, again.targets) and not np.array_equal(first.targets, other.targets)
    zero = render.load_subject(show_args(DATA / "penguin.json", "--duration", 1.0, "--params", "zero"))
    assert zero.targets.shape == (19, 12) and np.ptp(zero.targets, axis=0).max() == 0  # constant targets


### Pictures and files

def test_frame_shows_the_robot_in_the_middle(gl_backend):
    subject = render.load_subject(show_args(DATA / "penguin.json", "--duration", 1.0))
    spawn = compile_robot(subject.tree, subject.config.terrain, subject.config.physics).model.qpos0
    empty_option = mujoco.MjvOption()
    empty_option.geomgroup[render.ROBOT_GEOM_GROUP] = 0
    (with_robot,) = render.film(subject, iter([spawn]), 160, 120)
    (empty,) = render.film(subject, iter([spawn]), 160, 120, empty_option)
    assert with_robot.shape == (120, 160, 3) and with_robot.dtype == np.uint8
    differ = np.abs(with_robot.astype(int) - empty.astype(int)).sum(axis=2) > 30  # (120, 160)
    assert differ.mean() > 0.03, f"only {differ.mean():.1%} of the pixels show the robot"
    rows, cols = np.nonzero(differ)
    assert 30 < rows.mean() < 90 and 40 < cols.mean() < 120, "the camera does not follow the robot"


@pytest.mark.slow
def test_show_stored_robot_writes_png_and_video(render_run, gl_backend, tmp_path, capsys):
    assert render.main(["--show", render_run, "--best", "--out", str(tmp_path), *RENDER_SIZE]) == 0
    captured = capsys.readouterr()
    out = captured.out
    assert "differs" not in captured.err and "(identical)" in out and f"MUJOCO_GL={gl_backend}" in out
    (png,) = tmp_path.glob("*.png")
    assert png.read_bytes().startswith(b"\x89PNG") and png.stat().st_size > 1000
    videos = [p for p in tmp_path.iterdir() if p.suffix in (".mp4", ".gif") or p.is_dir()]
    assert len(videos) == 1 and (videos[0].is_dir() or videos[0].stat().st_size > 1000)
    imageio = pytest.importorskip("imageio.v2")
    assert imageio.imread(png).shape == (120, 160, 3)
    if videos[0].suffix == ".mp4":
        assert imageio.get_reader(videos[0]).count_frames() == 21  # 1 s at 20 fps, t = 0 included


def test_png_writer_round_trips_through_an_independent_decoder(tmp_path):
    imageio = pytest.importorskip("imageio.v2")
    image = np.random.default_rng(0).integers(0, 256, size=(7, 5, 3), dtype=np.uint8)
    render.write_png(str(tmp_path / "a.png"), image)
    assert np.array_equal(imageio.imread(tmp_path / "a.png"), image)


@pytest.mark.parametrize("missing, written", [("imageio_ffmpeg", ".gif"), ("imageio", "-frames")])
def test_video_falls_back_visibly_without_an_encoder(missing, written, tmp_path, monkeypatch):
    if missing == "imageio_ffmpeg":
        pytest.importorskip("imageio")
    monkeypatch.setitem(sys.modules, missing, None)  # import raises ImportError
    if missing == "imageio":
        monkeypatch.setitem(sys.modules, "imageio.v2", None)
    messages = []
    path, video = render.open_video(str(tmp_path / "v"), 10, messages.append)
    for shade in (0, 128, 255):
        video.append_data(np.full((16, 16, 3), shade, dtype=np.uint8))
    video.close()
    assert path == str(tmp_path / "v") + written and len(messages) == 1 and "pip install" in messages[0]
    assert len(os.listdir(path)) == 3 if written == "-frames" else os.path.getsize(path) > 0


### Bad input: one line, exit 2

def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    empty_run = str(tmp_path / "empty.sqlite")  # a results file of ours with no individual yet
    ResultsStore.create(empty_run, {"config": config_json(Config())}).close()
    foreign_json = tmp_path / "foreign.json"
    foreign_json.write_text('{"a": 1}')
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    bad_tree = tmp_path / "tree.json"
    bad_tree.write_text('{"type": "core", "children": {"front": {"type": "wheel"}}}')
    cases = [[tmp_path / "missing.sqlite"], [empty_run, "--individual", 999], [empty_run], [foreign_json], [text],
             [bad_tree], [DATA / "penguin_revolve2.xml"], [empty_run, "--terrain", "hills"],
             [DATA / "penguin.json", "--individual", 1], [DATA / "penguin.json", "--fps", 7],
             [DATA / "penguin.json", "--params", "own"], [DATA / "penguin.json", "--terrain", "moon"],
             [DATA / "penguin.json", "--duration", 0.3], [DATA / "penguin.json", "--duration", 0]]
    for case in cases:
        assert render.main(["--show", *map(str, case), "--out", str(tmp_path / "out")]) == 2, case
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("reproduce.py --show: error: "), (case, err)
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_without_mujoco_gl_and_display_a_backend_is_picked_or_named(tmp_path):
    """What a researcher on a headless machine gets with no setup: a working backend, else what to install."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY",
                                                             "WAYLAND_DISPLAY")}
    shown = subprocess.run([sys.executable, "reproduce.py", "--show", str(DATA / "penguin.json"), "--duration", "0.2",
                            "--out", str(tmp_path), *RENDER_SIZE], cwd=DATA.parent, env=env,
                           capture_output=True, text=True, timeout=300)
    if shown.returncode == 2:
        assert shown.stderr.strip() == f"reproduce.py --show: error: {render.NO_GL}"
        pytest.skip(f"no OpenGL backend can start here: {render.NO_GL}")
    assert shown.returncode == 0, shown.stderr
    assert any(f"MUJOCO_GL={b})" in shown.stdout for b in render.GL_BACKENDS) and list(tmp_path.glob("*.png"))


# ==================================================================================================
# Fast physics mode and fidelity study
# ==================================================================================================

def test_candidate_divides_the_control_period_and_stays_out_of_the_experiment():
    assert bench.CANDIDATE.steps_per_call * bench.CANDIDATE.timestep == pytest.approx(0.05)
    assert "fast" not in PHYSICS  # it misses the bar (README): --physics fast is refused
    with pytest.raises(ValueError, match="--physics"):
        Config(physics="fast")


def _rows(terrain, paper, fast, wall=(2.0, 0.5)):
    rows = []
    for i, (p, f) in enumerate(zip(paper, fast)):
        for physics, value, seconds in (("paper", p, wall[0]), ("fast", f, wall[1])):
            rows.append({"terrain": terrain, "body": i // 2, "controller_index": i % 2,
                         "controller": ("sine", "cpg")[i % 2], "physics": physics,
                         "fitness": value, "failed": value is None, "zeroed": value == 0.0,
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
    episodes, learning = bench.bench_physics(bodies=2, controllers=2, terrains=("flat", "steps"),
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
    genotype = random_genotype(bench.study_stream(0, BODY, row["body"]))
    x = bench.study_stream(0, CONTROLLER, row["body"], 1).random(3 * len(gene_ids(genotype)))
    evaluate = body_evaluator(genotype, Config(controller="cpg", terrain="steps", duration=1.0))
    assert row["fitness"] == evaluate(x).fitness
    fast = next(r for r in rows if r["physics"] == "fast" and all(r[k] == row[k] for k in ("terrain", "body",
                                                                                           "controller_index")))
    assert fast["fitness"] != row["fitness"]  # the workers simulated the candidate …
    assert "fast" not in PHYSICS  # … which never reaches this process's experiment
    (learned,) = read_rows(bench.learning_path(out))
    assert learned["budget"] == 3 and learned["controller"] == "sine"
    assert bench.main_physics(["--from", out]) == 0
    assert "learning, 1 bodies" in capsys.readouterr().out


# ==================================================================================================
# Acquisition settings (SPEC §7 --acquisition): bayes_opt 2.0.3 as the authors ran it, and exact
# ==================================================================================================

def bayes_opt_acq(post):
    """bayes_opt's acq(x) = −UCB in fitness units, on gp.py's posterior (tested above)."""
    return lambda x: gp.negative_ucb_fitness_units(post, np.reshape(x, (-1, post.X.shape[1])))


def plain_bayes_opt(post, rng, keep_largest, n_random=10_000, n_l_bfgs_b=10):
    """bayes_opt 2.0.3 (keep_largest) / 2.0.4 acquisition._acq_min, step by step as the library
    does it: scipy's own finite differences, one run per start."""
    dim, acq = post.X.shape[1], bayes_opt_acq(post)
    bounds = np.array([[0.0, 1.0]] * dim)
    x_tries = rng.random((n_random, dim))
    ys = acq(x_tries)
    x_min_r, min_acq_r = x_tries[ys.argmin()], ys.min()
    min_acq, x_min = None, None
    for x_try in rng.random((n_l_bfgs_b, dim)):
        res = minimize(acq, x_try, bounds=bounds, method="L-BFGS-B")
        if not res.success:
            continue
        if min_acq is None or (res.fun >= min_acq if keep_largest else res.fun <= min_acq):
            x_min, min_acq = res.x, res.fun
    if min_acq is None:
        min_acq, x_min = np.inf, np.full(dim, np.nan)
    return x_min_r if min_acq_r < min_acq else np.clip(x_min, 0.0, 1.0)


def two_peak_posterior():
    """D = 1, 21 exact samples of two bumps: UCB has its maxima at x = 0.275 (higher) and 0.725."""
    X = np.linspace(0.0, 1.0, 21)[:, None]
    y = np.exp(-((X[:, 0] - 0.275) / 0.15) ** 2) + 0.6 * np.exp(-((X[:, 0] - 0.725) / 0.15) ** 2)
    return told(1, X, y, np.full(21, gp.OWN_NOISE)).posterior()


def test_authors_keeps_the_worst_local_optimum():
    post = two_peak_posterior()
    high, low = (gp.bayes_opt_local_search(post, np.array([[x0]]), keep="worst") for x0 in (0.2, 0.8))
    assert abs(high[0][0] - 0.275) < 0.005 and abs(low[0][0] - 0.725) < 0.005 and low[1] > high[1] + 0.3
    both = np.array([[0.2], [0.8]])
    for keep, expected in (("worst", low), ("best", high)):                # 2.0.3: largest −UCB; 2.0.4
        x, value = gp.bayes_opt_local_search(post, both, keep=keep)
        assert np.array_equal(x, expected[0]) and value == expected[1]
    # The whole procedure, with one random point (worse than both optima) and 10 random starts
    # (reaching both): the authors' setting returns the lower maximum, 2.0.4's the higher one.
    seed = 3
    draws = np.random.default_rng(seed)
    x_random, starts = draws.random((1, 1)), draws.random((10, 1))      # the library's draw order
    assert bayes_opt_acq(post)(x_random)[0] > low[1]
    ends = [gp.bayes_opt_local_search(post, x0[None, :], keep="worst")[0][0] for x0 in starts]
    assert min(abs(np.array(ends) - 0.275)) < 0.005 and min(abs(np.array(ends) - 0.725)) < 0.005
    authors = gp.bayes_opt_maximise_ucb(post, np.random.default_rng(seed), keep="worst", n_random=1)
    fixed = gp.bayes_opt_maximise_ucb(post, np.random.default_rng(seed), keep="best", n_random=1)
    assert abs(authors[0] - 0.725) < 0.005 and abs(fixed[0] - 0.275) < 0.005


def test_vectorised_finite_differences_equal_scipys():
    # L-BFGS-B given no jac (scipy's forward differences, one point at a time) and given
    # forward_difference_objective: the same runs, bit for bit, also from starts on and next to
    # the upper bound (where scipy steps backwards).
    rng = np.random.default_rng(30)
    for dim, n in ((1, 3), (4, 12), (30, 60)):
        post = told(dim, *random_problem(rng, dim, n)).posterior()
        acq, objective = bayes_opt_acq(post), gp.forward_difference_objective(post)
        bounds = np.array([[0.0, 1.0]] * dim)
        starts = rng.random((4, dim))
        starts[0, : dim // 2 + 1] = rng.choice([0.0, 1.0, 1.0 - 5e-9], size=dim // 2 + 1)
        for x0 in starts:
            theirs = minimize(acq, x0, bounds=bounds, method="L-BFGS-B")
            ours = minimize(objective, x0, jac=True, bounds=bounds, method="L-BFGS-B")
            assert (ours.success, ours.nit, ours.fun) == (theirs.success, theirs.nit, theirs.fun)
            np.testing.assert_array_equal(ours.jac, theirs.jac)
            np.testing.assert_array_equal(ours.x, theirs.x)
            assert ours.nfev * (dim + 1) == theirs.nfev     # why maxfun is divided by D + 1


@pytest.mark.parametrize("dim, n", [(1, 3), (2, 8), (5, 20), (10, 40), (30, 60)])
def test_authors_and_204_equal_the_library_steps(dim, n):
    rng = np.random.default_rng(40 + dim)
    post = told(dim, *random_problem(rng, dim, n)).posterior()
    for seed in range(2):
        for keep_largest, maximise in ((True, gp.authors_maximise_ucb), (False, gp.bayes_opt_204_maximise_ucb)):
            expected = plain_bayes_opt(post, np.random.default_rng(seed), keep_largest)
            np.testing.assert_allclose(maximise(post, np.random.default_rng(seed)), expected, rtol=0, atol=1e-12)


def test_acquisition_setting_selects_the_maximiser():
    assert gp.ACQUISITIONS == ("authors", "exact")
    X, y, noise = random_problem(np.random.default_rng(50), 4, 15)
    asked = {}
    for name, maximise in (("authors", gp.authors_maximise_ucb), ("exact", gp.exact_maximise_ucb)):
        bo = told(4, X, y, noise, seed=5, acquisition=name)
        asked[name] = bo.ask()
        np.testing.assert_array_equal(asked[name], maximise(bo.posterior(), np.random.default_rng(5)))
    assert not np.array_equal(asked["authors"], asked["exact"])
    assert gp.BayesianOptimizer(4, np.random.default_rng(0)).acquisition == "exact"
    with pytest.raises(ValueError, match="authors, exact"):
        gp.BayesianOptimizer(4, np.random.default_rng(0), acquisition="sklearn")


@pytest.mark.slow
def test_exact_reaches_bayes_opt_204s_ucb():
    # SPEC §7 `exact`: at least bayes_opt 2.0.4's UCB (10 000 random points + 10 L-BFGS-B runs
    # keeping the best) in ≥ 99 % of asks, on random posteriors over D × n, own and inherited noise.
    shortfalls = np.concatenate(list(bench.ucb_shortfalls(per_cell=10, seed=1).values()))
    assert len(shortfalls) == 120
    assert np.mean(shortfalls > bench.SHORTFALL_TOLERANCE) <= 0.01, np.sort(shortfalls)[-5:]
