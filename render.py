"""See the robots: replay a stored robot, a genotype or a body tree in MuJoCo and write a PNG
snapshot and a video, filmed offscreen (mujoco.Renderer) by a camera that follows the core; or, for a
paper, pictures of bodies at spawn.

    python reproduce.py --show runs/quick/sine-flat-none-run00.sqlite             # the run's best robot
    python reproduce.py --show RESULTS.sqlite --individual 12 --out runs/renders  # one stored robot
    python reproduce.py --show RESULTS.sqlite --duration 10 --fps 10 --width 320 --height 240
    python reproduce.py --show data/penguin.json --terrain hills --controller cpg  # a body tree, random controller
    python reproduce.py --show genotype.json --terrain rugged                     # a genotype.to_json file, its own controller
    python reproduce.py --show runs/quick/sine-flat-none-run00.sqlite --pose      # PNG of the best body at spawn
    python reproduce.py --show data/penguin.json --montage --width 320 --height 240   # the four terrains
    python reproduce.py --show 'runs/quick/*.sqlite' --grid --format pdf          # each run's best, one tile each

A stored robot is replayed with its best own controller (its highest-fitness own or reevaluated
evaluation, the earliest among equals) on its run's terrain, controller, physics and duration,
with the targets of evolution.controller_targets and simulation.run_episode, as every learning
evaluation was: the fitness printed is recomputed and equals the stored one. A genotype JSON file is shown with its own
controller parameters (--params own), a body tree (penguin.json vocabulary, or a file whose "body"
is one) with uniform random parameters from --seed (--params random) since it carries none; both
with the phase flag of the genotype (a body tree: off). --params zero sets every parameter to 0.
A genotype of the authors' own database is shown too: their serialized body (the JSON of a body row),
or an object {"serialized_body": ..., "serialized_brain": "UUID:a,p,o;..."} holding a body row and its
brain's row, whose parameters it then runs (without a brain: 0.5 each).

Output, in --out (default runs/show): NAME.png (the last frame) and NAME.mp4, or NAME.gif when
imageio has no ffmpeg, or a folder NAME-frames/ of PNG files without imageio (the extras imageio and
imageio-ffmpeg of requirements-extras.txt). Headless machines need an OpenGL backend:
MUJOCO_GL=egl (a GPU driver or Mesa's EGL) or MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa (CPU; Debian:
apt-get install libosmesa6). With MUJOCO_GL unset and no display, egl then osmesa is tried.

Pictures (no episode is run; --width and --height are per tile): --pose writes NAME-pose.png, the body at
spawn (compile_robot's pose, the first of every episode) seen by a fixed camera that frames the whole
body (at the video camera's angles); --montage writes NAME-montage.png, that pose on flat, hills, steps and
rugged, one tile each (framed with MONTAGE_MARGIN, so the body fills the tile and the terrain shows around it);
--grid takes results files (a folder, or a quoted glob) and writes DIR-grid.png, the pose of each run's best
robot, one tile per run labelled with its cell, run, id and fitness (runs with no robot yet are skipped).
Each label has a band of its own above its tile, so it never covers the body. Tiles go in rows of --columns
(montage: 4; grid: the most square row length, up to twice √N, that leaves no row short, `grid_columns`); a
short last row is centred. --format pdf or svg writes the picture as a
PDF or SVG file instead (needs matplotlib, as the labels do: without it a PNG has no labels).

Start reading at `show`: load_subject -> record (the episode, with a pose every frame) -> film -> files;
pictures start at `picture`: picture_subjects -> pose_image -> tiles -> write_picture.
The command line (reproduce.py --show) fills a `ShowRequest`; `report` (and `picture_report`) turns what
was shown into its lines.
"""
from __future__ import annotations

import contextlib
import importlib
import itertools
import json
import math
import os
import struct
import subprocess
import sys
import xml.etree.ElementTree as ET
import zlib
from dataclasses import dataclass, replace
from typing import Iterator

import mujoco
import numpy as np

from command import FORMATS
from controllers import CONTROL_PERIOD, SAMPLE_PERIOD, episode_targets, n_control_calls, valid_duration
from database import ONE_GENERATION_SUFFIX, RESULTS_SUFFIX, ResultsStore, StoreError, WrongKind, results_files
from evolution import (CONTROLLERS, MAX_DURATION, MAX_SEED, METHODS, Config, best_controller, controller_targets,
                       load_individual, stored_config)
from genotype import (Genotype, authors_brain, check_tree, develop, from_authors, from_json, gene_ids, params_vector,
                      parse_json, tree_body)
from simulation import Episode, Robot, compile_robot, robot_mjcf, run_episode, scene_model
from terrains import TERRAINS

### Settings

FPS = 20  # frames per simulated second by default: one per control period (the finest a frame can be)
WIDTH, HEIGHT = 640, 480  # px
MAX_FRAME = 4096  # px: the largest --width and --height (an offscreen buffer beyond it rarely exists)
CAMERA_DISTANCE = 1.2  # m from the robot's centre of mass (tracking camera)
CAMERA_AZIMUTH = 150.0  # deg; 180 = side view with world +y (the fitness direction) to the right
CAMERA_ELEVATION = -25.0  # deg; looking down
SHADOW_MAP = 2048  # px; MuJoCo's 4096 costs 4x the frame time in CPU rendering
MULTISAMPLES = 0  # no anti-aliasing: CPU (osmesa / Mesa EGL) frames 3x faster; the video encoder smooths anyway
ROBOT_GEOM_GROUP = 2  # MuJoCo geom group of the robot's boxes (hide it to see the empty scene)
FRAME_MARGIN = 1.1  # pictures: the body spans up to 1/1.1 of the picture's width or height (framing_camera)
FRAMING_PASSES = 3  # pictures: framing_camera's rounds of fitting the distance and centring the body
NEAR_PLANE = 0.1  # pictures: the near clipping plane at most this fraction of the camera's distance
MONTAGE_MARGIN = 1.5  # --montage: the body spans up to 2/3 of its tile's width or height; the terrain shows around it
TILE_GAP = 4  # px of white between the tiles of a montage or grid
LABEL_HEIGHT = 1 / 16  # tile labels: text height as a fraction of the tile's height
LABEL_MIN = 9  # px; the smallest label text
LINE_SPACING = 1.3  # label lines, in text heights; a tile's label sits in a band of its own above the image
PICTURE_DPI = 100  # dots per inch written into the picture files (the pixel size does not depend on it)
PICTURES = ("pose", "montage", "grid")  # the picture flags
MONTAGE_COLUMNS = 4  # one row of the four terrains
MODULE_COLOURS = {  # geom name prefix: rgba (simulation.py's geom names)
    "core": "0.95 0.75 0.2 1", "brick": "0.2 0.45 0.85 1",
    "hinge": "0.85 0.3 0.25 1",  # frame and servo boxes
}
GROUND_TEXTURE = ('<texture name="grid" type="2d" builtin="checker" width="512" height="512" '
                  'rgb1="0.82 0.82 0.78" rgb2="0.62 0.62 0.58"/>'
                  '<material name="ground" texture="grid" texrepeat="2 2" texuniform="true"/>'
                  '<texture type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="1 1 1" width="64" height="64"/>')
SUN = '<light name="sun" directional="true" pos="0 0 5" dir="-0.3 0.4 -1" diffuse="0.6 0.6 0.6"/>'

PROBE = ("import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco/>'); "
         "r = mujoco.Renderer(m, 8, 8); r.update_scene(mujoco.MjData(m)); r.render(); getattr(r, 'close', int)()")
GL_BACKENDS = ("egl", "osmesa")  # tried in this order when MUJOCO_GL is unset and there is no display
NO_GL = ("no OpenGL backend could start: install libosmesa6 (CPU; apt-get install libosmesa6) or an EGL "
         "driver (libegl1), or set MUJOCO_GL=egl|osmesa|glfw")


class ShowError(Exception):
    """Bad input or an unusable machine: reported as one line, exit code 2."""


### What to show: a stored individual, a genotype, or a body tree

@dataclass(frozen=True)
class Subject:
    """A body with its whole episode's joint targets on a terrain."""
    name: str  # for messages and file names
    tree: dict  # body tree, penguin.json vocabulary
    targets: np.ndarray  # (n_control_calls(duration), H) joint targets, hinge order
    config: Config  # terrain, controller, physics, duration
    stored_fitness: float | None = None  # the results file's fitness, for comparison
    stored_duration: float | None = None  # s; the episode length that fitness was measured over


def compiled(subject: Subject) -> Robot:
    try:
        return compile_robot(subject.tree, subject.config.terrain, subject.config.physics)
    except ValueError as error:  # a hand-made tree with a face or rotation the modules do not have
        raise ShowError(f"{subject.name}: not a valid body ({error})") from None


def evaluate(subject: Subject, on_period=None, robot: Robot | None = None) -> Episode:
    """The subject's episode, simulated as every learning evaluation is (compile_robot + run_episode, with
    the targets of evolution.controller_targets); a body without hinges scores 0 (SPEC §3)."""
    episode = run_episode(robot or compiled(subject), subject.targets, subject.config.duration, on_period)
    return episode if subject.targets.shape[1] else replace(episode, fitness=0.0)


def record(subject: Subject, every: int) -> tuple[Episode, list[np.ndarray]]:
    """The episode, and its qpos at t = 0 and after every `every` control periods (the frames to film)."""
    robot = compiled(subject)
    poses = [robot.model.qpos0.copy()]  # the spawn pose: run_episode resets to it

    def keep(period: int, data: mujoco.MjData) -> None:
        if (period + 1) % every == 0:
            poses.append(data.qpos.copy())
    return evaluate(subject, keep, robot), poses


def genotype_subject(genotype: Genotype, x: np.ndarray, config: Config, name: str,
                     stored_fitness: float | None = None, stored_duration: float | None = None) -> Subject:
    body = develop(genotype)
    return Subject(name, body.tree, controller_targets(genotype, body, x, config), config, stored_fitness,
                   stored_duration)


def stored_subject(path: str, individual: int | None, duration: float | None) -> Subject:
    """Individual `individual` (None: the fittest, lowest id among equals) of a results file."""
    with ResultsStore.open(path) as store:
        try:
            config = stored_config(store.config())
            if individual is None:
                individual = store.best_individual()
                if individual is None:
                    raise ShowError(f"{path} holds no individual yet")
            stored = load_individual(store, individual)
        except (KeyError, TypeError, ValueError) as error:
            raise ShowError(f"{path}: not a readable results file ({error})") from None
    if stored is None:
        raise ShowError(f"{path} has no individual {individual}")
    x = best_controller(stored)
    name = f"{os.path.splitext(os.path.basename(path))[0]}-id{individual}"
    return genotype_subject(stored.genotype, x, replace(config, duration=duration or config.duration), name,
                            stored_fitness=stored.fitness, stored_duration=config.duration)


def controller_params(mode: str, n_rows: int, own: np.ndarray | None, rng: np.random.Generator) -> np.ndarray:
    """(n_rows, 3) parameters in [0, 1]: the genotype's own, uniform random, or all zero."""
    if mode == "own":
        if own is None:
            raise ShowError("--params own: a body tree carries no controller parameters (use random or zero)")
        return own.reshape(n_rows, 3)
    return rng.uniform(size=(n_rows, 3)) if mode == "random" else np.zeros((n_rows, 3))


def json_subject(path: str, config: Config, mode: str | None, seed: int) -> Subject:
    """A genotype.to_json file or a body tree (bare, or under "body" as in data/penguin.json)."""
    try:
        with open(path) as file:
            data = parse_json(file.read(), "JSON file")
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise ShowError(f"{path}: not a JSON file ({error})") from None
    rng = np.random.default_rng(seed)
    name = f"{os.path.splitext(os.path.basename(path))[0]}-{config.terrain}-{config.controller}"
    try:
        genotype = None
        if isinstance(data, dict) and {"alternating", "next_gene", "body"} <= data.keys():
            genotype = from_json(json.dumps(data))
        elif isinstance(data, dict) and "serialized_body" in data:  # a row of the authors' database
            body = data["serialized_body"]
            brain = authors_brain(data["serialized_brain"]) if data.get("serialized_brain") else None
            genotype = from_authors(json.loads(body) if isinstance(body, str) else body, config.controller, brain)
        elif isinstance(data, dict) and "reverse_phase" in data:  # the authors' serialized body alone
            genotype = from_authors(data, config.controller)
        if genotype is not None:
            x = controller_params(mode or "own", len(gene_ids(genotype)), params_vector(genotype), rng).ravel()
            return genotype_subject(genotype, x, config, name)
        tree = data.get("body", data) if isinstance(data, dict) else None
        if not (isinstance(tree, dict) and tree.get("type") == "core"):
            raise ShowError(f"{path}: neither a genotype (genotype.to_json) nor a body tree (a 'core' node)")
        check_tree(tree)
        body = tree_body(tree)
        params = controller_params(mode or "random", len(body.hinges), None, rng)
        targets = episode_targets(config.controller, params, body, False, n_control_calls(config.duration))
        return Subject(name, tree, targets, config)
    except (KeyError, TypeError, AttributeError, ValueError) as error:
        raise ShowError(f"{path}: not a valid body ({type(error).__name__}: {error})") from None


SHOWN = "--show takes a run's results file (RUN.sqlite), a genotype JSON or a body tree JSON"
ONE_GENERATION_HINT = "analysis.py reads one-generation study files"


def is_sqlite(path: str) -> bool:
    """Whether `path` is an SQLite file, or named as a results file (even an empty one: its creation interrupted)."""
    with open(path, "rb") as file:
        return file.read(16) == b"SQLite format 3\x00" or path.endswith(RESULTS_SUFFIX)


def load_subject(args: "ShowRequest") -> Subject:
    if not os.path.isfile(args.source):
        raise ShowError(f"{args.source}: no such file")
    if is_sqlite(args.source):
        if args.terrain or args.controller or args.params or args.seed is not None:
            raise ShowError("--terrain, --controller, --params and --seed are for JSON files: a stored robot uses "
                            "its run's")
        try:
            return stored_subject(args.source, args.individual, args.duration)
        except WrongKind as error:  # a study file, a one-generation file, or somebody else's database
            raise ShowError(f"{error}: {SHOWN}"
                            + (f"; {ONE_GENERATION_HINT}" if args.source.endswith(ONE_GENERATION_SUFFIX) else ""))
        except StoreError as error:
            raise ShowError(str(error)) from None
    if args.individual is not None or args.best:
        raise ShowError("--individual and --best are for results files (.sqlite)")
    try:
        config = Config(controller=args.controller or "sine", terrain=args.terrain or "flat",
                        duration=args.duration or Config.duration)
    except ValueError as error:
        raise ShowError(str(error)) from None
    return json_subject(args.source, config, args.params, 0 if args.seed is None else args.seed)


def periods_per_frame(fps: int) -> int:
    every = round(1 / (fps * CONTROL_PERIOD)) if fps >= 1 else 0
    if every < 1 or abs(every * CONTROL_PERIOD * fps - 1) > 1e-9:
        raise ShowError(f"--fps {fps}: choose a divisor of {round(1 / CONTROL_PERIOD)} (one frame per whole "
                        f"number of {CONTROL_PERIOD} s control periods)")
    return every


### Filming

def scene_mjcf(tree: dict, terrain: str, physics: str, width: int, height: int) -> str:
    """simulation.robot_mjcf with looks added (colours, checker ground, sky, a light); same physics."""
    mjcf = ET.fromstring(robot_mjcf(tree, terrain, physics))
    visual = ET.SubElement(mjcf, "visual")
    ET.SubElement(visual, "global", offwidth=str(width), offheight=str(height))
    ET.SubElement(visual, "quality", shadowsize=str(SHADOW_MAP), offsamples=str(MULTISAMPLES))
    ET.SubElement(visual, "headlight", ambient="0.35 0.35 0.35", diffuse="0.5 0.5 0.5")
    mjcf.find("asset").extend(ET.fromstring(f"<asset>{GROUND_TEXTURE}</asset>"))
    worldbody = mjcf.find("worldbody")
    worldbody.append(ET.fromstring(SUN))
    for geom in worldbody.findall("geom"):  # the terrain
        geom.set("material", "ground")
    for geom in worldbody.find("body").iter("geom"):  # the robot
        prefix = next(p for p in MODULE_COLOURS if geom.get("name").startswith(p))
        geom.set("rgba", MODULE_COLOURS[prefix])
        geom.set("group", str(ROBOT_GEOM_GROUP))
    return ET.tostring(mjcf, encoding="unicode")


def tracking_camera(model: mujoco.MjModel) -> mujoco.MjvCamera:
    """A camera that keeps the core's subtree (the whole robot) centred, at a fixed distance and angle."""
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    camera.trackbodyid = model.body("core").id
    camera.distance, camera.azimuth, camera.elevation = CAMERA_DISTANCE, CAMERA_AZIMUTH, CAMERA_ELEVATION
    return camera


def framing_camera(model: mujoco.MjModel, data: mujoco.MjData, margin: float) -> mujoco.MjvCamera:
    """A fixed camera, at the tracking camera's angles, aimed at the centre of the bounding box of the robot's
    boxes at the current pose, just far enough that every box corner (so the whole body) lies within 1/`margin`
    of the half field of view, across and up (FRAME_MARGIN: the body fills the picture)."""
    robot = np.flatnonzero(model.geom_group == ROBOT_GEOM_GROUP)
    signs = np.array(list(itertools.product((-1, 1), repeat=3)))  # (8, 3) corners of a unit box
    offsets = signs[None] * model.geom_size[robot, None, :]  # (geoms, 8, 3) half-extents, box frame
    rotations = data.geom_xmat[robot].reshape(-1, 3, 3)  # (geoms, 3, 3) box frame -> world
    corners = (data.geom_xpos[robot, None, :] + np.einsum("gij,gcj->gci", rotations, offsets)).reshape(-1, 3)  # m
    low, high = corners.min(axis=0), corners.max(axis=0)  # (3,)
    azimuth, elevation = np.radians(CAMERA_AZIMUTH), np.radians(CAMERA_ELEVATION)
    forward = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    up = np.array([-np.sin(elevation) * np.cos(azimuth), -np.sin(elevation) * np.sin(azimuth), np.cos(elevation)])
    right = np.cross(forward, up)  # MuJoCo's free camera: it sits at lookat - distance * forward
    tan_up = np.tan(np.radians(model.vis.global_.fovy) / 2)
    tan_across = tan_up * model.vis.global_.offwidth / model.vis.global_.offheight
    lookat = (low + high) / 2
    for _ in range(FRAMING_PASSES):  # fit the distance, then centre the body's picture, and again
        q = corners - lookat  # (corners, 3) from the point looked at
        # a corner at depth (q·forward + distance) is in view when |q·right| <= tan_across · depth / margin (and up)
        distance = max(np.max(margin * np.abs(q @ right) / tan_across - q @ forward),
                       np.max(margin * np.abs(q @ up) / tan_up - q @ forward))
        depth = q @ forward + distance  # (corners,) m
        across, upward = q @ right / depth, q @ up / depth  # (corners,) tangents in the picture
        lookat = lookat + distance * (right * (across.max() + across.min()) / 2 + up * (upward.max() + upward.min()) / 2)
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    struct_array(camera.lookat)[:] = lookat
    camera.distance = distance
    camera.azimuth, camera.elevation = CAMERA_AZIMUTH, CAMERA_ELEVATION
    return camera


def film(subject: Subject, poses: Iterator[np.ndarray], width: int, height: int,
         scene_option: mujoco.MjvOption | None = None, framing: float | None = None) -> Iterator[np.ndarray]:
    """(height, width, 3) uint8 images of the poses, rendered in the decorated scene by the tracking camera,
    or (`framing` a margin, e.g. FRAME_MARGIN) by framing_camera fitted to the first pose with that margin."""
    model = scene_model(scene_mjcf(subject.tree, subject.config.terrain, subject.config.physics, width, height),
                        subject.config.terrain)
    data = mujoco.MjData(model)
    camera = tracking_camera(model) if framing is None else None
    with open_renderer(model, height, width) as renderer:
        for qpos in poses:
            data.qpos[:] = qpos
            mujoco.mj_forward(model, data)
            if camera is None:
                camera = framing_camera(model, data, framing)
                # the near clipping plane (a fraction of the terrain-sized extent) must not cut a close body
                model.vis.map.znear = min(model.vis.map.znear, NEAR_PLANE * camera.distance / model.stat.extent)
            # mjv_updateScene itself: MuJoCo 2.3.7's Renderer.update_scene drops a scene option (its `or`)
            mujoco.mjv_updateScene(model, data, scene_option or mujoco.MjvOption(), None, camera,
                                   mujoco.mjtCatBit.mjCAT_ALL, renderer.scene)
            yield renderer.render()


### Files: PNG (standard library), video through the optional imageio

def write_png(path: str, image: np.ndarray) -> None:
    """An 8-bit RGB PNG (PNG spec: signature, IHDR, one zlib IDAT of filter-0 rows, IEND)."""
    height, width, _ = image.shape

    def chunk(tag: bytes, payload: bytes) -> bytes:
        return struct.pack(">I", len(payload)) + tag + payload + struct.pack(">I", zlib.crc32(tag + payload))
    rows = b"".join(b"\x00" + row.tobytes() for row in np.ascontiguousarray(image, dtype=np.uint8))
    with open(path, "wb") as file:
        file.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
                   + chunk(b"IDAT", zlib.compress(rows, 6)) + chunk(b"IEND", b""))


class FrameFolder:
    """The video fallback without imageio: numbered PNG files (same interface as imageio's writers)."""

    def __init__(self, folder: str):
        self.folder, self.count = folder, 0
        os.makedirs(folder, exist_ok=True)

    def append_data(self, image: np.ndarray) -> None:
        write_png(os.path.join(self.folder, f"frame{self.count:05d}.png"), image)
        self.count += 1

    def close(self) -> None:
        pass


def open_video(stem: str, fps: int, log) -> tuple[str, object]:
    """(path, writer) for STEM.mp4, else STEM.gif, else STEM-frames/, saying why when falling back."""
    try:
        import imageio.v2 as imageio
    except ImportError:
        log("render: no imageio (pip install imageio imageio-ffmpeg): writing PNG frames instead of a video")
        return stem + "-frames", FrameFolder(stem + "-frames")
    try:
        import imageio_ffmpeg
        imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        log("render: no MP4 encoder (pip install imageio-ffmpeg): writing a GIF instead")
        return stem + ".gif", imageio.get_writer(stem + ".gif", mode="I", duration=1000 / fps, loop=0)
    return stem + ".mp4", imageio.get_writer(stem + ".mp4", fps=fps, codec="libx264", quality=8,
                                             macro_block_size=8, ffmpeg_log_level="error")


### OpenGL backend

def struct_array(array: np.ndarray) -> np.ndarray:
    """A writable view, with the right strides, of a fixed-size array inside a MuJoCo struct (MjvCamera.lookat,
    MjvOption.geomgroup): MuJoCo 2.3.7's bindings, built for numpy 1, give these stride 0 under numpy 2, so
    that writing one element writes them all. The array itself where its strides are right."""
    if array.ndim != 1 or array.strides == (array.itemsize,):
        return array
    address = array.__array_interface__["data"][0]
    return np.ctypeslib.as_array((np.ctypeslib.as_ctypes_type(array.dtype) * array.size).from_address(address))


@contextlib.contextmanager
def open_renderer(model: mujoco.MjModel, height: int, width: int) -> Iterator[mujoco.Renderer]:
    """mujoco.Renderer(model, height, width), closed on exit where the MuJoCo has close() (2.3.7's renderer
    has neither close() nor the context-manager protocol); ShowError (one line) when no OpenGL context can
    be made."""
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as error:  # FatalError, ImportError, RuntimeError...: whatever the backend raises
        raise ShowError(f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '')}: no OpenGL context ({error}); {NO_GL}") from None
    try:
        yield renderer
    finally:
        getattr(renderer, "close", lambda: None)()


def choose_gl_backend() -> str:
    """MUJOCO_GL as set; else with a display MuJoCo's default (glfw); else the first of egl, osmesa that
    can render (tried in a subprocess). Raises ShowError when none can."""
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or sys.platform != "linux":
        return "default"
    for backend in GL_BACKENDS:
        env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
        try:
            probe = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, timeout=120)
        except subprocess.TimeoutExpired:
            continue
        if probe.returncode == 0:
            os.environ.update(MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
            # mujoco read MUJOCO_GL (unset) when first imported: let it choose again (the module's name
            # in MuJoCo 3 and later; mujoco.gl_context in 2.3.7)
            for name in ("mujoco.rendering.classic.gl_context", "mujoco.gl_context"):
                if name in sys.modules:
                    importlib.reload(sys.modules[name])
            return backend
    raise ShowError(NO_GL)


### What to show, and what was shown

@dataclass(frozen=True)
class ShowRequest:
    """Everything `python reproduce.py --show` asks for (its flags, with their defaults)."""
    source: str                     # a results file (.sqlite), a genotype JSON or a body tree JSON
    out: str = os.path.join("runs", "show")  # output folder
    individual: int | None = None   # results file: this individual (default: the fittest)
    best: bool = False              # results file: the fittest individual (the default anyway)
    duration: float | None = None   # simulated seconds (default: the run's; JSON: 30)
    fps: int = FPS                  # frames per simulated second, a divisor of 20
    width: int = WIDTH              # px
    height: int = HEIGHT            # px
    terrain: str | None = None      # JSON file: terrain (default flat)
    controller: str | None = None   # JSON file: controller (default sine)
    params: str | None = None       # JSON file: own | random | zero (default: a genotype's own; a body tree: random)
    seed: int | None = None         # --params random: generator seed (default 0)
    pose: bool = False              # picture: the body at spawn, framed whole
    montage: bool = False           # picture: the body at spawn on each terrain, one tile each
    grid: bool = False              # picture: each run's best body at spawn, one tile per results file
    columns: int | None = None      # tiles per row (default: montage 4, grid a square)
    format: str | None = None       # picture file format: png (default), pdf or svg

    @property
    def picture(self) -> str | None:
        """The picture asked for (one of PICTURES), None for the video."""
        return next((kind for kind in PICTURES if getattr(self, kind)), None)


@dataclass(frozen=True)
class Shown:
    """What show() did."""
    subject: Subject
    png: str  # path of the snapshot (the last frame)
    video: str  # path of the .mp4, the .gif or the folder of PNG frames
    frames: int
    backend: str  # MUJOCO_GL used
    episode: Episode  # the filmed episode
    size: tuple[int, int]  # (width, height) px


def check_size(args: ShowRequest) -> None:
    if not (1 <= args.width <= MAX_FRAME and 1 <= args.height <= MAX_FRAME):
        raise ShowError(f"--width and --height must be in 1..{MAX_FRAME} px")


def show(args: ShowRequest, log=print) -> Shown:
    """Evaluate, replay and film the subject of `args`, and write the files."""
    if args.columns is not None or args.format is not None:
        raise ShowError("--columns and --format are for the pictures: --pose, --montage or --grid")
    every = periods_per_frame(args.fps)
    check_size(args)
    if args.duration is not None and not (valid_duration(args.duration) and args.duration <= MAX_DURATION):
        raise ShowError(f"--duration {args.duration}: a positive multiple of {SAMPLE_PERIOD} s (the fitness samples) "
                        f"up to {MAX_DURATION:g} s")
    if args.seed is not None and not 0 <= args.seed <= MAX_SEED:
        raise ShowError(f"--seed must be in 0..{MAX_SEED}, not {args.seed}")
    subject = load_subject(args)
    backend = choose_gl_backend()
    stem = os.path.join(args.out, subject.name)
    episode, poses = record(subject, every)
    frames = film(subject, iter(poses), args.width, args.height)
    image = next(frames)  # the OpenGL context first: no half-written files when there is none
    os.makedirs(args.out, exist_ok=True)
    video_path, video = open_video(stem, args.fps, log)
    try:
        video.append_data(image)
        for image in frames:
            video.append_data(image)
    finally:
        video.close()
    write_png(stem + ".png", image)
    return Shown(subject, stem + ".png", video_path, len(poses), backend, episode, (args.width, args.height))


def report(shown: Shown, fps: int) -> tuple[list[str], int]:
    """The lines that say what was shown, and the exit code: 1 if a stored robot's replay did not give
    its stored fitness (over the stored duration), else 0."""
    subject = shown.subject
    config, fitness, stored = subject.config, shown.episode.fitness, subject.stored_fitness
    line = (f"{subject.name}: {config.controller} on {config.terrain}, {config.duration:g} s, "
            f"fitness {fitness:.6f}" + (" (unstable: fitness 0)" if shown.episode.failed else ""))
    comparable = stored is not None and config.duration == subject.stored_duration
    if stored is not None:
        verdict = ("identical" if fitness == stored else "DIFFERENT") if comparable else \
            f"over {subject.stored_duration:g} s: not comparable"
        line += f", stored {stored:.6f} ({verdict})"
    width, height = shown.size
    written = (f"wrote {shown.png} and {shown.video} ({shown.frames} frames at {fps} fps, "
               f"{width}x{height}, MUJOCO_GL={shown.backend})")
    return [line, written], 1 if comparable and fitness != stored else 0


### Pictures: bodies at spawn, framed whole (--pose, --montage, --grid)

@dataclass(frozen=True)
class Picture:
    """What picture() wrote."""
    path: str
    kind: str  # one of PICTURES
    tiles: list[str]  # the subject of each tile
    size: tuple[int, int]  # (width, height) px of the whole picture
    backend: str  # MUJOCO_GL used
    skipped: list[str]  # --grid: results files without a robot yet


def pose_image(subject: Subject, width: int, height: int, margin: float = FRAME_MARGIN,
               scene_option: mujoco.MjvOption | None = None) -> np.ndarray:
    """(height, width, 3) uint8: the body at spawn (compile_robot's pose, where every episode starts), seen by
    framing_camera with `margin`."""
    (image,) = film(subject, iter([compiled(subject).model.qpos0]), width, height, scene_option, framing=margin)
    return image


def tiles(images: list[np.ndarray], columns: int, band: int = 0) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """The images (all of one size) in rows of `columns`, each below a white label band `band` px high, TILE_GAP px
    of white between the tiles, a short last row centred; and each tile's top-left corner (x, y) px (its band's:
    the image starts `band` px lower)."""
    height, width, _ = images[0].shape
    columns = min(columns, len(images))
    rows = -(-len(images) // columns)
    step_x, step_y = width + TILE_GAP, band + height + TILE_GAP
    canvas = np.full((rows * step_y - TILE_GAP, columns * step_x - TILE_GAP, 3), 255, dtype=np.uint8)
    corners = []
    for k, image in enumerate(images):
        row, column = divmod(k, columns)
        in_row = min(columns, len(images) - row * columns)
        x, y = (column + (columns - in_row) / 2) * step_x, row * step_y
        x = int(round(x))
        canvas[y + band:y + band + height, x:x + width] = image
        corners.append((x, y))
    return canvas, corners


def grid_columns(n: int) -> int:
    """Tiles per row of a grid of n: the smallest divisor of n from ⌈√n⌉ to 2⌈√n⌉ (every row full: no empty
    tile; 480 runs: 24 per row, the paper's 24 cells), else ⌈√n⌉ (a short last row, centred by `tiles`)."""
    square = math.ceil(math.sqrt(n))
    return next((c for c in range(square, 2 * square + 1) if n % c == 0), square)


def label_band(labels: list[str], text_px: float) -> int:
    """The height (px) of the band above each tile that holds the longest of `labels` (0 without labels)."""
    lines = max((label.count("\n") + 1 for label in labels if label), default=0)
    return math.ceil(lines * LINE_SPACING * text_px + text_px / 2) if lines else 0


def can_label() -> bool:
    """Whether matplotlib, which writes the labels, is installed."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def write_picture(stem: str, image: np.ndarray, labels: list[tuple[int, int, str]], text_px: float, format: str,
                  log=print) -> str:
    """STEM.FORMAT of `image`, with each label (x px, y px, text) written from that top-left corner in text
    `text_px` high; returns the path. An unlabelled PNG is write_png's; labels and PDF/SVG need matplotlib
    (a PNG without it loses its labels, said in the log)."""
    path = f"{stem}.{format}"
    try:
        from matplotlib.figure import Figure
    except ImportError:
        if format != "png":
            raise ShowError(f"--format {format} needs the optional extra: pip install matplotlib") from None
        if labels:
            log("render: no matplotlib (pip install matplotlib): writing the picture without its labels")
        labels = []
    if format == "png" and not labels:
        write_png(path, image)
        return path
    height, width, _ = image.shape
    figure = Figure(figsize=(width / PICTURE_DPI, height / PICTURE_DPI), dpi=PICTURE_DPI)
    figure.figimage(image, origin="upper")
    pad = text_px / 4
    for x, y, text in labels:
        figure.text((x + pad) / width, 1 - (y + pad) / height, text, ha="left", va="top",
                    fontsize=text_px * 72 / PICTURE_DPI, linespacing=LINE_SPACING)
    figure.savefig(path, format=format, dpi=PICTURE_DPI)
    return path


def run_bests(source: str) -> tuple[str, list[tuple[Subject, str]], list[str]]:
    """The name of the folder that holds the results files named by `source` (a folder, a file or a glob),
    (subject, label) of each one's fittest robot, and the files that hold no robot yet."""
    paths = results_files([source])
    if not paths:
        raise ShowError(f"--grid takes results files: none in {source} (RUN.study.sqlite and *.onegen.sqlite files "
                        f"are studies, not runs)")
    subjects, skipped = [], []
    for path in paths:
        if os.path.isfile(path) and not is_sqlite(path):
            raise ShowError(f"--grid takes results files (a folder of them, one, or a quoted glob): {path} is not one"
                            f" (a body tree or genotype JSON: --pose or --montage)")
        try:
            with ResultsStore.open(path) as store:
                best = store.best_individual()
        except WrongKind as error:
            raise ShowError(f"--grid takes results files: {error}") from None
        except StoreError as error:
            raise ShowError(str(error)) from None
        if best is None:
            skipped.append(path)
            continue
        subject = stored_subject(path, best, None)
        c = subject.config
        subjects.append((subject, f"{c.controller}, {c.terrain}, {c.method}, run {c.run}\n"
                                  f"id {best}: fitness {subject.stored_fitness:.3f} m"))
    if not subjects:
        raise ShowError(f"--grid: no results file with a robot in {source}")
    subjects.sort(key=lambda tile: paper_order(tile[0].config))
    folder = os.path.commonpath([os.path.dirname(os.path.abspath(path)) for path in paths])
    return os.path.basename(folder), subjects, skipped


def paper_order(config: Config) -> tuple:
    """Runs in the paper's order: controllers, terrains, methods as evolution and terrains list them, then run."""
    return (CONTROLLERS.index(config.controller), TERRAINS.index(config.terrain), METHODS.index(config.method),
            config.run, config.seed)


def picture_subjects(args: ShowRequest) -> tuple[str, list[tuple[Subject, str]], list[str]]:
    """The picture's file stem (without folder), its (subject, label) tiles, and the results files skipped."""
    if args.picture == "grid":
        folder, subjects, skipped = run_bests(args.source)
        return f"{folder}-grid", subjects, skipped
    subject = load_subject(args)
    if args.picture == "montage":
        return (f"{subject.name}-montage",
                [(replace(subject, config=replace(subject.config, terrain=t)), t) for t in TERRAINS], [])
    return f"{subject.name}-pose", [(subject, "")], []


def check_picture(args: ShowRequest) -> None:
    """Refuse the flags a picture has no use for (one line, before anything is rendered)."""
    check_size(args)
    kind = args.picture
    if args.duration is not None:
        raise ShowError(f"--duration is for the video: --{kind} shows the body at spawn")
    if kind == "grid" and (args.individual is not None or args.terrain or args.controller or args.params):
        raise ShowError("--grid shows each run's best robot on its run's terrain: no --individual, --terrain, "
                        "--controller or --params")
    if kind == "montage" and args.terrain:
        raise ShowError("--montage shows every terrain: no --terrain")
    if args.columns is not None and kind == "pose":
        raise ShowError("--columns is for the tiles of --montage or --grid: --pose is one picture")
    if args.columns is not None and args.columns < 1:
        raise ShowError(f"--columns must be at least 1, not {args.columns}")
    if args.format not in (None, *FORMATS):
        raise ShowError(f"--format {args.format}: choose from {', '.join(FORMATS)}")
    if args.format in ("pdf", "svg"):
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise ShowError(f"--format {args.format} needs the optional extra: pip install matplotlib") from None


def picture(args: ShowRequest, log=print) -> Picture:
    """--pose, --montage or --grid: render the bodies at spawn and write one picture file."""
    check_picture(args)
    stem, subjects, skipped = picture_subjects(args)
    backend = choose_gl_backend()
    margin = MONTAGE_MARGIN if args.picture == "montage" else FRAME_MARGIN
    images = [pose_image(subject, args.width, args.height, margin) for subject, _ in subjects]
    columns = args.columns or (MONTAGE_COLUMNS if args.picture == "montage" else grid_columns(len(images)))
    text_px = max(LABEL_MIN, LABEL_HEIGHT * args.height)
    band = label_band([label for _, label in subjects], text_px) if can_label() else 0
    image, corners = tiles(images, columns, band)
    labels = [(x, y, label) for (x, y), (_, label) in zip(corners, subjects) if label]
    os.makedirs(args.out, exist_ok=True)
    path = write_picture(os.path.join(args.out, stem), image, labels, text_px, args.format or FORMATS[0], log)
    return Picture(path, args.picture, [subject.name for subject, _ in subjects], (image.shape[1], image.shape[0]),
                   backend, skipped)


def picture_report(shown: Picture) -> list[str]:
    """The lines that say what picture() wrote."""
    lines = [f"skipped {path}: no robot yet" for path in shown.skipped]
    width, height = shown.size
    tiles = f"{len(shown.tiles)} tiles" if len(shown.tiles) > 1 else shown.tiles[0]
    return lines + [f"wrote {shown.path} (--{shown.kind}: {tiles}, {width}x{height} px, MUJOCO_GL={shown.backend})"]


if __name__ == "__main__":  # run by mistake: say what to run instead (exit 2, as for any misuse)
    import sys
    print("render.py is a module of the package, not a command: "
          "run python reproduce.py --show FILE (python reproduce.py --show FILE --help for its flags)", file=sys.stderr)
    sys.exit(2)
