"""Gait features and a rule-based gait classifier: the automatic version of the paper's hand-labelled
figure of locomotion types (rolling, swimming, walking, worm) of each run's best robot (paper: Results).

Start reading at `gait_features` (one episode, recorded through simulation.run_episode's on_period hook,
so it is the same simulation as the stored evaluation) -> `features` (a dict of a few interpretable
numbers) -> `classify` (the rules below, first match wins). `validate` compares the rules with the hand
labels of data/locomotion (robots.jsonl: how to rebuild each robot; labels.csv: labels made by eye from
strips/NAME.png before the rules were run).

    python locomotion.py --validate data/locomotion            # confusion tables: hand label × rule label
    python locomotion.py --features data/locomotion/robots.jsonl --out runs/gaits.csv   # one CSV row per robot
    python locomotion.py --strips data/locomotion              # re-render the strips (needs OpenGL)
    python locomotion.py --gather runs/quick data/one-generation-fields --out runs/robots.jsonl   # good movers

Features, over the episode after its first SETTLE_S (the drop from the spawn height); d is the direction
of the core's net planar displacement:
    analysed_s         seconds analysed                                                      s
    speed_m_s          net planar displacement of the core / analysed_s                      m/s
    core_rev           times the core turned over: winding of the world vertical seen from
                       the core about its most-wound axis (yaw-free; rocking cancels)        rev
    core_ground        share of control periods in which the core touches the ground         0..1
    ground_modules     mean number of modules (core, bricks, hinges) touching the ground     count
    contact_switch_hz  ground contacts made or broken per second, summed over modules         1/s
    elongation         body extent along d / extent across d (module centres, median)         ratio
    lateral_sway_m     RMS lateral (across d) oscillation of the modules about the core,
                       drift slower than SWAY_WINDOW removed                                  m
    fell_off           1 if the core ends below simulation.FELL_OFF_Z (left the terrain)      0/1

Rules (thresholds are the constants below; first match wins):
    other     speed_m_s < MIN_SPEED, or fell_off (no gait on the terrain)
    rolling   core_rev ≥ ROLL_REV_PER_10S per 10 s analysed (the core turns over and over)
    walking   core_ground < WALK_CORE_GROUND (the core is carried clear of the ground)
    worm      elongation ≥ WORM_ELONGATION (a long body moving along its own length)
    swimming  otherwise: the core lies on the ground and the limbs or the body push it along
Episode length: labels need episodes of at least MIN_EPISODE_S = SETTLE_S + 2 × SWAY_WINDOW = 5 s (the quick
preset's 6 s qualify; the hand labels were made on 10 s). The features average over the span after settling, and
lateral_sway_m removes a SWAY_WINDOW (2 s, longer than one 1.57 s sine period) moving mean: below two windows
(4 s analysed) a gait's cycle is seen fewer than about 2.5 times, the moving mean is most of the signal, and speed
and contact shares are dominated by the end of the settling. So `record_row` (and analysis.py --locomotion)
refuse shorter episodes instead of labelling them (`check_episode_length`).
The thresholds were set before any robot was labelled and were not changed by tuning; three feature
definitions (core_rev, SETTLE_S, fell_off) were revised after looking at the tune half of the labels
only. lateral_sway_m, ground_modules and contact_switch_hz are reported but no rule uses them: on the
tune half they added nothing to the rules (worms are already told apart by elongation; swimmers and
walkers overlap on all three).
"""
from __future__ import annotations

import os
import signal
import sys

import numeric_platform  # noqa: F401  first of the package: pins the numeric platform before numpy is loaded

import command  # noqa: E402  (loads no numpy)

if __name__ == "__main__":
    command.stop_quietly_while_starting("locomotion.py")

import argparse
import csv
import io
import json
import re
from collections import Counter
from contextlib import nullcontext
from dataclasses import dataclass, replace
from textwrap import shorten

import mujoco
import numpy as np

from command import Parser, UsageError, one_line_error
from database import StoreError
from controllers import CONTROL_PERIOD, N_PARAMS, episode_targets, n_control_calls
from evolution import Config, controller_targets
from genotype import check_tree, develop, from_json, gene_ids, parse_json, tree_body, valid_params
from simulation import CORE_SIZE, FELL_OFF_Z, Episode, Robot, compile_robot, run_episode, scene_model

### Thresholds of the rules (see the module docstring)

MIN_SPEED = 0.01  # m/s; slower than 0.1 m per 10 s is not locomotion
ROLL_REV_PER_10S = 1.0  # rev per 10 s analysed; the core turns over at least once every 10 s
WALK_CORE_GROUND = 0.25  # share of periods; a walker's core touches the ground less than a quarter of the time
WORM_ELONGATION = 2.0  # ratio; a worm's body is at least twice as long along travel as across it
LABELS = ("rolling", "swimming", "walking", "worm", "other")
SPLITS = ("tune", "held-out")  # labels.csv: the half the rules were revised on, and the half kept for the test

### Feature settings

SETTLE_S = 1.0  # s; the drop from the spawn height and the first settling are not part of the gait
ROLL_MIN_TILT = np.pi / 6  # rad; core_revolutions ignores steps where the vertical is within 30° of an axis
SWAY_WINDOW = 2.0  # s; moving mean removed from lateral offsets (longer than a 1.57 s sine period)
MIN_ANALYSED_S = 2 * SWAY_WINDOW  # s; the shortest span after settling that gets a label (module docstring)
MIN_EPISODE_S = SETTLE_S + MIN_ANALYSED_S  # s; 5 s: the shortest episode whose gait is labelled
MODULE_NAME = re.compile(r"^(core|brick\d+|hinge\d+)")  # simulation.py's geom names -> module
FEATURES = ("analysed_s", "speed_m_s", "core_rev", "core_ground", "ground_modules", "contact_switch_hz", "elongation",
            "lateral_sway_m", "fell_off")
FEATURE_COLUMNS = ("name", *FEATURES, "fitness", "failed", "rule")  # --features CSV (feature_rows)
VALIDATE_COLUMNS = (*FEATURE_COLUMNS, "hand", "split")  # DIR/features.csv of --validate


### Recording one episode

@dataclass(frozen=True)
class GaitRecord:
    """What the features are computed from: the state after every control period (n periods, M modules)."""
    duration_s: float
    modules: tuple[str, ...]  # (M,) "core", "brick<b>", "hinge<i>"
    core_R: np.ndarray  # (n, 3, 3) core orientation (columns: its axes in the world)
    core_xyz: np.ndarray  # (n, 3) m
    module_xyz: np.ndarray  # (n, M, 3) m; module centres (a hinge: its servo)
    contact: np.ndarray  # (n, M) bool; the module touches the ground (a geom of the world body)
    qpos: np.ndarray  # (n, nq) for filming


def record_gait(robot: Robot, targets: np.ndarray, duration_s: float) -> tuple[Episode, GaitRecord]:
    """run_episode with an on_period hook that keeps the core's pose, the module centres and the
    modules touching the ground after every control period."""
    model = robot.model
    names = [model.geom(g).name for g in range(model.ngeom)]
    module_of_geom = np.full(model.ngeom, -1)  # -1: terrain
    modules: list[str] = []
    for g, name in enumerate(names):
        match = MODULE_NAME.match(name) if model.geom_bodyid[g] > 0 else None
        if match:
            if match.group(1) not in modules:
                modules.append(match.group(1))
            module_of_geom[g] = modules.index(match.group(1))
    centre_geom = [names.index(m if not m.startswith("hinge") else f"{m}_servo1") for m in modules]
    ground = model.geom_bodyid == 0
    core = model.body("core").id
    rows = {"R": [], "xyz": [], "modules": [], "contact": [], "qpos": []}

    def keep(period: int, data: mujoco.MjData) -> None:
        rows["R"].append(data.xmat[core].reshape(3, 3).copy())
        rows["xyz"].append(data.xpos[core].copy())
        rows["modules"].append(data.geom_xpos[centre_geom].copy())
        touching = np.zeros(len(modules), dtype=bool)
        pairs = zip(data.contact.geom1[:data.ncon], data.contact.geom2[:data.ncon])  # (MuJoCo 2.3.7 has no .geom)
        for a, b in pairs:
            if ground[a] != ground[b]:
                touching[module_of_geom[b if ground[a] else a]] = True
        rows["contact"].append(touching)
        rows["qpos"].append(data.qpos.copy())

    episode = run_episode(robot, targets, duration_s, keep)
    n = len(rows["R"])  # fewer than the episode's periods when it went unstable
    return episode, GaitRecord(duration_s, tuple(modules), np.array(rows["R"]).reshape(n, 3, 3),
                               np.array(rows["xyz"]).reshape(n, 3),
                               np.array(rows["modules"]).reshape(n, len(modules), 3),
                               np.array(rows["contact"]).reshape(n, len(modules)),
                               np.array(rows["qpos"]).reshape(n, model.nq))


### Features (pure functions of a record)

def travel_frame(core_xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (d, n): along the core's net planar displacement and across it (z × d); +x if it stayed put."""
    step = core_xyz[-1, :2] - core_xyz[0, :2]
    d = step / np.linalg.norm(step) if np.linalg.norm(step) > 1e-9 else np.array([1.0, 0.0])
    return np.array([d[0], d[1], 0.0]), np.array([-d[1], d[0], 0.0])


def core_revolutions(core_R: np.ndarray) -> float:
    """How many times the core turned over: the world vertical seen from the core, g = Rᵀ·z (a yaw leaves
    it unchanged), winds about one of the core's axes once per revolution. Per axis, the signed angle of g
    about it is summed over the steps where g is at least ROLL_MIN_TILT from that axis (near the axis the
    angle is meaningless); rocking back and forth cancels. Returns the largest |sum| / 2π."""
    g = core_R[:, 2, :]  # (n, 3): row 2 of R = world z in core coordinates
    turns = []
    for axis in range(3):
        u, v = g[:, (axis + 1) % 3], g[:, (axis + 2) % 3]  # (n,) components across the axis
        clear = np.hypot(u, v) >= np.sin(ROLL_MIN_TILT)
        step = np.angle(np.exp(1j * np.diff(np.arctan2(v, u))))  # (n-1,) wrapped to (−π, π]
        turns.append(abs(step[clear[1:] & clear[:-1]].sum()) / (2 * np.pi))
    return float(max(turns))


def moving_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Centred moving mean along axis 0 over `window` samples (fewer at the ends; at most len(x))."""
    kernel = np.ones(min(window, len(x)))
    counts = np.convolve(np.ones(len(x)), kernel, mode="same")
    return np.apply_along_axis(lambda column: np.convolve(column, kernel, mode="same"), 0, x) / counts.reshape(
        -1, *([1] * (x.ndim - 1)))


def features(record: GaitRecord) -> dict:
    """The FEATURES of one recorded episode (see the module docstring for units)."""
    fell_off = bool(record.core_xyz[-1, 2] < FELL_OFF_Z)
    start = max(0, min(round(SETTLE_S / CONTROL_PERIOD), len(record.core_xyz) - 2))  # first period after settling
    record = replace(record, **{k: getattr(record, k)[start:] for k in ("core_R", "core_xyz", "module_xyz",
                                                                          "contact", "qpos")})
    n = len(record.core_xyz)
    span_s = (n - 1) * CONTROL_PERIOD  # s analysed
    d, across = travel_frame(record.core_xyz)
    offsets = record.module_xyz - record.core_xyz[:, None, :]  # (n, M, 3)
    along, lateral = offsets @ d, offsets @ across  # (n, M)
    extent = lambda values: values.max(axis=1) - values.min(axis=1) + CORE_SIZE  # (n,) m, modules' own size
    sway = lateral - moving_mean(lateral, max(1, round(SWAY_WINDOW / CONTROL_PERIOD)))
    switches = np.abs(np.diff(record.contact.astype(int), axis=0)).sum()
    return {
        "analysed_s": span_s,
        "speed_m_s": float(np.linalg.norm(record.core_xyz[-1, :2] - record.core_xyz[0, :2]) / span_s),
        "core_rev": core_revolutions(record.core_R),
        "core_ground": float(record.contact[:, record.modules.index("core")].mean()),
        "ground_modules": float(record.contact.sum(axis=1).mean()),
        "contact_switch_hz": float(switches / span_s),
        "elongation": float(np.median(extent(along) / extent(lateral))),
        "lateral_sway_m": float(np.sqrt(np.mean(sway ** 2))),
        "fell_off": int(fell_off),
    }


def gait_features(robot: Robot, targets: np.ndarray, duration_s: float) -> dict:
    """Features of the episode of `targets` (n_control_calls(duration_s), H) on a compiled robot."""
    return features(record_gait(robot, targets, duration_s)[1])


def check_episode_length(duration_s: float, what: str) -> None:
    """ValueError, naming `what` and the fix, unless episodes of `duration_s` are long enough to be labelled."""
    if duration_s < MIN_EPISODE_S - 1e-9:
        raise ValueError(f"{what}: episodes of {duration_s:g} s are too short for a gait label: it needs at least "
                         f"{MIN_EPISODE_S:g} s ({SETTLE_S:g} s of settling, then two {SWAY_WINDOW:g} s sway windows; "
                         f"locomotion.MIN_EPISODE_S): use runs made with --duration {MIN_EPISODE_S:g} or more")


### Rules

def classify(f: dict) -> str:
    """The gait label of a features dict: the rules of the module docstring, first match wins."""
    if f["speed_m_s"] < MIN_SPEED or f["fell_off"]:
        return "other"
    if f["core_rev"] >= ROLL_REV_PER_10S * f["analysed_s"] / 10.0:
        return "rolling"
    if f["core_ground"] < WALK_CORE_GROUND:
        return "walking"
    if f["elongation"] >= WORM_ELONGATION:
        return "worm"
    return "swimming"


### The labelled robots: one JSON object per line of robots.jsonl
# {"name", "source", "controller", "terrain", "duration", and either "genotype" (genotype.to_json as an
#  object) + "x" (3·hinges parameters, gene_ids order), or "tree" (a body tree) + "params" ((H, 3) rows in
#  hinge order) + "alternating"}; parameters in [0, 1]; "name" unique in the file and a file name (strips/NAME.png).
# read_robots checks every row before any is simulated (`check_robot`).

ROBOT_FIELDS = ("name", "controller", "terrain", "duration")  # every row's, besides its body's two
NOT_IN_NAMES = "/\\\0"  # a name is a file name (strips/NAME.png): no path separator, no NUL
PNG_START = b"\x89PNG\r\n\x1a\n"  # how every PNG file begins (render.write_png's strips)


def read_text(path: str) -> str:
    """The UTF-8 text of a file; ValueError naming the line of its first byte that is not UTF-8."""
    with open(path, "rb") as file:
        data = file.read()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        line = data.count(b"\n", 0, error.start) + 1
        raise ValueError(f"{path} line {line}: not UTF-8 text") from None


def check_name(name) -> None:
    """ValueError unless `name` can name a robot's strip, strips/NAME.png."""
    if not isinstance(name, str) or name in ("", ".", "..") or any(c in NOT_IN_NAMES for c in name):
        raise ValueError(f"name {name!r} is not a file name (a non-empty string without / or \\, not . or ..)")


def check_controller(values, hinges: int, nested: bool) -> None:
    """ValueError unless `values` are `hinges` × N_PARAMS numbers in [0, 1] (genotype.valid_params): one list
    per hinge (nested: a tree's params) or one flat list (a genotype's x)."""
    problem = None
    if not isinstance(values, list):
        problem = f"got {shorten(json.dumps(values), 60)}"
    elif len(values) != (hinges if nested else hinges * N_PARAMS):
        problem = f"got a list of {len(values)}"
    else:
        groups = values if nested else [values[k:k + N_PARAMS] for k in range(0, len(values), N_PARAMS)]
        bad = [k for k, group in enumerate(groups) if not (isinstance(group, list) and valid_params(group))]
        if bad:
            problem = f"hinge {bad[0]} has {shorten(json.dumps(groups[bad[0]]), 60)}"
    if problem:
        layout = f"a list of {N_PARAMS} per hinge" if nested else "one flat list, gene_ids order"
        raise ValueError(f"expected {hinges} hinges × {N_PARAMS} numbers in [0, 1] ({layout}), {problem}")


def check_robot(row) -> None:
    """ValueError naming the field unless `row` is a robots.jsonl row (the format above) that `record_row` can
    simulate and label."""
    if not isinstance(row, dict):
        raise ValueError("not a JSON object")
    body = ("genotype", "x") if "genotype" in row else ("tree", "params")
    missing = [key for key in (*ROBOT_FIELDS, *body) if key not in row]
    if missing:
        raise ValueError(f"no field {', '.join(missing)} (a row has {', '.join(ROBOT_FIELDS)}, and genotype + x "
                         f"or tree + params)")
    check_name(row["name"])
    duration = row["duration"]
    if not isinstance(duration, (int, float)) or isinstance(duration, bool):
        raise ValueError(f"duration {duration!r} is not a number of seconds")
    try:
        Config(controller=row["controller"], terrain=row["terrain"], duration=float(duration))
    except ValueError as error:  # worded for its flags: "--duration must be ..." names the field here
        raise ValueError(str(error).removeprefix("--")) from None
    check_episode_length(float(duration), row["name"])
    if "genotype" in row:
        genotype = from_json(json.dumps(row["genotype"]))  # ValueError "genotype: ..."
        hinges, nested = len(gene_ids(genotype)), False
    else:
        check_tree(row["tree"])  # ValueError "body tree: ..."
        hinges, nested = len(tree_body(row["tree"]).hinges), True
        if not isinstance(row.get("alternating", False), bool):
            raise ValueError(f"alternating {row['alternating']!r} is not true or false")
    try:
        check_controller(row[body[1]], hinges, nested)
    except ValueError as error:
        raise ValueError(f"{body[1]}: {error}") from None


def robot_inputs(row: dict) -> tuple[dict, np.ndarray, Config]:
    """(body tree, targets, config) of a robots.jsonl row: the targets every learning evaluation uses."""
    config = Config(controller=row["controller"], terrain=row["terrain"], duration=float(row["duration"]))
    if "genotype" in row:
        genotype = from_json(json.dumps(row["genotype"]))
        body = develop(genotype)
        return body.tree, controller_targets(genotype, body, np.array(row["x"], dtype=float), config), config
    body = tree_body(row["tree"])
    params = np.array(row["params"], dtype=float).reshape(len(body.hinges), 3)
    targets = episode_targets(config.controller, params, body, bool(row.get("alternating", False)),
                              n_control_calls(config.duration))
    return row["tree"], targets, config


def record_row(row: dict) -> tuple[Episode, GaitRecord]:
    """The episode of a robots.jsonl row, recorded for its features; ValueError for one too short to label."""
    check_episode_length(float(row["duration"]), row["name"])
    tree, targets, config = robot_inputs(row)
    return record_gait(compile_robot(tree, config.terrain, config.physics), targets, config.duration)


def read_robots(path: str) -> list[dict]:
    """The rows of a robots.jsonl file, each checked by `check_robot`, names unique: ValueError naming the file
    and line (and the field) of the first bad row."""
    robots, lines = [], {}
    for number, line in enumerate(io.StringIO(read_text(path), newline=None), 1):
        if not line.strip():
            continue
        where = f"{path} line {number}"
        row = parse_json(line, where)  # ValueError "PATH line N: not valid JSON (...)"
        try:
            check_robot(row)
        except ValueError as error:
            raise ValueError(f"{where}: {error}") from None
        if row["name"] in lines:
            raise ValueError(f"{where}: name {row['name']!r} is already on line {lines[row['name']]}")
        lines[row["name"]] = number
        robots.append(row)
    if not robots:
        raise ValueError(f"{path} holds no robot")
    return robots


def stored_row(path: str, individual: int, name: str) -> dict:
    """A robots.jsonl row for an individual of a results file, with its best own controller (as render.py
    replays it)."""
    from database import ResultsStore
    from evolution import best_controller, load_individual
    from genotype import to_json
    with ResultsStore.open(path) as store:
        config, stored = store.config(), load_individual(store, individual)
    x = best_controller(stored)
    return {"name": name, "source": f"{os.path.basename(path)} id {individual} (fitness {stored.fitness:.3f})",
            "controller": config["controller"], "terrain": config["terrain"], "duration": config["duration"],
            "genotype": json.loads(to_json(stored.genotype)), "x": [float(v) for v in x]}


### Gathering good movers (the validation set: data/locomotion/robots.jsonl)

TOP_SHARE = 0.25  # a source's robots whose fitness is in its top quarter are gathered
LEARNED_ARMS = ("parent", "none", "inherit", "reevaluate")  # a one-generation study's learned searches


def top_quarter(candidates: list[tuple[float, dict]]) -> list[dict]:
    """The rows whose fitness is positive and at least the (1 - TOP_SHARE) quantile of all the candidates'
    (linear), in the candidates' order."""
    if not candidates:
        return []
    threshold = float(np.quantile([fitness for fitness, _ in candidates], 1 - TOP_SHARE))
    return [row for fitness, row in candidates if fitness > 0 and fitness >= threshold]


def run_movers(path: str) -> list[dict]:
    """The top quarter of a results file's robots (every individual born), each with its best own controller."""
    from database import ResultsStore
    with ResultsStore.open(path) as store:
        fitness = {i: store.individual(i)["fitness"] for i in store.individual_ids()}
    run = os.path.basename(path).removesuffix(".sqlite")
    return top_quarter([(f, stored_row(path, i, f"{run}-id{i}")) for i, f in sorted(fitness.items())])


def study_movers(path: str) -> list[dict]:
    """The top quarter of a one-generation study's bodies (pool bodies and offspring), each with its best learned
    search (of LEARNED_ARMS; the earliest arm among equals) and that search's best own sample."""
    from database import OneGenerationStore
    from evolution import stored_config
    from vocabulary import INHERITED
    with OneGenerationStore.open(path) as store:
        config = stored_config(store.config())
        best: dict[tuple[bool, int], dict] = {}
        for robot in store.robots():
            key = (robot["learner"] != "parent", robot["body"])
            if robot["learner"] in LEARNED_ARMS and robot["hinges"] and (
                    key not in best or robot["fitness"] > best[key]["fitness"]):
                best[key] = robot
        candidates = []
        for (offspring, body), robot in sorted(best.items()):
            own = [s for s in store.samples(body, robot["learner"]) if s["kind"] != INHERITED]
            x = max(own, key=lambda s: (s["fitness"], -s["idx"]))["params"]
            name = f"onegen-{'offspring' if offspring else 'pool'}{body}-{robot['learner']}"
            candidates.append((robot["fitness"], {
                "name": name, "source": f"{os.path.basename(path)} {name} (fitness {robot['fitness']:.3f})",
                "controller": config.controller, "terrain": config.terrain, "duration": config.duration,
                "genotype": json.loads(robot["genotype"]), "x": x}))
    return top_quarter(candidates)


def gather(paths: list[str]) -> list[dict]:
    """robots.jsonl rows of the good movers of every results file and one-generation study file named (folders,
    files or quoted globs): each source's top quarter (top_quarter), each episode once (an offspring whose
    mutation changed nothing its body or controller uses repeats its parent's episode)."""
    from database import one_generation_files, results_files
    rows = [row for path in results_files(paths) for row in run_movers(path)]
    rows += [row for path in one_generation_files(paths) for row in study_movers(path)]
    seen, once = set(), []
    for row in rows:
        tree, targets, config = robot_inputs(row)  # the episode: body, every actuator target, terrain, length
        episode = (json.dumps(tree), targets.tobytes(), config.terrain, config.duration)
        if episode not in seen:
            seen.add(episode)
            once.append(row)
    return once


def feature_rows(robots: list[dict], log=None) -> list[dict]:
    """One CSV row per robot: its name, features, fitness and the rule label."""
    rows = []
    for i, row in enumerate(robots):
        episode, record = record_row(row)
        f = features(record)
        rows.append({"name": row["name"], **{k: round(v, 6) for k, v in f.items()},
                     "fitness": round(episode.fitness, 6), "failed": int(episode.failed), "rule": classify(f)})
        if log:
            log(f"{i + 1}/{len(robots)} {row['name']}: {rows[-1]['rule']}")
    return rows


def write_csv(path: str | None, rows: list[dict], columns: tuple[str, ...]) -> None:
    """`rows` as CSV with the header `columns` to `path` (None: stdout)."""
    with open(path, "w", newline="") if path else nullcontext(sys.stdout) as file:
        writer = csv.DictWriter(file, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)


def check_output(path: str, inputs: list[str], starts: tuple[bytes, ...], kind: str) -> None:
    """UsageError, before any work, unless writing `path` loses nothing: it is none of `inputs`, and it is new
    or a file that begins with one of `starts` (`kind`, a previous output of this command: rerunning replaces
    it)."""
    if not os.path.lexists(path):
        return
    if os.path.exists(path) and any(os.path.exists(i) and os.path.samefile(path, i) for i in inputs):
        raise UsageError(f"{path} is an input of this command: not overwriting it")
    if not os.path.isfile(path):
        raise UsageError(f"{path} exists and is not a file: not overwriting it")
    with open(path, "rb") as file:
        head = file.read(max(len(start) for start in starts))
    if not any(head.startswith(start) for start in starts):
        raise UsageError(f"{path} exists and is not {kind}: not overwriting it (move it away first)")


def csv_starts(columns: tuple[str, ...]) -> tuple[bytes, ...]:
    """How a CSV that write_csv wrote with `columns` begins (its header line, as written or saved with \\n)."""
    header = ",".join(columns).encode()
    return header + b"\r\n", header + b"\n"


### Strips of frames to label by eye

STRIP_FRAMES = 8  # frames per row
FRAME_PX = 120  # px; each frame is square
CYCLE_START, CYCLE_STEP = 0.5, 0.2  # row 2 starts at this share of the episode, frames this many s apart
MARKERS = ('<geom name="mark_top" type="box" size="0.03 0.03 0.004" pos="0 0 0.0445" rgba="0.1 0.1 0.1 1" '
           'contype="0" conaffinity="0" group="2"/>'
           '<geom name="mark_front" type="box" size="0.03 0.004 0.03" pos="0 -0.0445 0" rgba="0.9 0.1 0.9 1" '
           'contype="0" conaffinity="0" group="2"/>')  # visual only: a dark top face and a magenta face toward
# the direction of travel (the core's right face, SPEC §3)
SIDE, TOP = (180.0, -15.0), (180.0, -89.0)  # (azimuth, elevation) deg; side: world +y (the fitness direction) to the right


def strip_path(folder: str, name: str) -> str:
    """FOLDER/strips/NAME.png: the strip of robot NAME (a file name: read_robots checks it)."""
    return os.path.join(folder, "strips", f"{name}.png")


def orientation_trace(record: GaitRecord, width: int, height: int) -> np.ndarray:
    """(height, width, 3) band: over the whole episode (left to right), the height of the core's top (yellow)
    and of its magenta face (magenta) as the world sees their direction: +1 at the band's top edge (pointing
    up), -1 at its bottom (pointing down), a grey line at 0. A body rolling over makes the curves swing from
    edge to edge again and again; one that rocks keeps them near where they started."""
    band = np.full((height, width, 3), 40, dtype=np.uint8)
    band[height // 2] = 90
    columns = np.linspace(0, width - 1, len(record.core_R)).round().astype(int)
    for axis, sign, colour in ((2, 1.0, (230, 200, 40)), (1, -1.0, (230, 30, 230))):  # top: +z, magenta face: -y
        rows = ((1 - sign * record.core_R[:, 2, axis]) / 2 * (height - 1)).round().astype(int)
        for k in range(len(columns)):
            low, high = sorted((rows[k], rows[max(k - 1, 0)]))
            band[low:high + 1, columns[k]] = colour
    return band


def strip(tree: dict, config: Config, record: GaitRecord, frames: int = STRIP_FRAMES,
          px: int = FRAME_PX) -> np.ndarray:
    """(3·px + px/2, frames·px, 3) image of an episode, three rows of `frames` frames and a trace: (1) from the
    side by a fixed camera that sees the whole path, moments spread over the episode; (2) from the side, close,
    following the robot over CYCLE_STEP-spaced moments from mid-episode (about one sine period); (3) from above,
    following the robot, moments as in row 1; (4) orientation_trace, over the whole episode. The core (yellow)
    has a dark top and a magenta face toward the direction of travel."""
    import xml.etree.ElementTree as ET
    from render import open_renderer, scene_mjcf, struct_array
    mjcf = ET.fromstring(scene_mjcf(tree, config.terrain, config.physics, px, px))
    core = next(b for b in mjcf.iter("body") if b.get("name") == "core")
    core.extend(ET.fromstring(f"<body>{MARKERS}</body>"))
    model = scene_model(ET.tostring(mjcf, encoding="unicode"), config.terrain)
    data = mujoco.MjData(model)
    reach = np.linalg.norm(record.module_xyz - record.core_xyz[:, None, :], axis=2).max()  # m
    n = len(record.qpos)
    spread = np.linspace(0, n - 1, frames).round().astype(int)
    cycle = np.minimum(round(CYCLE_START * n) + np.arange(frames) * round(CYCLE_STEP / CONTROL_PERIOD), n - 1)
    path = record.core_xyz
    fixed = mujoco.MjvCamera()
    struct_array(fixed.lookat)[:] = (path.min(axis=0) + path.max(axis=0)) / 2
    fixed.distance = 0.6 + 1.6 * reach + 1.2 * np.ptp(path[:, :2], axis=0).max()  # m: the whole path in view
    following = mujoco.MjvCamera()  # looks at the core in every frame (MuJoCo's tracking camera lags behind a
    following.distance = 0.4 + 1.6 * reach  # robot that moves far between frames); m: the whole body in view
    image = np.zeros((3 * px + px // 2, frames * px, 3), dtype=np.uint8)
    image[3 * px:] = orientation_trace(record, frames * px, px // 2)
    with open_renderer(model, px, px) as renderer:
        for row, (camera, view, picks) in enumerate(((fixed, SIDE, spread), (following, SIDE, cycle),
                                                      (following, TOP, spread))):
            camera.azimuth, camera.elevation = view
            for column, k in enumerate(picks):
                if camera is following:
                    struct_array(following.lookat)[:] = record.core_xyz[k]
                data.qpos[:] = record.qpos[k]
                mujoco.mj_forward(model, data)
                renderer.update_scene(data, camera)
                image[row * px:(row + 1) * px, column * px:(column + 1) * px] = renderer.render()
    return image


### Validation against hand labels (data/locomotion: robots.jsonl, labels.csv, strips/)

LABEL_COLUMNS = ("name", "label", "split")  # labels.csv's, besides notes


def read_labels(path: str) -> dict[str, dict]:
    """name -> {"label", "split", "notes"} of labels.csv: ValueError naming the file and line of a label not in
    LABELS, a split not in SPLITS, or a name labelled twice."""
    reader = csv.DictReader(io.StringIO(read_text(path), newline=""))
    missing = [column for column in LABEL_COLUMNS if column not in (reader.fieldnames or ())]
    if missing:
        raise ValueError(f"{path} line 1: no column {', '.join(missing)} (the header is name,label,split,notes)")
    labels, lines = {}, {}
    for row in reader:
        where, name = f"{path} line {reader.line_num}", row["name"]
        if row["label"] not in LABELS:
            raise ValueError(f"{where}: {name}: label {row['label']!r} is not one of {', '.join(LABELS)}")
        if row["split"] not in SPLITS:
            raise ValueError(f"{where}: {name}: split {row['split']!r} is not one of {', '.join(SPLITS)}")
        if name in lines:
            raise ValueError(f"{where}: {name} is labelled already on line {lines[name]}")
        labels[name], lines[name] = row, reader.line_num
    return labels


def confusion(pairs: list[tuple[str, str]]) -> str:
    """Markdown table of (hand label, rule label) pairs: rows hand, columns rule; agreement below."""
    counts = Counter(pairs)
    lines = ["| hand \\ rule | " + " | ".join(LABELS) + " | total |", "|---" * (len(LABELS) + 2) + "|"]
    for hand in LABELS:
        row = [counts[(hand, rule)] for rule in LABELS]
        lines.append(f"| {hand} | " + " | ".join(str(c) for c in row) + f" | {sum(row)} |")
    agree = sum(counts[(label, label)] for label in LABELS)
    lines.append(f"\nagreement {agree}/{len(pairs)}" + (f" = {agree / len(pairs):.0%}" if pairs else ""))
    return "\n".join(lines)


def validate(folder: str, log=None) -> tuple[list[dict], str]:
    """Simulate every robot of FOLDER/robots.jsonl, classify it and compare with FOLDER/labels.csv:
    (feature rows with the hand label and split added, Markdown confusion tables: all, tune, held-out)."""
    robots, labels = read_robots(os.path.join(folder, "robots.jsonl")), read_labels(os.path.join(folder, "labels.csv"))
    missing = [row["name"] for row in robots if row["name"] not in labels]
    if missing:
        raise ValueError(f"{folder}/labels.csv has no label for {', '.join(missing)}")
    rows = [{**row, "hand": labels[row["name"]]["label"], "split": labels[row["name"]]["split"]}
            for row in feature_rows(robots, log)]
    tables = []
    for title, chosen in (("all", rows), *((split, [r for r in rows if r["split"] == split]) for split in SPLITS)):
        tables.append(f"### {title} ({len(chosen)} robots)\n\n" + confusion([(r["hand"], r["rule"]) for r in chosen]))
    return rows, "\n\n".join(tables)


### Command line

def parser() -> Parser:
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False)
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--validate", metavar="DIR", help="robots.jsonl + labels.csv in DIR: features, rule labels "
                      "and the confusion tables (writes DIR/features.csv)")
    mode.add_argument("--features", metavar="ROBOTS", help="a robots.jsonl file: one CSV row of features per robot")
    mode.add_argument("--strips", metavar="DIR", help="render DIR/strips/NAME.png for every robot of "
                      "DIR/robots.jsonl (needs OpenGL: MUJOCO_GL=egl or osmesa)")
    mode.add_argument("--gather", nargs="+", metavar="DIR_OR_GLOB", help="results and one-generation study files: "
                      "a robots.jsonl row for each robot in the top quarter of its file's (written to --out)")
    p.add_argument("--out", metavar="FILE", help="--features: the CSV (default: stdout); --gather: the robots.jsonl "
                   "(default: stdout); not an input, nor an existing file other than an earlier one of its kind")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        args = parser().parse_args(sys.argv[1:] if argv is None else argv)
        if args.out and not (args.features or args.gather):
            raise UsageError("--out is for --features and --gather (--validate writes DIR/features.csv, --strips "
                             "DIR/strips/)")
        log = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
        mode = next(name for name in ("validate", "features", "strips", "gather") if getattr(args, name))
        {"validate": validate_main, "features": features_main, "strips": strips_main, "gather": gather_main}[mode](
            args, log)
        command.simulator_notice()  # after the work: a refusal stays one line
        return 0
    except KeyError as error:
        return one_line_error("locomotion.py", UsageError(f"a robot or label row has no field {error}"))
    except (UsageError, StoreError, OSError, ValueError) as error:  # json.JSONDecodeError is a ValueError
        return one_line_error("locomotion.py", error)


def validate_main(args, log) -> None:
    out = os.path.join(args.validate, "features.csv")
    check_output(out, [os.path.join(args.validate, name) for name in ("robots.jsonl", "labels.csv")],
                 csv_starts(VALIDATE_COLUMNS), "a features.csv of --validate")
    rows, tables = validate(args.validate, log)
    write_csv(out, rows, VALIDATE_COLUMNS)
    print(tables)


def checked_out(args, inputs: list[str], starts: tuple[bytes, ...], kind: str) -> None:
    """--out, refused before any work if it is an input, in no folder, or another kind of file."""
    if args.out:
        check_output(args.out, inputs, starts, kind)
        if not os.path.isdir(os.path.dirname(args.out) or "."):
            raise UsageError(f"--out {args.out}: no such folder")


def features_main(args, log) -> None:
    checked_out(args, [args.features], csv_starts(FEATURE_COLUMNS), "a CSV of --features")
    write_csv(args.out, feature_rows(read_robots(args.features), log), FEATURE_COLUMNS)


def gather_main(args, log) -> None:
    checked_out(args, [], (b'{"name": ',), "a robots.jsonl of --gather")
    rows = gather(args.gather)
    if not rows:
        raise UsageError(f"no robot to gather in {' '.join(args.gather)}")
    text = "".join(json.dumps(row) + "\n" for row in rows)
    if args.out:
        with open(args.out, "w") as file:
            file.write(text)
    else:
        sys.stdout.write(text)
    if log:
        log(f"gathered {len(rows)} robots")


def strips_main(args, log) -> None:
    from render import ShowError, choose_gl_backend, write_png
    robots_path = os.path.join(args.strips, "robots.jsonl")
    robots = read_robots(robots_path)
    for row in robots:
        check_output(strip_path(args.strips, row["name"]), [robots_path], (PNG_START,), "a PNG")
    try:
        choose_gl_backend()  # before the first context: MUJOCO_GL unset and no display picks egl or osmesa
        os.makedirs(os.path.join(args.strips, "strips"), exist_ok=True)
        for row in robots:
            tree, _, config = robot_inputs(row)
            _, record = record_row(row)
            write_png(strip_path(args.strips, row["name"]), strip(tree, config, record))
            if log:
                log(f"strips/{row['name']}.png")
    except ShowError as error:
        raise UsageError(str(error)) from None


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.default_int_handler)  # loaded: a Ctrl-C is main's to report
    sys.exit(main())
