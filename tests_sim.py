"""Tests of the robot model, terrains, episodes and controllers (issue 2; merged into test_all.py).

Oracle: data/penguin.json and data/penguin_revolve2.xml, the model Revolve2 compiled for one body.
"""

import json
import math
import pathlib

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from controllers import (CONTROL_PERIOD, JOINT_LIMIT, cpg_states, cpg_targets, cpg_weights,
                         episode_targets, hinge_params, n_control_calls, neighbours, sine_targets)
from simulation import PHYSICS, compile_robot, fitness, lowest_point, run_episode
from terrains import TERRAINS, ridge_peaks, rugged_heights, terrain_mjcf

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
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warnings to ./MUJOCO_LOG.TXT
    robot = compile_robot(PENGUIN["body"], "flat")
    robot.model.actuator_gainprm[robot.position_actuators, 0] = 1e12  # absurd position gains
    robot.model.actuator_biasprm[robot.position_actuators, 1] = -1e12
    duration = 2.0
    targets = penguin_fixture_targets(robot.n_hinges, n_control_calls(duration))
    episode = run_episode(robot, targets, duration)
    assert episode.failed and episode.fitness == 0.0
    nan = run_episode(compile_robot(PENGUIN["body"], "flat"), np.full_like(targets, np.nan), duration)
    assert nan.failed and nan.fitness == 0.0
    assert (tmp_path / "MUJOCO_LOG.TXT").exists()  # MuJoCo did see the instability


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
