"""Modular robots in MuJoCo: from a body tree to a compiled model (SPEC §1–2), and one episode
of a (control calls × hinges) target array to a fitness (SPEC §3).

The scene is the one the authors' fork built: Revolve2's model (its inertia formula, revolve2_inertia,
and the six significant digits its robot description went through, revolve2_number), its bodies and
geoms in Revolve2's order (breadth-first, _RobotBuilder), the robot and the terrain under Revolve2's
180° yaw, its spawn box (spawned) and the authors' height fields written into the compiled model
(scene_model); the episode calls the controller and samples the core at the steps Revolve2's loop
chooses (episode_schedule), and scores its displacement along world +y (judge). Under MuJoCo 2.3.7 the
fork's episodes come out bit for bit. Start at compile_robot, then run_episode. A body tree is a dict
in the module vocabulary of data/penguin.json: {"type": "core" | "brick" | "hinge", "rotation":
radians, "children": {face: node}}; other keys are ignored. Hinges are numbered in depth-first
pre-order of the tree (children in dict order: Revolve2's find_modules_of_type), the order of the
columns of the target array and of the names below; MuJoCo's joints and actuators are in its body
order. MuJoCo names: body/geom "core", geoms "brick<b>" (numbered as built), "hinge<i>_frame",
"hinge<i>_servo1", "hinge<i>_servo2"; body and joint "hinge<i>"; actuators "hinge<i>_position"
and "hinge<i>_velocity"; free joint "root".

    robot = compile_robot(tree, "flat")            # once per body
    episode = run_episode(robot, targets)          # reset, simulate 30 s, score
    episode.fitness, episode.reason, episode.trajectory
"""

import xml.etree.ElementTree as ET
from collections import deque
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import mujoco
import numpy as np

from controllers import (JOINT_LIMIT, PAPER_DURATION, PAPER_TIMESTEP, PHYSICS, SAMPLE_PERIOD, control_steps, due_steps,
                         step_times, valid_duration)
from genotype import FACE_FRAMES, FACES, child_frame
from terrains import SCENE_QUAT, Terrain, terrain, terrain_mjcf
from vocabulary import FELL, OK, OUTLIER, UNSTABLE

### Constants of SPEC §2–3

CORE_SIZE = 0.089  # m; cube edge
BRICK_SIZE = 0.0603  # m; cube edge
BRICK_MASS = 0.030  # kg
HINGE_FRAME_SIZE = (0.018, 0.053, 0.0165891)  # m
HINGE_FRAME_MASS = 0.011  # kg
HINGE_FRAME_OFFSET = 0.009  # m; frame box centre beyond the parent face
HINGE_JOINT_OFFSET = 0.034525  # m; joint beyond the parent face
SERVO1_SIZE, SERVO1_OFFSET, SERVO1_MASS = (0.0583, 0.0512, 0.020), 0.018, 0.058  # m, m (from joint), kg
SERVO2_SIZE, SERVO2_OFFSET, SERVO2_MASS = (0.002, 0.053, 0.053), 0.04815, 0.020  # m, m (from joint), kg
HINGE_ATTACHMENT_OFFSET = 0.04915  # m; child face beyond the joint
HINGE_KP = 5.0  # N·m/rad; position actuator
HINGE_KV = 0.05  # N·m·s/rad; velocity actuator with target 0 (a damper)
HINGE_ARMATURE = 0.02  # kg·m²
HINGE_AXIS = "0 1 0"  # the joint's axis in the hinge frame: its local y
# Elsewhere: the 1 ms RK4 step and the episode's clock in controllers.PHYSICS, the 0.1 m spawn
# height in terrains.SPAWN_HEIGHT, the ±π/3 target clip in controllers.JOINT_LIMIT.
# The root body's geoms carry no mass: MuJoCo's default density of 1000 kg/m³ gives it (SPEC §2).

FELL_OFF_Z = -1.0  # m; a core ending below this fell off the terrain: fitness 0
OUTLIER_IQR_FACTOR = 2.5  # steps outside [Q1 − 2.5·IQR, Q3 + 2.5·IQR] are outliers
MAX_OUTLIERS = 1  # more outlier steps than this: fitness 0
INSTABILITY_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL,
                        mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADCTRL,
                        mujoco.mjtWarning.mjWARN_CONTACTFULL, mujoco.mjtWarning.mjWARN_CNSTRFULL)


# MuJoCo's own warning printer writes to stdout and appends to MUJOCO_LOG.TXT in the working directory;
# an unstable episode is instead read off data.warning by run_episode and stored as failed (SPEC §3).
mujoco.set_mju_user_warning(lambda message: None)


### Frames of the modules (SPEC §1–2)
# A module's frame has +x pointing away from its parent; its origin is on the parent's face.
# The child frame at a face is the face's frame (genotype.FACE_FRAMES: translation along the face's
# outward axis, then that rotation) rolled about its own +x by the child's rotation: the same
# genotype.child_frame that development places modules on the grid with. genotype.py owns the body
# plan (module types, their faces and face frames); this module adds sizes, masses and MuJoCo.


def _face_frame(R: np.ndarray, centre: np.ndarray, face: str, distance: float,
                child_rotation: float) -> tuple[np.ndarray, np.ndarray]:
    """(R, p) of a child's frame at `face`, `distance` from the parent's centre (R, centre); ValueError for a
    rotation that is not a multiple of π/2 (genotype.quarter_turns)."""
    return child_frame(R, face, child_rotation), centre + (R @ FACE_FRAMES[face])[:, 0] * distance


### Revolve2's numbers (SPEC §2)
# Revolve2 writes a URDF (simulation/scene/conversion/_multi_body_system_to_urdf.py: positions and
# angles with repr, mass and inertia with "{:e}", i.e. 7 significant digits), compiles it with
# MuJoCo, saves that model with mj_saveLastXML (6 significant digits in MuJoCo 2.x: xml_util.cc
# WriteAttr, precision 6, near-integers as integers) and attaches the saved MJCF to its scene
# (simulators/mujoco_simulator/_scene_to_model.py). So every number of the robot the authors simulated
# (geom and body positions, quaternions, half sizes, joint ranges, inertials) has 6 significant
# digits, and the inertia is MuJoCo's eigen-decomposition of the 7-digit URDF tensor.

URDF_DIGITS = 7  # significant digits of "{:e}": Revolve2's URDF mass and inertia
SAVED_DIGITS = 6  # significant digits of mj_saveLastXML (MuJoCo 2.3.7 XML writer)
SAVED_INTEGER_TOLERANCE = 1e-12  # the writer prints numbers this close to an integer as that integer


def revolve2_number(value: float) -> float:
    """`value` as Revolve2's saved robot MJCF carries it (mj_saveLastXML's 6 significant digits)."""
    nearest = round(value)
    if abs(value - nearest) < SAVED_INTEGER_TOLERANCE:
        return float(nearest)
    return float(f"{value:.{SAVED_DIGITS}g}")


def _urdf_number(value: float) -> float:
    """`value` as Revolve2's URDF writes a mass or an inertia ("{:e}")."""
    return float(f"{value:.{URDF_DIGITS - 1}e}")


def _saved(values) -> str:
    """An MJCF attribute's numbers as Revolve2's saved robot description has them (revolve2_number)."""
    return " ".join(repr(revolve2_number(v)) for v in np.ravel(values))


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, R.ravel())
    return q


def _revolve2_rotation(R: np.ndarray) -> np.ndarray:
    """The matrix Revolve2's RigidBody._quaternion_to_rotation_matrix makes of the orientation R:
    the textbook (w, x, y, z) formula fed pyrr's (x, y, z, w) components (SPEC §2). The formula is
    quadratic in q, so the sign of the quaternion does not matter."""
    w, x, y, z = _quat(R)
    q0, q1, q2, q3 = x, y, z, w  # the quirk: pyrr's component order into a (w, x, y, z) formula
    return np.array([
        [2 * (q0 * q0 + q1 * q1) - 1, 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
        [2 * (q1 * q2 + q0 * q3), 2 * (q0 * q0 + q2 * q2) - 1, 2 * (q2 * q3 - q0 * q1)],
        [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 2 * (q0 * q0 + q3 * q3) - 1]])


def revolve2_inertia(boxes) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), centre of mass (3,) and inertia tensor about it (3, 3) of boxes (size, R, p, mass)
    in a body's frame, as Revolve2's RigidBody computes them (simulation/scene/_rigid_body.py,
    SPEC §2): Rᵀ·I·R of its rotation matrix (pyrr's `R * I * R.transpose()`) plus a diagonal-only
    parallel-axis term."""
    M = sum(mass for *_, mass in boxes)
    C = sum(mass * p for _, _, p, mass in boxes) / M  # (3,)
    I = np.zeros((3, 3))
    for (sx, sy, sz), R, p, mass in boxes:
        I_box = mass / 12.0 * np.diag([sy * sy + sz * sz, sx * sx + sz * sz, sx * sx + sy * sy])
        d = p - C
        T = mass * np.diag([d[1] ** 2 + d[2] ** 2, d[0] ** 2 + d[2] ** 2, d[0] ** 2 + d[1] ** 2])
        Q = _revolve2_rotation(R)
        I += Q.T @ I_box @ Q + T
    return M, C, I


def revolve2_inertial(boxes) -> dict[str, str]:
    """MJCF <inertial> attributes of a body as Revolve2's saved model has them: the URDF's 7-digit
    mass and tensor, MuJoCo's eigen-decomposition of it (mju_eig3, as its compiler does for a
    full inertia), then 6 digits for all."""
    M, C, I = revolve2_inertia(boxes)
    upper = np.triu(np.vectorize(_urdf_number)(I))  # the URDF's ixx, ixy, ixz, iyy, iyz, izz
    full = upper + np.triu(upper, 1).T  # (3, 3) as MuJoCo's URDF parser rebuilds it
    principal, axes, quat = np.empty(3), np.empty(9), np.empty(4)
    mujoco.mju_eig3(principal, axes, quat, full.ravel())
    return {"pos": _saved(C), "quat": _saved(quat), "mass": _saved([_urdf_number(M)]),
            "diaginertia": _saved(principal)}


### Body tree -> MJCF

@dataclass
class _BodyBuilder:
    """One MuJoCo body being filled: its element and the boxes (size, R, p, mass) it holds."""
    element: ET.Element
    boxes: list

    def box(self, name: str, size, R: np.ndarray, p: np.ndarray, mass: float) -> None:
        ET.SubElement(self.element, "geom", name=name, type="box", size=_saved(np.array(size) / 2),
                      pos=_saved(p), quat=_saved(_quat(R)))
        self.boxes.append((np.array(size, dtype=float), R, p, mass))

    def set_inertial(self) -> None:
        """Explicit inertial from the nominal masses, as Revolve2 computed and rounded it."""
        self.element.insert(0, ET.Element("inertial", revolve2_inertial(self.boxes)))  # MJCF: before joints, geoms


def _preorder_hinges(tree: dict) -> dict[int, int]:
    """id(hinge node) -> its number: depth-first pre-order, children in dict order (the controller's
    columns, Revolve2's find_modules_of_type order)."""
    numbers, stack = {}, [tree]
    while stack:
        node = stack.pop()
        if node["type"] == "hinge":
            numbers[id(node)] = len(numbers)
        stack += reversed(list(node.get("children", {}).values()))
    return numbers


class _RobotBuilder:
    """Builds the MuJoCo bodies in the order Revolve2 builds its rigid bodies: breadth-first from the
    core, each module's children in its faces' order (FACES: Revolve2's attachment points), a box
    joining its body when its module is reached, a hinge's servo starting a new body. MuJoCo's order
    of bodies and geoms is then Revolve2's, and so are its sums over them."""

    def __init__(self, worldbody: ET.Element, tree: dict):
        self.n_bricks = 0
        self.hinge_number = _preorder_hinges(tree)
        self.joints: list[str] = []  # hinge joint names in MuJoCo's (Revolve2's) body order
        self.bodies: list[_BodyBuilder] = []  # the hinge bodies (all but the root)
        root = ET.SubElement(worldbody, "body", name="core", pos="0 0 0", quat=_saved(SCENE_QUAT))
        ET.SubElement(root, "freejoint", name="root")
        self.root = _BodyBuilder(root, [])
        queue = deque([(tree, self.root, np.eye(3), np.zeros(3))])
        while queue:
            queue.extend(self.module(*queue.popleft()))

    def module(self, node: dict, body: _BodyBuilder, R: np.ndarray, p: np.ndarray) -> list:
        """Add `node`, whose frame in `body` is (R, p); return its children to build, in faces' order."""
        kind = node["type"]
        if kind == "core":
            body.box("core", (CORE_SIZE,) * 3, R, p, mass=0.0)  # always on the root: density mass
            centre, reach = p, CORE_SIZE / 2
        elif kind == "brick":
            centre, reach = p + R[:, 0] * (BRICK_SIZE / 2), BRICK_SIZE / 2
            body.box(f"brick{self.n_bricks}", (BRICK_SIZE,) * 3, R, centre, BRICK_MASS)
            self.n_bricks += 1
        elif kind == "hinge":
            body = self.hinge(f"hinge{self.hinge_number[id(node)]}", body, R, p)
            R, centre, reach = np.eye(3), np.zeros(3), HINGE_ATTACHMENT_OFFSET
        else:
            raise ValueError(f"unknown module type {kind!r}")
        children = node.get("children", {})
        for face in children:
            if face not in FACES[kind]:
                raise ValueError(f"a {kind} has no face {face!r}")
        return [(children[face], body, *_face_frame(R, centre, face, reach, children[face].get("rotation", 0.0)))
                for face in FACES[kind] if face in children]

    def hinge(self, name: str, parent: _BodyBuilder, R: np.ndarray, p: np.ndarray) -> _BodyBuilder:
        """The frame box joins the parent's body; the joint starts a new body holding the servo."""
        self.joints.append(name)
        parent.box(f"{name}_frame", HINGE_FRAME_SIZE, R, p + R[:, 0] * HINGE_FRAME_OFFSET,
                   HINGE_FRAME_MASS)
        element = ET.SubElement(parent.element, "body", name=name,
                                pos=_saved(p + R[:, 0] * HINGE_JOINT_OFFSET), quat=_saved(_quat(R)))
        ET.SubElement(element, "joint", name=name, type="hinge", axis=HINGE_AXIS,
                      range=_saved([-JOINT_LIMIT, JOINT_LIMIT]), armature=_saved([HINGE_ARMATURE]))
        body = _BodyBuilder(element, [])
        body.box(f"{name}_servo1", SERVO1_SIZE, np.eye(3), np.array([SERVO1_OFFSET, 0, 0]), SERVO1_MASS)
        body.box(f"{name}_servo2", SERVO2_SIZE, np.eye(3), np.array([SERVO2_OFFSET, 0, 0]), SERVO2_MASS)
        self.bodies.append(body)
        return body


def _terrain(ground: "str | Terrain") -> Terrain:
    return terrain(ground) if isinstance(ground, str) else ground


def robot_mjcf(tree: dict, ground: "str | Terrain", physics: str = "paper") -> str:
    """The whole scene as an MJCF string: the terrain, and the robot with its core at the origin under
    Revolve2's identity pose (terrains.SCENE_QUAT, a 180° yaw), as in the fork's scenes. A field's
    heights are not in it: compile_robot writes them into the compiled model."""
    settings = PHYSICS[physics]
    assets, geoms = terrain_mjcf(_terrain(ground))
    mjcf = ET.Element("mujoco", model="robot")
    ET.SubElement(mjcf, "compiler", angle="radian", autolimits="true")
    # Gravity, contacts and the solver are MuJoCo's defaults (SPEC §1–2): the option sets only the step.
    ET.SubElement(mjcf, "option", timestep=repr(settings.timestep), integrator=settings.integrator)
    asset = ET.SubElement(mjcf, "asset")
    worldbody = ET.SubElement(mjcf, "worldbody")
    asset.extend(ET.fromstring(f"<asset>{assets}</asset>"))
    worldbody.extend(ET.fromstring(f"<worldbody>{geoms}</worldbody>"))

    builder = _RobotBuilder(worldbody, tree)
    for body in builder.bodies:  # the root body keeps density-derived mass (no inertial)
        body.set_inertial()

    actuator = ET.SubElement(mjcf, "actuator")  # no force or control limits (SPEC §2); per joint, as Revolve2
    for joint in builder.joints:
        ET.SubElement(actuator, "position", name=f"{joint}_position", joint=joint, kp=repr(HINGE_KP))
        ET.SubElement(actuator, "velocity", name=f"{joint}_velocity", joint=joint, kv=repr(HINGE_KV))
    return ET.tostring(mjcf, encoding="unicode")


### Compiled robot

@dataclass(frozen=True, eq=False)
class Robot:
    model: mujoco.MjModel  # compiled once; qpos0 holds the spawn pose
    data: mujoco.MjData  # reused by every episode (reset, never rebuilt)
    n_hinges: int
    position_actuators: np.ndarray  # (H,) ctrl indices, hinge order
    root_qpos: slice  # qpos of the core's position (x, y, z)
    core: int  # body id of the core: data.xpos[core] is what the trajectory records


def revolve2_aabb_z(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[float, float]:
    """(lowest, highest) z of the robot's boxes (geoms not on the world body) as Revolve2's
    MultiBodySystem.calculate_aabb takes them: two corners per box, its centre ± its rotated
    half-size, not all eight (a box turned about x or y may reach lower than these two)."""
    robot = model.geom_bodyid > 0
    R = data.geom_xmat[robot].reshape(-1, 3, 3)  # (n, 3, 3)
    reach = np.einsum("nj,nj->n", R[:, 2, :], model.geom_size[robot])  # z of R·(half-size)
    corners = np.concatenate([data.geom_xpos[robot, 2] + reach, data.geom_xpos[robot, 2] - reach])
    return float(corners.min()), float(corners.max())


def scene_model(mjcf: str, ground: "str | Terrain") -> mujoco.MjModel:
    """The compiled scene, the field's heights written into hfield_data after compiling, as the fork's
    _set_heightmap_values does (render.py and locomotion.py compile decorated copies of a scene this way)."""
    model = mujoco.MjModel.from_xml_string(mjcf)
    ground = _terrain(ground)
    if ground.heights is not None:
        model.hfield_data[:] = ground.heights.ravel()
    return model


def compile_robot(tree: dict, ground: "str | Terrain", physics: str = "paper") -> Robot:
    """Compile body + terrain (a name of terrains.py, or a Terrain) once, the field's heights written
    into hfield_data as the fork does (scene_model), and the robot lifted onto its spawn pose (spawned)."""
    ground = _terrain(ground)
    return spawned(scene_model(robot_mjcf(tree, ground, physics), ground), ground.spawn_height)


def spawned(model: mujoco.MjModel, spawn_height: float) -> Robot:
    """The robot of a compiled scene, its spawn pose lifted as Revolve2's translate_z_aabb lifts it: by
    −(centre z) + (size z)/2 of the T-pose's bounding box (revolve2_aabb_z), onto `spawn_height`."""
    data = mujoco.MjData(model)
    root = model.joint("root").qposadr[0]
    mujoco.mj_forward(model, data)
    low, high = revolve2_aabb_z(model, data)
    model.qpos0[root + 2] = spawn_height + (-((high + low) / 2.0) + (high - low) / 2.0)
    n_hinges = model.nu // 2
    position = np.array([model.actuator(f"hinge{i}_position").id for i in range(n_hinges)], dtype=int)
    return Robot(model, data, n_hinges, position, slice(root, root + 3), model.body("core").id)


### Episode and fitness (SPEC §3)


@dataclass(frozen=True)
class Episode:
    fitness: float  # m; forward displacement of the core, 0 when a rule voids it
    reason: str  # OK (scored), FELL (fell off: 0), OUTLIER (> 1 outlier step: 0), UNSTABLE (physics failed: 0)
    trajectory: np.ndarray  # (n_samples, 3) core position at 5 Hz from t = 0, read as and when Revolve2
    # reads it (episode_schedule, data.xpos); NaN after a failure

    @property
    def failed(self) -> bool:
        """The simulation went unstable (NaN/inf state or a MuJoCo warning)."""
        return self.reason == UNSTABLE


def _unstable(data: mujoco.MjData, position: np.ndarray) -> bool:
    return (not np.isfinite(position).all()
            or any(data.warning[w].number > 0 for w in INSTABILITY_WARNINGS))


def outlier_count(trajectory: np.ndarray) -> int:
    """Planar step lengths between samples (the first from the origin) outside Q1/Q3 ± 2.5·IQR."""
    xy = np.vstack([np.zeros(2), trajectory[:, :2]])
    steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)  # (n_samples,)
    q1, q3 = np.percentile(steps, [25, 75])
    iqr = q3 - q1
    return int(((steps < q1 - OUTLIER_IQR_FACTOR * iqr) | (steps > q3 + OUTLIER_IQR_FACTOR * iqr)).sum())


def judge(trajectory: np.ndarray) -> tuple[float, str]:
    """(fitness, reason) of a finished trajectory: y(end) − y(0) of the core (the fork's
    forward_displacement: world +y, toward the core's right face) and OK, or 0 and FELL if it fell
    off, or 0 and OUTLIER if the trajectory has more than MAX_OUTLIERS outlier steps."""
    if trajectory[-1, 2] < FELL_OFF_Z:
        return 0.0, FELL
    if outlier_count(trajectory) > MAX_OUTLIERS:
        return 0.0, OUTLIER
    return float(trajectory[-1, 1] - trajectory[0, 1]), OK


@dataclass(frozen=True)
class Schedule:
    """The steps of one episode as Revolve2's loop makes them (SPEC §3; controllers.step_times)."""
    n_steps: int  # mj_step calls in all
    control_steps: np.ndarray  # (n_calls,) steps taken before each control call
    sample_steps: np.ndarray  # (n_samples − 2,) steps taken before each sample between the first and the last
    chunks: tuple  # (steps, period, sample): mj_step(nstep=steps); then, unless −1, the end of control
    # period `period` (followed by call `period`, if there is one) and trajectory row `sample`


@lru_cache(maxsize=32)
def episode_schedule(duration_s: float, timestep_s: float = PAPER_TIMESTEP) -> Schedule:
    """When Revolve2's loop calls the controller and samples the core, as step indices: computed
    once per (duration, timestep), so that the episode can step in chunks between the events.
    Sample 0 is taken at t = 0 (after mj_forward) and the last one after the loop."""
    calls = control_steps(duration_s, timestep_s)
    samples = due_steps(step_times(duration_s, timestep_s), SAMPLE_PERIOD)
    samples.flags.writeable = False  # cached: shared by every episode
    n_steps = len(step_times(duration_s, timestep_s))
    call_at = {int(step): k for k, step in enumerate(calls)}
    sample_at = {int(step): j + 1 for j, step in enumerate(samples)}
    chunks, previous = [], 0
    for step in sorted(call_at.keys() | sample_at.keys()):
        chunks.append((step - previous, call_at.get(step, -1), sample_at.get(step, -1)))
        previous = step
    chunks.append((n_steps - previous, len(calls), len(samples) + 1))  # the last period; the last sample
    return Schedule(n_steps, calls, samples, tuple(chunks))


def run_episode(robot: Robot, targets: np.ndarray, duration_s: float = PAPER_DURATION,
                on_period: Callable[[int, mujoco.MjData], None] | None = None) -> Episode:
    """Simulate from the spawn pose; targets (n_control_calls(duration_s), H) are clipped to the
    joint range; call k writes row k at step episode_schedule(…).control_steps[k] (targets 0
    before), t ≈ 0.05·(k+1) s. The trajectory holds data.xpos of the core, as Revolve2 samples it
    (after an RK4 step that is the kinematics of its last stage, not of qpos). Never raises on
    physics trouble: an unstable run returns fitness 0 with reason UNSTABLE. `on_period(period, data)`,
    if given, is called after each control period's steps, before the next call (period 0 ends at
    the first call; render.py films the episode this way)."""
    model, data = robot.model, robot.data
    if not valid_duration(duration_s):
        raise ValueError(f"duration {duration_s} s is not a positive multiple of {SAMPLE_PERIOD} s")
    schedule = episode_schedule(duration_s, float(model.opt.timestep))
    n_calls = len(schedule.control_steps)
    targets = np.clip(np.asarray(targets, dtype=float), -JOINT_LIMIT, JOINT_LIMIT)
    if targets.shape != (n_calls, robot.n_hinges):
        raise ValueError(f"targets must be {(n_calls, robot.n_hinges)}, got {targets.shape}")
    trajectory = np.full((len(schedule.sample_steps) + 2, 3), np.nan)
    xpos = data.xpos[robot.core]  # a view: always the current value

    mujoco.mj_resetData(model, data)  # qpos0 = spawn pose, ctrl = 0, warnings cleared
    mujoco.mj_forward(model, data)  # as Revolve2: the first sample is the spawn pose's kinematics
    trajectory[0] = xpos
    for steps, period, sample in schedule.chunks:
        mujoco.mj_step(model, data, nstep=steps)
        if period >= 0:
            if on_period is not None:
                on_period(period, data)
            if period < n_calls:
                data.ctrl[robot.position_actuators] = targets[period]  # call `period`
        if sample >= 0:
            trajectory[sample] = xpos
            if _unstable(data, trajectory[sample]):
                return Episode(0.0, UNSTABLE, trajectory)
    return Episode(*judge(trajectory), trajectory)


if __name__ == "__main__":  # run by mistake: say what to run instead (exit 2, as for any misuse)
    import sys
    print("simulation.py is a module of the package, not a command: "
          "run python reproduce.py (or analysis.py, bench.py, locomotion.py; each with --help)", file=sys.stderr)
    sys.exit(2)
