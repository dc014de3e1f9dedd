"""Every test of the package, in one file: oracle tests (the robot model against Revolve2's compiled
model, the GP against a naive dense implementation, statistics against known values), exact
regressions (same seed, same results; a resumed run equals an uninterrupted one; results do not
depend on the number of workers) and smoke tests (tiny configurations end to end).

    python -m pytest test_all.py              # everything (about 13 minutes on 2 cores)
    python -m pytest test_all.py -m "not slow"  # the fast part while iterating

Sections follow the modules, foundations first, each module's tests in one place under headings
`### module.py: what` (`### package: ...` and `### helpers: ...` for the first two), in this order:
the package's layout (imports, SQL, doctests); helpers used by the tests of several modules;
numeric_platform; genotype; controllers; terrains; simulation (the robot model against Revolve2,
episodes, the control schedule); gp (with the acquisition settings); evolution (a run's invariants,
the pinned digest, selection, resume); execution (workers, Dask, stop signals, the grid on one
pool); database (nothing lost: creation, hot journals, damaged files, one writer, versions, the
studies' reasons); studies (with the one-generation study); analysis (statistics, tables, figures,
bad input); locomotion; render; bench; reproduce and command (bad input, Ctrl-C while starting,
every documented command).
"""
import numeric_platform  # noqa: F401  first: pins the numeric platform before numpy is loaded
import reproduce  # noqa: E402

import ast
import contextlib
import csv
import dataclasses
import uuid
import doctest
import glob
import hashlib
import importlib.util
import io
import itertools
import json
import math
import multiprocessing
import os
import pathlib
import platform
import re
import shlex
import shutil
import signal
import sqlite3
import struct
import subprocess
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import replace
from functools import lru_cache

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import minimize
from scipy.spatial.distance import cdist
from scipy.spatial.transform import Rotation
from scipy.stats import mannwhitneyu, wilcoxon
from scipy.stats import rankdata as scipy_rankdata

import analysis
import bench
import database
import evolution
import execution
import genotype
import gp
import locomotion
import render
import simulation
import studies
import terrains
import vocabulary
from analysis import a12, holm, magnitude, mann_whitney, stars
from bench import episode_summary, read_rows
from controllers import (CONTROL_PERIOD, JOINT_LIMIT, PHYSICS, cpg_pairs, cpg_states,
    cpg_targets, cpg_weights, episode_targets, hinge_params, n_control_calls, sine_targets)
from database import ResultsStore
from evolution import Config, INHERITED, body_evaluator, config_json, learn, load_individual, stream
from genotype import (Genotype, MAX_EDITS, MAX_MODULES, Node, child_frame, develop,
    from_json, gene_ids,
    genotype_size, module_poses, mutate, params_of, params_vector, random_genotype, random_walk_add,
    remove_node, to_json, top_down_distance, tree_edit_distance)
from simulation import (CORE_SIZE, Robot, compile_robot, judge, revolve2_aabb_z,
                        revolve2_number, run_episode)
from terrains import TERRAINS, terrain

HERE = os.path.dirname(os.path.abspath(__file__))


### package: one direction of imports, SQL only in database.py, doctests that run

MODULES = sorted(p.stem for p in pathlib.Path(HERE).glob("*.py") if p.stem != "test_all")
# SQL as this package writes it: upper-case keywords
SQL = re.compile(r"\b(SELECT\b.*\bFROM|INSERT\s+(OR\s+\w+\s+)?INTO|CREATE\s+TABLE|"
                 r"UPDATE\s+\w+\s+SET|DELETE\s+FROM|PRAGMA\s+\w+)\b")


def local_imports(module: str) -> set[str]:
    """The package's modules that `module` imports anywhere in its source (function bodies
    included)."""
    tree = ast.parse(pathlib.Path(HERE, f"{module}.py").read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names & set(MODULES)


def test_the_tests_lines_fit_in_100_characters():
    lines = pathlib.Path(__file__).read_text().splitlines()
    long = [n for n, line in enumerate(lines, 1) if len(line) > 100]
    assert not long, f"lines over 100 characters: {long[:10]}"


def test_the_experiments_loop_is_plain_code_without_a_coroutine():
    """evolution.py's run reads top to bottom: no yield (execution.py has a grid's runs take
    turns)."""
    tree = ast.parse(pathlib.Path(HERE, "evolution.py").read_text())
    yields = [node.lineno for node in ast.walk(tree)
              if isinstance(node, (ast.Yield, ast.YieldFrom))]
    assert not yields, f"evolution.py yields at lines {yields}"


def test_no_import_circles():
    graph = {m: local_imports(m) for m in MODULES}
    done, path = set(), []

    def visit(m):
        assert m not in path, f"import circle: {' -> '.join(path[path.index(m):] + [m])}"
        if m in done:
            return
        path.append(m)
        for n in sorted(graph[m]):
            visit(n)
        path.pop()
        done.add(m)
    for m in MODULES:
        visit(m)
    # the one command line; everything else a library
    assert [m for m in MODULES if "reproduce" in graph[m]] == []
    # the experiment does not know where its robots learn
    assert "execution" not in graph["evolution"]
    # the body plan lives in genotype.py; simulation builds on it
    assert "simulation" not in graph["genotype"]


def test_reading_results_loads_no_mujoco():
    """analysis.py reads results, and the command face serves every entry point, without MuJoCo
    (only --locomotion simulates); the experiment's module loads it only where a body is
    simulated."""
    loaded = subprocess.run([sys.executable, "-c",
                             "import sys, numeric_platform, analysis, command, evolution, "
                             "studies; print(sorted({'mujoco', 'simulation', 'reproduce'} & "
                             "set(sys.modules)))"],
                            cwd=HERE, capture_output=True, text=True, check=True).stdout
    assert loaded.strip() == "[]"


def test_no_sql_outside_database():
    assert (SQL.search('db.execute("SELECT id FROM individuals")')
            and SQL.search("INSERT OR REPLACE INTO meta"))
    for module in MODULES:
        source = pathlib.Path(HERE, f"{module}.py").read_text()
        strings = [node.value for node in ast.walk(ast.parse(source))
                   if isinstance(node, ast.Constant) and isinstance(node.value, str)]
        with_sql = [text for text in strings if SQL.search(text)]
        imports_sqlite = re.search(r"^\s*(import|from)\s+sqlite3\b", source, re.MULTILINE)
        if module == "database":
            assert with_sql and imports_sqlite
        else:
            assert not imports_sqlite and not with_sql, f"SQL in {module}.py: {with_sql[:1]}"


def test_readme_map_of_spec_rules_names_what_exists():
    """README's "Where each rule of SPEC.md lives": every `module.name` in it exists, and every
    section of SPEC.md that states a rule (§1-§11) has a row."""
    readme = pathlib.Path(HERE, "README.md").read_text()
    table = readme.split("**Where each rule of SPEC.md lives**")[1].split("\n\n")[1]
    names = re.findall(r"`(\w+)\.(\w+(?:\.\w+)*)`", table)
    assert len(names) > 50
    for module, name in names:
        if name == "py":
            continue
        assert module in MODULES, module
        obj = importlib.import_module(module)
        for part in name.split("."):
            assert hasattr(obj, part), f"README's map names {module}.{name}, which does not exist"
            obj = getattr(obj, part)
    assert {int(n) for n in re.findall(r"^\| §(\d+) \|", table, re.MULTILINE)} == set(range(1, 12))


@pytest.mark.parametrize("module", MODULES)
def test_doctests_pass(module):
    result = doctest.testmod(importlib.import_module(module),
                             optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
    if module in ("controllers", "terrains"):  # the modules whose docstrings carry examples
        assert result.attempted > 0


### helpers: the data folder, tiny runs and their files, one-line errors (several modules' tests)

DATA = pathlib.Path(__file__).with_name("data")
PENGUIN = json.loads((DATA / "penguin.json").read_text())


TINY = ["--population", "4", "--offspring", "2", "--generations", "2", "--budget", "6",
        "--duration", "1.0", "--quiet"]


REAL_SIMULATOR_NOTICE = numeric_platform.simulator_notice


@pytest.fixture(autouse=True)
def without_the_simulator_notice(monkeypatch):
    """Under another MuJoCo than the authors' every command prints one more line, the simulator
    notice: the tests of the other lines run without it (in this process);
    test_every_command_says_... checks it."""
    monkeypatch.setattr(numeric_platform, "simulator_notice", lambda: None)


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


def read_csv(path):
    with open(path, newline="") as file:
        rows = list(csv.reader(file))
    return rows[0], [dict(zip(rows[0], row)) for row in rows[1:]]


REPRODUCE = [sys.executable, os.path.join(HERE, "reproduce.py")]
RUN_NAME = "sine-flat-{}-run00.sqlite"  # TINY's file of a method


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    """Complete TINY runs of methods none and inherit: (folder, {method: deterministic dump})."""
    folder = tmp_path_factory.mktemp("tiny")
    run_tiny(folder, "--method", "none,inherit")
    return folder, {m: dump(folder / RUN_NAME.format(m)) for m in ("none", "inherit")}


def assert_one_line(err: str, *words: str) -> None:
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for word in words:
        assert word in err, (word, err)


### numeric_platform.py: same seed, same numbers on every machine

# None: pinnable here
CPU_RUNS = numeric_platform.pinnable(platform.machine(), numeric_platform.cpu_flags())
needs_pinnable = pytest.mark.skipif(CPU_RUNS is not None,
                                    reason=f"this machine is not pinnable: {CPU_RUNS}")

# The digest of a tiny whole run of every controller and method. Any change of the EA, the random
# streams, the genotype's operators, the learner or the physics changes it: that is its purpose.
# When a change of results is intended, recompute it (run this test: it prints the new digest on
# failure), paste it here, and say in the commit message what changed and why. One digest per
# supported MuJoCo: the authors' 2.3.7 (Python up to 3.11) and the current one (requirements.txt).
PINNED_DIGESTS = {"2.3.7": "6b0dcaabca01db5b22afbc1bbcea46b3bd24e17b4613c28392325ed3a32bbe39",
                  "4.0.1": "3ba5351fbba24e871b6921323be79eae300ea4e10d32ddd1aa3bb12d8dcd456b"}
PINNED_DIGEST = PINNED_DIGESTS.get(mujoco.__version__)
needs_pinned_mujoco = pytest.mark.skipif(PINNED_DIGEST is None,
                                         reason=f"no digest is pinned for MuJoCo "
                                         f"{mujoco.__version__}: requirements.txt names the "
                                         f"supported ones")
V3_FLAGS = set(numeric_platform.LEVEL_FLAGS) | {"sse4_2", "popcnt"}
# what a user or another CPU could make the kernels be, each in a fresh process; every kernel and
# every dispatch limit appears in one of them (two forced at once where they can be: fewer whole
# runs)
FORCED = {
    "OpenBLAS Prescott kernels, numpy dispatch at SSE4.2": {
        "OPENBLAS_CORETYPE": "Prescott",
        "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"},
    "OpenBLAS Sandybridge kernels": {"OPENBLAS_CORETYPE": "Sandybridge"},
}
FORCED_AVX512 = {  # only where the CPU runs AVX-512
    "OpenBLAS SkylakeX kernels, numpy dispatch up to AVX-512, 2 BLAS threads": {
        "OPENBLAS_CORETYPE": "SkylakeX", "NPY_ENABLE_CPU_FEATURES": "X86_V3 X86_V4",
        "OPENBLAS_NUM_THREADS": "2"},
}


def test_the_pin_follows_the_cpu_and_the_switch():
    assert numeric_platform.pinnable("x86_64", V3_FLAGS) is None
    assert "lacks avx2, fma" in numeric_platform.pinnable("x86_64", V3_FLAGS - {"avx2", "fma"})
    assert "aarch64" in numeric_platform.pinnable("aarch64", None)
    assert "does not say" in numeric_platform.pinnable("AMD64", None)
    environ = {"NPY_DISABLE_CPU_FEATURES": "X86_V4", "OPENBLAS_CORETYPE": "Sandybridge",
               "OPENBLAS_NUM_THREADS": "4"}
    assert numeric_platform.pin(environ, "x86_64", V3_FLAGS) is None
    # a user's thread count stays; the kernels are pinned
    assert environ == {**numeric_platform.PINNED_ENVIRONMENT, "OPENBLAS_NUM_THREADS": "4",
                       "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    for environ, machine, flags, reason in [({}, "x86_64", V3_FLAGS - {"avx2"}, "lacks avx2"),
                                            ({"NUMERIC_PLATFORM": "native"}, "x86_64",
                                             V3_FLAGS, "native"),
                                            ({}, "arm64", None, "arm64")]:
        assert reason in numeric_platform.pin(environ, machine, flags)
        # below the level: nothing forced
        assert not set(numeric_platform.PINNED_ENVIRONMENT) & set(environ)
    unpinned = {"cpu": "x86_64", "numpy_simd": "X86_V4", "numpy_blas": "OpenBLAS 0.3.31 SkylakeX",
                "scipy_blas": "OpenBLAS 0.3.30 Haswell", "libc": "glibc 2.36"}
    assert not numeric_platform.pinned(unpinned)
    assert numeric_platform.pinned({**unpinned, "numpy_simd": "X86_V3",
                                    "numpy_blas": "OpenBLAS 0.3.31 Haswell"})


@needs_pinnable
def test_this_process_and_its_pool_workers_compute_on_the_pinned_platform():
    here = numeric_platform.describe()
    assert numeric_platform.pinned(here) and numeric_platform.warning() is None, here
    with execution.executor_for(2) as pool:
        assert [pool.executor.submit(numeric_platform.describe).result()
                for _ in range(2)] == [here, here]
    assert reproduce.versions().items() >= here.items()  # recorded in every results file
    with pytest.raises(ValueError,
                       match="numpy_blas OpenBLAS 0.3.31 SkylakeX.*OPENBLAS_CORETYPE=Haswell"):
        numeric_platform.check_same("the Dask worker tcp://w",
                                    {**here, "numpy_blas": "OpenBLAS 0.3.31 SkylakeX"})


def forced_run(settings: dict[str, str], script: str, *argv: str) -> str:
    """The last line `script` prints, run with `argv` in a fresh process started with `settings` in
    its environment."""
    result = subprocess.run([sys.executable, "-c",
                             f"import sys; sys.path.insert(0, {HERE!r})\n{script}", *argv],
                            capture_output=True, text=True, cwd=HERE,
                            env={**os.environ, **settings})
    assert result.returncode == 0, result.stderr
    return result.stdout.splitlines()[-1]


def forced_variants() -> dict[str, dict[str, str]]:
    return {**FORCED, **(FORCED_AVX512 if "avx512f" in numeric_platform.cpu_flags() else {})}


@needs_pinnable
def test_the_pin_holds_under_every_forced_kernel_and_dispatch():
    """A fresh process started with each forced setting still computes on the pinned platform."""
    pinned = numeric_platform.describe()
    script = ("import json, numeric_platform; print(json.dumps(numeric_platform.describe(), "
              "separators=(',', ':')))")
    with ThreadPoolExecutor(2) as threads:  # two processes at a time: the machine's two cores
        described = dict(zip(forced_variants(),
                             threads.map(lambda settings: forced_run(settings, script),
                                           forced_variants().values())))
    assert ({name: json.loads(d) for name, d in described.items()}
            == {name: pinned for name in described})


@pytest.mark.slow
@needs_pinnable
@needs_pinned_mujoco
def test_the_pinned_digest_is_the_same_under_every_forced_kernel_and_dispatch(tmp_path):
    """The tiny whole run in a fresh process under each forced setting: the pinned digest in every
    one."""
    script = ("import test_all\n"
              "for controller in ('sine', 'cpg'):\n"
              "    test_all.run_tiny(sys.argv[1], '--controller', controller, '--method', 'all')\n"
              "print(test_all.run_digest(sys.argv[1]))")
    with ThreadPoolExecutor(2) as threads:  # two processes at a time: the machine's two cores
        digests = dict(zip(forced_variants(), threads.map(
            lambda item: forced_run(item[1], script, str(tmp_path / item[0])),
            forced_variants().items())))
    assert digests == {name: PINNED_DIGEST for name in forced_variants()}


### genotype.py: data files and hand-built genotypes (helpers)

PENGUIN_JSON = os.path.join(HERE, "data", "penguin.json")
PENGUIN_XML = os.path.join(HERE, "data", "penguin_revolve2.xml")


def hinge(gene, rotation=0.0, central=None, **children):
    """A hand-built hinge; children in the order given; `central` None: the flag it would be created
    with."""
    return Node("hinge", rotation, gene, (0.1 * gene, 0.5, 0.9), tuple(children.items()), central)


def brick(central=None, **children):
    return Node("brick", children=tuple(children.items()), central=central)


def core(alternating=False, **children):
    body = with_flags(Node("core", children=tuple(children.items())))
    genes = [n.gene for _, n, _ in genotype.walk(body) if n.gene is not None]
    return Genotype(body, alternating, max(genes, default=-1) + 1)


def with_flags(node, parent_central=None, slot=None):
    """`node` with every flag left None set as a new node's: central iff its parent is central and
    its slot is not the mirrored pair (the core: central)."""
    central = node.central
    if central is None:
        central = parent_central is None or (parent_central and slot != "sides")
    children = tuple((s, with_flags(child, central, s)) for s, child in node.children)
    return dataclasses.replace(node, central=central, children=children)


def moved(g):
    """(any node whose flag is not its place's, any off-plane node on a single-copy place) of a
    genotype."""
    places = [(n.central, copies == 1) for _, n, copies in genotype.walk(g.body)]
    return any(c != single for c, single in places), any(single and not c for c, single in places)


def shape(node):
    """Structure without controller parameters, children in order, flags included."""
    return (node.type, node.rotation, node.gene, node.central,
            tuple((s, shape(c)) for s, c in node.children))


def check_body(g):
    """Every property a developed body must have; returns the body."""
    body = develop(g)
    poses = module_poses(body.tree)
    cells = [cell for _, cell, _ in poses]
    assert len(poses) == body.n_modules <= MAX_MODULES
    assert len(set(cells)) == len(cells)  # one module per cell
    for node, _, _ in poses:
        assert (round(node["rotation"] / (math.pi / 2)) * math.pi / 2
                == pytest.approx(node["rotation"]))
    # hinge list: pre-order of the tree, genes and cells of the tree nodes
    hinge_nodes = [(node, cell) for node, cell, _ in poses if node["type"] == "hinge"]
    assert [h.gene for h in body.hinges] == [node["gene"] for node, _ in hinge_nodes]
    assert [h.cell for h in body.hinges] == [cell for _, cell in hinge_nodes]
    # every physical hinge maps to exactly one parameter set, none is orphaned
    genes = gene_ids(g)
    n_genotype_hinges = sum(n.type == "hinge" for _, n, _ in genotype.walk(g.body))
    assert len(genes) == len(set(genes)) == n_genotype_hinges
    assert set(params_of(g)) == set(genes)
    assert params_vector(g).shape == (3 * len(genes),)
    assert all(0.0 <= p <= 1.0 for params in params_of(g).values() for p in params)
    copies = Counter((h.gene, h.mirrored, h.cell) for h in body.hinges)
    assert set(gene for gene, _, _ in copies) <= set(genes) and max(copies.values(), default=1) == 1
    assert all(g.next_gene > gene for gene in genes)
    return body


### genotype.py: frames against the oracle, the MJCF Revolve2 compiled for data/penguin.json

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
                child_entry = centre + {"core": CORE_HALF,
                                        "brick": BRICK_HALF}[node["type"]] * f[:, 0]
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


### genotype.py: development on hand-built genotypes (each checked against the authors'
# BodyDeveloper run on Revolve2's own body classes: the same tree, faces, rotations, order, cells)

def test_mirrored_hinge_rotation_and_faces():
    """The core's pair (their key front,back) puts the first copy on the physical front (+x), the
    mirrored one on the back with its rotation reversed (π/2 -> 3π/2)."""
    body = develop(core(sides=hinge(0, math.pi / 2, attachment=brick())))
    children = body.tree["children"]
    assert list(children) == ["front", "back"]
    assert children["front"]["rotation"] == pytest.approx(math.pi / 2)
    assert children["back"]["rotation"] == pytest.approx(3 * math.pi / 2)
    assert [(h.gene, h.mirrored, h.cell) for h in body.hinges] == [(0, False, (1, 0, 0)),
                                                                   (0, True, (-1, 0, 0))]
    assert children["front"]["gene"] == 0


def test_core_keys_are_the_physical_faces():
    """Our core slots front/back are the authors' right/left keys, on the physical right (-y, the
    direction of travel) and left faces."""
    body = check_body(core(front=brick(), back=hinge(0)))
    assert list(body.tree["children"]) == ["right", "left"]
    assert [h.cell for h in body.hinges] == [(0, 1, 0)]


def test_pair_stays_lateral_below_a_rolled_spine_hinge():
    """core right -> hinge(π/2) -> central brick with sides and up: below the rolled (not straight)
    spine the pair's left/right go on the brick's up/down faces, which the roll turned sideways, and
    its up on its left face, which points up."""
    g = core(front=hinge(0, math.pi / 2, attachment=brick(sides=brick(), up=brick())))
    body = check_body(g)
    cells = {cell: node["type"] for node, cell, _ in module_poses(body.tree)}
    assert cells == {(0, 0, 0): "core", (0, -1, 0): "hinge", (0, -2, 0): "brick",
                     (1, -2, 0): "brick", (-1, -2, 0): "brick", (0, -2, 1): "brick"}
    spine_brick = body.tree["children"]["right"]["children"]["attachment"]
    assert spine_brick["rotation"] == 0.0
    assert list(spine_brick["children"]) == ["up", "down", "left"]


def test_pair_of_a_brick_on_the_back_spine_starts_on_its_own_left():
    """The authors' pair left,right is the module's own left first: on the back spine (the core's
    left face, +y) that is -x."""
    body = check_body(core(back=brick(sides=hinge(0))))
    assert [(h.mirrored, h.cell) for h in body.hinges] == [(False, (-1, 1, 0)), (True, (1, 1, 0))]


def test_first_face_fails_builds_the_second_copy_unmirrored():
    """An off-plane brick moved onto the core's back holds (1, 1, 0), where the first copy of the
    pair of the front copy of a central brick moved into the core's pair would go: that copy is
    skipped without toggling the mirror flag, so the second copy is built unmirrored; on the
    mirrored (back) copy the pair is built mirrored first, then unmirrored."""
    g = core(back=brick(central=False, right=brick(central=False)),
             sides=brick(central=True, sides=hinge(0)))
    body = check_body(g)
    assert body.n_modules == 8
    assert [(h.mirrored, h.cell) for h in body.hinges] == [(False, (1, -1, 0)), (True, (-1, 1, 0)),
                                                           (False, (-1, -1, 0))]


def test_collision_skips_the_copy_and_its_subtree():
    """Breadth-first, children in insertion order: the core's pair bricks put their right children
    on (±1, -1, 0) before the right spine brick's pair, which therefore is not placed, with its
    subtree; with the core's children the other way round the spine brick's pair comes first."""
    g = core(sides=brick(right=brick()), front=brick(sides=hinge(0, attachment=brick())))
    body = check_body(g)
    assert body.n_modules == 6 and body.hinges == ()
    assert list(body.tree["children"]) == ["front", "back", "right"]  # the tree keeps the order
    g = core(front=brick(sides=hinge(0, attachment=brick())), sides=brick(right=brick()))
    body = check_body(g)
    assert body.n_modules == 8 and [h.cell for h in body.hinges] == [(1, -1, 0), (-1, -1, 0)]


def test_moved_nodes_develop_by_their_flags():
    """SPEC §5: the flag, not the place, says how a node's slots are read. An off-plane brick on
    the core's back (moved there by a remove) is built once with its own faces. A π/2 hinge moved
    into the core's pair (flag central) flips `straight` below both copies: the mirrored copy reads
    up as down (to_make_it_even_more_complicated), so its brick's up child goes down."""
    g = core(back=brick(central=False, left=hinge(0, central=False)))
    body = check_body(g)
    cells = {cell: node["type"] for node, cell, _ in module_poses(body.tree)}
    assert cells == {(0, 0, 0): "core", (0, 1, 0): "brick", (-1, 1, 0): "hinge"}  # its left: -x
    assert [(h.gene, h.mirrored) for h in body.hinges] == [(0, False)]
    g = core(back=brick(front=hinge(0, math.pi / 2, attachment=brick(up=brick()))))
    g = remove_node(g, ("back",))
    assert g.body.child("sides").central
    cells = {cell for node, cell, _ in module_poses(check_body(g).tree) if cell[2]}
    assert cells == {(2, 0, 1), (-2, 0, -1)}


def brick_chain(n):
    """n bricks, each in the front slot of the previous one."""
    chain = brick()
    for _ in range(n - 1):
        chain = brick(front=chain)
    return chain


def test_module_cap():
    """At most 21 modules, core included (the authors' `len(grid) > 20` before appending; the paper
    says 20), tested copy by copy: a pair's first copy can be the 21st module and its twin not."""
    assert MAX_MODULES == 21
    assert check_body(core(front=brick_chain(30))).n_modules == MAX_MODULES
    body = check_body(core(front=brick_chain(3), sides=brick_chain(9)))
    xs = [cell[0] for _, cell, _ in module_poses(body.tree)]
    assert body.n_modules == 21 and (max(xs), min(xs)) == (9, -8)


### genotype.py: the authors' serialized genotypes and the bodies their developer built from them
# data/authors_bodies.json: 300 genotypes (150 sine, 150 CPG runs) and every module the authors'
# developer placed (see its "about"). Axis: the reference rotated the hinge's local y, an integer
# Vector3([0, 1, 0]), up the parent chain with pyrr as Body.grid_position does (rotate by the
# module's orientation, then by its attachment point's, round); pyrr's apply_to_vector forms
# v × q̄ in the vector's dtype, so the first product, by the hinge's own roll, is truncated to
# integers: a roll of ±π/2 (q = (sin π/4, 0, 0, cos π/4)) leaves (0, 0, 0), a roll of 0 or π
# the exact axis; the later rotations are exact on integers.

AUTHORS_BODIES = json.loads((DATA / "authors_bodies.json").read_text())["bodies"]


def _xyzw_product(a, b):
    """pyrr's quaternion.cross (Hamilton product, components x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([bx * aw + by * az - bz * ay + bw * ax, -bx * az + by * aw + bz * ax + bw * ay,
                     bx * ay - by * ax + bz * aw + bw * az, -bx * ax - by * ay - bz * az + bw * aw])


def reference_axis(attachment_frame, roll):
    """The reference's axis of a hinge: its local y rolled as pyrr rotates an integer vector by
    Quaternion.from_eulers([roll, 0, 0]) (the inner product v × q̄ truncated to integers), then
    turned by the exact frame of the face it sits on; int() truncation."""
    q = np.array([math.sin(roll / 2), 0.0, 0.0, math.cos(roll / 2)])
    inner = np.trunc(_xyzw_product(np.array([0, 1, 0, 0]), q * [-1, -1, -1, 1]))
    rolled = _xyzw_product(q, inner)[:3]
    return [int(v) for v in attachment_frame @ rolled]


def rolled(rotation: float) -> np.ndarray:
    """The integer rotation about local +x by `rotation` rad, a multiple of π/2 (written out)."""
    c, s = round(math.cos(rotation)), round(math.sin(rotation))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def measured_modules(body, alternating, controller):
    """Every module of a developed body as the reference lists it, sorted as the file sorts them."""
    modules, hinges = [], iter(body.hinges)

    def visit(node, cell, attachment):
        if node["type"] == "hinge":
            h = next(hinges)
            assert (h.gene, h.cell) == (node["gene"], cell)
            flipped = controller == "sine" and alternating and h.mirrored
            axis = reference_axis(attachment, node["rotation"])
            modules.append(["hinge", list(cell), axis, h.gene, flipped])
        else:
            modules.append([node["type"], list(cell)])
        frame = attachment @ rolled(node["rotation"])
        for face, child in node.get("children", {}).items():
            child_attachment = frame @ genotype.FACE_FRAMES[face]
            child_cell = tuple(int(v) for v in np.add(cell, child_attachment[:, 0]))
            visit(child, child_cell, child_attachment)

    visit(body.tree, (0, 0, 0), np.eye(3, dtype=int))
    return sorted(modules, key=json.dumps)


def test_reference_axis_is_the_exact_axis_unless_the_hinge_is_rolled_a_quarter_turn():
    for k in range(4):
        exact = rolled(k * math.pi / 2)[:, 1].tolist()
        measured = reference_axis(np.eye(3, dtype=int), k * math.pi / 2)
        assert measured == (exact if k % 2 == 0 else [0, 0, 0])


def test_every_reference_genotype_develops_into_the_authors_body():
    """All 300: module types, grid cells, hinge axes (measured as the reference measured them),
    genes and phase flips are the authors' BodyDeveloper's."""
    assert len(AUTHORS_BODIES) == 300
    for case in AUTHORS_BODIES:
        g = genotype.from_authors(case["genotype"], case["controller"])
        body = develop(g)
        assert measured_modules(body, g.alternating, case["controller"]) == case["modules"]
        assert body.n_modules == len(case["modules"])


def test_authors_genotypes_round_trip_and_keep_their_order():
    for case in AUTHORS_BODIES:
        g = genotype.from_authors(case["genotype"], case["controller"])
        assert json.dumps(genotype.to_authors(g)) == json.dumps(case["genotype"])  # their order
        assert genotype.from_authors(genotype.to_authors(g), case["controller"]) == g
        assert set(params_of(g).values()) <= {genotype.DEFAULT_PARAMS}
    g = genotype.from_authors(AUTHORS_BODIES[0]["genotype"], "sine", params={1: (0.1, 0.2, 0.3)})
    default = genotype.DEFAULT_PARAMS
    assert params_of(g) == {0: default, 1: (0.1, 0.2, 0.3), 2: default}
    assert (g.alternating, g.next_gene) == (False, 3)


def _authors_case(edit):
    data = json.loads(json.dumps(AUTHORS_BODIES[0]["genotype"]))
    edit(data)
    return data


@pytest.mark.parametrize("edit, word", [
    (lambda d: d.update(reverse_phase=2), "reverse_phase"),
    (lambda d: d.pop("reverse_phase"), "reverse_phase"),
    (lambda d: d["children"]["left"].update(brain_index="not-a-uuid"), "brain_index"),
    (lambda d: d["children"]["left"].pop("brain_index"), "brain_index"),
    (lambda d: d["children"].update(up=d["children"].pop("left")), "no key 'up'"),
    (lambda d: d["children"]["right"].update(central=2), "central"),
    (lambda d: d["children"]["right"].update(type="wheel"), "wheel"),
    (lambda d: d["children"]["right"].update(rotation=1.0), "rotation"),
    (lambda d: d["children"]["right"].update(colour="red"), "colour"),
    (lambda d: d["children"]["left"]["children"]["attachment"].update(
        brain_index=d["children"]["left"]["brain_index"]), "used twice"),
])
def test_bad_authors_genotypes_are_refused_with_a_message(edit, word):
    with pytest.raises(ValueError, match=re.escape(word)):
        genotype.from_authors(_authors_case(edit), "sine")
    with pytest.raises(ValueError, match="controller"):
        genotype.from_authors(AUTHORS_BODIES[0]["genotype"], "wheel")


### genotype.py: random bodies and mutation chains

def n_nodes(g):
    return sum(1 for _ in genotype.walk(g.body))


@pytest.mark.slow
def test_random_bodies():
    """The authors' initial body: N₀ uniform in 15..19 (the generator's first draw), random-walk
    adds until the module count is at least N₀, so it ends at N₀ or N₀ + 1 (a mirrored add counts
    2); nothing is rejected, so collisions make some developed bodies smaller than their
    genotype."""
    sizes, drawn, developed = Counter(), Counter(), Counter()
    for seed in range(500):
        n_0 = int(np.random.default_rng(seed).integers(15, 20))
        g = random_genotype(np.random.default_rng(seed))
        body = check_body(g)
        assert genotype_size(g) - n_0 in (0, 1) and body.n_modules <= genotype_size(g)
        assert moved(g) == (False, False)  # no remove yet: every flag is its place's
        sizes[genotype_size(g)] += 1
        drawn[n_0] += 1
        developed[body.n_modules] += 1
    assert set(drawn) == set(range(15, 20)) and min(drawn.values()) > 70
    assert set(sizes) == set(range(15, 21))
    assert min(developed) < 15 and sum(n for size, n in developed.items() if size < 15) > 25


@pytest.mark.slow
def test_mutation_chains():
    """1 000 successive mutations from each of 5 random bodies (sine and CPG mutations); every
    genotype passes check_genotype and develops into a valid body, adds keep at most 21 modules,
    gene identities are never reused along the lineage; removes move nodes across the mirror
    plane."""
    moves = Counter()
    for seed in range(5):
        rng = np.random.default_rng(seed)
        parent = random_genotype(rng)
        seen = set(gene_ids(parent))
        for _ in range(1000):
            child, kind = mutate(parent, rng, ("sine", "cpg")[seed % 2])
            genotype.check_genotype(child)
            assert n_nodes(child) <= genotype.MAX_GENOTYPE_SIZE
            assert kind != "add" or genotype_size(child) <= genotype.MAX_GENOTYPE_SIZE
            check_body(child)
            moves[moved(child)] += 1
            new = set(gene_ids(child)) - set(gene_ids(parent))
            assert not new & seen and all(gene >= parent.next_gene for gene in new)
            seen |= new
            parent = child
    # off-plane nodes on the plane, and not
    assert moves[True, True] > 20 and moves[True, False] > 20, moves


def _lineage(seed, n, controller="sine"):
    rng = np.random.default_rng(seed)
    g = random_genotype(rng)
    out = [g]
    for _ in range(n - 1):
        g, _ = mutate(g, rng, controller)
        out.append(g)
    return out


def test_body_mutations_keep_parameters_by_identity():
    rng = np.random.default_rng(11)
    kinds = Counter()
    for parent in _lineage(5, 40):
        for _ in range(25):
            child, kind = genotype.body_mutation(parent, rng, "sine")
            kinds[kind] += 1
            before, after = params_of(parent), params_of(child)
            if kind == "phase":  # phase switch changes nothing else
                assert child.alternating != parent.alternating
                assert child.body == parent.body and child.next_gene == parent.next_gene
            elif kind == "add":
                assert n_nodes(child) - n_nodes(parent) in (1, 2)
                assert set(before) <= set(after)
                assert {k: after[k] for k in before} == before
                new = set(after) - set(before)
                assert new == set(range(parent.next_gene, child.next_gene))
            else:
                assert set(after) <= set(before) and child.next_gene == parent.next_gene
                assert after == {k: before[k] for k in after}
                assert n_nodes(child) < n_nodes(parent) or (child == parent
                                                            and n_nodes(parent) == 1)  # a bare core
    n = sum(kinds.values())
    assert abs(kinds["phase"] / n - 0.10) < 0.03 and abs(kinds["add"] / n - 0.45) < 0.06, kinds


@pytest.mark.parametrize("controller", ["sine", "cpg"])
def test_a_remove_drawn_for_a_bare_core_is_kept_and_changes_nothing(controller):
    """As the authors' mutate_body_start: a remove from a bare core is accepted, so the offspring is
    the parent (a bare core has no controller parameters to mutate either)."""
    bare = core()
    kinds = Counter()
    for seed in range(200):
        child, kind = mutate(bare, np.random.default_rng(seed), controller)
        kinds[kind] += 1
        assert (child == bare) == (kind == "remove")
    assert abs(kinds["remove"] / 200 - genotype.BODY_MUTATION_P[controller]["remove"]) < 0.1


def test_remove_splices_a_hinge_and_drops_exactly_its_parameters():
    g = core(front=hinge(0, attachment=hinge(1, attachment=brick())), back=hinge(2))
    child = remove_node(g, ("front",))
    assert (shape(child.body.child("front"))
            == shape(with_flags(hinge(1, attachment=brick()), True, "front")))
    assert params_of(child) == {k: v for k, v in params_of(g).items() if k != 0}


def test_remove_reattaches_children_by_the_authors_four_rules():
    """SPEC §5's remove of R from slot s of P, each child C (in R's key c) re-attached at the end of
    P's children, by rule, in the authors' keys; flags kept, no side check."""
    def removed(g, path):
        return shape(remove_node(g, path).body)

    def same(g, path, expected):
        assert removed(g, path) == shape(expected.body)

    # (i) P a hinge and c = front: to P's attachment; R's up has no slot on a hinge
    same(core(front=hinge(0, attachment=brick(up=hinge(2), front=hinge(1)))),
         ("front", "attachment"), core(front=hinge(0, attachment=hinge(1))))
    # ... a hinge below a hinge: c = attachment is a key of P (rule iv)
    same(core(front=hinge(0, attachment=hinge(1, attachment=brick()))), ("front", "attachment"),
         core(front=hinge(0, attachment=brick())))
    # (ii) P the core or a brick, R a hinge: its child takes s
    same(core(sides=hinge(0, attachment=brick(left=brick()))), ("sides",),
         core(sides=brick(left=brick())))
    same(core(front=brick(up=hinge(0, attachment=brick()))), ("front", "up"),
         core(front=brick(up=brick())))
    # (iii) P the core, c = front: the core's mirrored pair, also for a spine brick (its central
    #       child
    # keeps its flag in the pair); up is not a core key
    same(core(back=brick(front=hinge(0), up=hinge(1))), ("back",),
         core(sides=hinge(0, central=True)))
    same(core(sides=brick(front=hinge(0))), ("sides",), core(sides=hinge(0)))
    # the pair is taken
    same(core(front=brick(front=hinge(0)), sides=brick()), ("front",), core(sides=brick()))
    # (iv) the key c itself on P: off-plane children of a pair brick land on the core's (left) = our
    #      back
    # and (right) = our front, in R's order, off-plane flags kept
    same(core(sides=brick(left=hinge(0), right=hinge(1), up=brick())), ("sides",),
         core(back=hinge(0, central=False), front=hinge(1, central=False)))
    # ... and on a spine brick's front and up (left is not a key of a central brick)
    same(core(front=brick(sides=brick(front=hinge(0), up=hinge(1), left=hinge(2)))),
         ("front", "sides"),
         core(front=brick(front=hinge(0, central=False), up=hinge(1, central=False))))
    # ... a central brick's pair goes to a central P's pair, but is no core key; the core has no up
    same(core(front=brick(front=brick(sides=hinge(0), up=hinge(1)))), ("front", "front"),
         core(front=brick(sides=hinge(0), up=hinge(1))))
    same(core(front=brick(sides=hinge(0), up=hinge(1))), ("front",), core())
    # ... off the plane: names kept where P's slot is free (up is taken), re-attached after P's own
    # children
    same(core(sides=brick(front=brick(front=hinge(0), left=hinge(1), up=brick()), up=hinge(2))),
         ("sides", "front"), core(sides=brick(up=hinge(2), front=hinge(0), left=hinge(1))))
    # front -> the core's pair, left -> the core's back
    g = core(sides=brick(front=brick(), left=hinge(0)))
    assert removed(g, ("sides",)) == shape(core(sides=brick(), back=hinge(0, central=False)).body)


def test_a_stale_flag_survives_removes_and_decides_the_slots():
    """A spine brick moved into the core's pair stays central: it keeps its central slots, its own
    front child goes to the pair again when it is removed in turn, and adds below it follow its
    flag."""
    g = remove_node(core(back=brick(front=brick(front=hinge(0), up=brick()))), ("back",))
    assert shape(g.body) == shape(core(sides=brick(central=True, front=hinge(0), up=brick())).body)
    genotype.check_genotype(g)
    assert genotype_size(g) == 1 + 2 * 3  # the moved subtree now counts twice
    again = remove_node(g, ("sides",))
    assert shape(again.body) == shape(core(sides=hinge(0, central=True)).body)
    rng = np.random.default_rng(3)
    bare = core(sides=brick(central=True))
    for _ in range(100):
        (slot, leaf), = random_walk_add(bare, rng).body.child("sides").children or [(None, None)]
        if slot is not None:
            assert slot in genotype.CENTRAL_BRICK_SLOTS and leaf.central == (slot != "sides")


def test_children_keep_insertion_order_in_adds_removes_walks_and_distances():
    rng = np.random.default_rng(5)
    g = core(sides=brick())
    grown = [random_walk_add(g, rng) for _ in range(60)]
    assert {tuple(s for s, _ in child.body.children)
            for child in grown} >= {("sides", "front"), ("sides", "back")}
    g = core(back=brick(front=hinge(0)), front=brick())
    # re-attached last
    assert [s for s, _ in remove_node(g, ("back",)).body.children] == ["front", "sides"]
    g = core(sides=brick(up=hinge(0)), front=brick())
    assert ([path for path, _, _ in genotype.walk(g.body)]
            == [(), ("sides",), ("sides", "up"), ("front",)])
    swapped = core(front=brick(), sides=brick(up=hinge(0)))
    assert top_down_distance(g, swapped) > 0 and tree_edit_distance(g, swapped) > 0


def test_adds_keep_at_most_21_modules_and_k_is_1_or_2():
    """An add is kept only if the module count is at most 21, else the mutation starts again with a
    fresh draw (possibly a remove); add and remove make k ∈ {1, 2} edits, equally often."""
    at_20, at_21 = core(front=brick_chain(19)), core(front=brick_chain(20))
    assert (genotype_size(at_20), genotype_size(at_21)) == (20, 21)
    rng = np.random.default_rng(6)
    kinds = Counter()
    for _ in range(300):
        child, kind = genotype.body_mutation(at_20, rng, "cpg")
        kinds[kind] += 1
        # one central leaf: two adds make 22 or more
        assert kind == "remove" or genotype_size(child) == 21
        assert genotype.body_mutation(at_21, rng, "cpg")[1] == "remove"
    assert kinds["add"] > 30 and kinds["remove"] > kinds["add"]
    leaves = core(front=brick(), back=brick(), sides=brick())
    added, taken = Counter(), Counter()
    for _ in range(400):
        child, kind = genotype.body_mutation(leaves, rng, "cpg")
        (added if kind == "add" else taken)[abs(n_nodes(child) - n_nodes(leaves))] += 1
    assert set(added) == set(taken) == {1, 2} and all(abs(c[1] - c[2]) < 0.25 * sum(c.values())
                                                      for c in (added, taken))


class Scripted:
    """A stand-in generator: random() gives the scripted r, integers() the lowest value (k = 1)."""

    def __init__(self, r):
        self.r = r

    def random(self):
        return self.r

    def integers(self, low, high=None):
        return low if high is not None else 0


def test_the_sine_body_mutation_kind_follows_r_at_its_boundaries():
    """The authors' mutate_body_start: add if r < 0.45, remove if r <= 0.9 (0.9 itself removes),
    else the phase switch."""
    g = core(front=brick(), back=hinge(0))
    for r, kind in [(0.0, "add"), (np.nextafter(0.45, 0), "add"), (0.45, "remove"), (0.9, "remove"),
                    (np.nextafter(0.9, 1), "phase"), (np.nextafter(1, 0), "phase")]:
        child, made = genotype.body_mutation(g, Scripted(r), "sine")
        assert made == kind, r
        assert (child.alternating != g.alternating) == (kind == "phase")
        assert n_nodes(child) - n_nodes(g) == {"add": 1, "remove": -1, "phase": 0}[kind]
    # no phase for a CPG
    assert genotype.body_mutation(g, Scripted(np.nextafter(1, 0)), "cpg")[1] == "remove"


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
        child, _ = mutate(g, rng, "sine")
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
    a, _ = mutate(parent, np.random.default_rng(9), "sine")
    b, _ = mutate(parent, np.random.default_rng(9), "sine")
    assert a == b and to_json(a) == to_json(b)
    assert mutate(parent, np.random.default_rng(10), "sine")[0] != a


### genotype.py: the authors' rules (SPEC §5, §11): remove, mutations, their sizes, their developer

def _at(node, path):
    """The node at `path` (slots from `node`)."""
    for slot in path:
        node = node.child(slot)
    return node


def _without(body, path):
    """`body` without the subtree at `path` (None for the root), written out independently."""
    if not path:
        return None
    children = ((s, _without(c, path[1:]) if s == path[0] else c) for s, c in body.children)
    return dataclasses.replace(body, children=tuple((s, c) for s, c in children if c is not None))


def _expected_slot(parent, removed, s, c):
    """Where SPEC §5's rules send R's child in R's slot c, in our slot names (None: nowhere), before
    the free-slot test: the consequences of its table, stated per kind of P."""
    if removed.type == "hinge":  # c = attachment
        return "attachment" if parent.type == "hinge" else s  # rule (iv) / (ii)
    if parent.type == "hinge":
        return "attachment" if c == "front" else None  # rule (i)
    # (iii): front -> the pair; (iv): the authors' left/right are our back/front
    if parent.type == "core":
        return {"front": "sides", "left": "back", "right": "front"}.get(c)
    # a brick: the same name, if P has it
    return c if c in genotype.slots("brick", parent.central) else None


def test_remove_follows_the_rules_on_evolved_bodies():
    """Every non-core node of 40 bodies (random, and the ends of short mutation lineages, so with
    moved nodes) removed in turn: each child of R ends up where SPEC §5 sends it, at the end of P's
    children in R's order and with its flag, or, when that slot does not exist or is taken, is
    dropped with its subtree; P's other children keep their order, and everything else is
    untouched."""
    rng = np.random.default_rng(21)
    bodies = [random_genotype(rng) for _ in range(20)] + [_lineage(seed, 60, "cpg")[-1]
                                                          for seed in range(20)]
    checked = Counter()
    for g in bodies:
        for path, removed, _ in genotype.walk(g.body):
            if not path:
                continue
            parent_path, s = path[:-1], path[-1]
            parent = _at(g.body, parent_path)
            child = remove_node(g, path)
            new_parent = _at(child.body, parent_path)
            # outside P: untouched
            assert _without(child.body, parent_path) == _without(g.body, parent_path)
            expected = [(slot, node) for slot, node in parent.children if slot != s]
            for c, grandchild in removed.children:
                target = _expected_slot(parent, removed, s, c)
                possible = target is not None and target not in dict(expected)
                if possible:
                    expected.append((target, grandchild))
                checked[removed.type, parent.type, possible] += 1
            assert ([(slot, id(node)) for slot, node in new_parent.children]
                    == [(slot, id(node)) for slot, node in expected])
            assert new_parent.central == parent.central and genotype.check_genotype(child) is None
    assert min(checked[r, p, True] for r in ("brick", "hinge")
               for p in ("core", "brick", "hinge")) > 5, checked
    assert min(checked["brick", p, False] for p in ("core", "brick", "hinge")) > 5, checked


@pytest.mark.parametrize("controller", ["sine", "cpg"])
def test_mutation_sizes_on_a_drifting_pool(controller):
    """bench.py bodies' pool (50 random genotypes mutated for 20 generations, seed 0): per kind, the
    number of offspring with 0, 1, …, 5, 6+ modules changed (|Δ module count|, mirrored copies count
    twice), as the README quotes it. An add is 1 or 2 leaves; a remove changes nothing only on a
    bare core."""
    triples = bench.drifting_pool(np.random.default_rng(0), controller, 50, 20)
    table = bench.mutation_size_table(triples)
    assert sum(map(sum, table.values())) == len(triples) == 1000
    assert all(1 <= n_nodes(b) - n_nodes(a) <= MAX_EDITS for a, b, kind in triples if kind == "add")
    assert all(n_nodes(b) < n_nodes(a) or n_nodes(a) == 1 and b == a for a, b, kind in triples
               if kind == "remove")
    assert table["add"][0] == 0 and len(table["add"]) == bench.MUTATION_SIZE_BINS
    shares = {kind: sum(row) / len(triples) for kind, row in table.items()}
    if controller == "sine":
        assert (table["phase"][1:] == (0,) * (bench.MUTATION_SIZE_BINS - 1)
                and abs(shares["phase"] - 0.10) < 0.03)
        assert table == {"add": (0, 120, 157, 94, 43, 0, 1), "phase": (92, 0, 0, 0, 0, 0, 0),
                         "remove": (43, 107, 131, 68, 60, 21, 63)}
    else:
        assert set(table) == {"add", "remove"} and abs(shares["add"] - 0.5) < 0.05
        assert table == {"add": (0, 144, 173, 115, 41, 0, 0),
                         "remove": (44, 113, 141, 81, 51, 26, 71)}


def test_the_authors_developer_transcribed_in_bench():
    """bench.authors_development, a second transcription of the authors' BodyDeveloper (cells only),
    places the cells genotype.develop places, on random bodies and on the ends of mutation lineages
    (moved nodes); a π/2 hinge moved into the core's pair (flag central) gives a body whose brick's
    up child goes up in one copy and down in the other."""
    rng = np.random.default_rng(9)
    bodies = [random_genotype(rng) for _ in range(200)]
    bodies += [_lineage(seed, 60, "sine")[-1] for seed in range(10)]
    for g in bodies:
        cells, _ = bench.authors_development(g)
        assert cells == {cell: node["type"] for node, cell, _ in module_poses(develop(g).tree)}
    g = remove_node(core(back=brick(front=hinge(0, math.pi / 2, attachment=brick(up=brick())))),
                    ("back",))
    cells, half_placed = bench.authors_development(g)
    assert half_placed == 0 and not bench.mirror_symmetric(cells)
    assert bench.moved_nodes(g) == {"off-plane on the plane": False, "central in the pair": True}


def test_cpg_offspring_never_get_the_phase_mutation():
    """CPG: add or remove only, 0.5 / 0.5, so every offspring's body tree differs from its parent's
    and the (CPG-inert) phase flag is inherited; sine: 10 % phase switches, which keep the body."""
    assert all(math.isclose(sum(p.values()), 1.0) for p in genotype.BODY_MUTATION_P.values())
    parents = _lineage(4, 20, "cpg") + _lineage(5, 20, "sine")
    rng = np.random.default_rng(16)
    kinds = {"sine": Counter(), "cpg": Counter()}
    for parent in parents:
        for controller in kinds:
            for _ in range(20):
                child, kind = mutate(parent, rng, controller)
                kinds[controller][kind] += 1
                assert (child.alternating != parent.alternating) == (kind == "phase")
                bare = not parent.body.children  # a remove changes nothing
                assert ((shape(child.body) == shape(parent.body))
                        == (kind == "phase" or bare and kind == "remove"))
    assert kinds["cpg"]["phase"] == 0 and abs(kinds["cpg"]["add"] / 800 - 0.5) < 0.06
    assert abs(kinds["sine"]["phase"] / 800 - 0.10) < 0.03


### genotype.py: JSON

def test_json_round_trip():
    for g in _lineage(1, 50):
        text = to_json(g)
        assert from_json(text) == g and to_json(from_json(text)) == text
        assert json.dumps(develop(from_json(text)).tree) == json.dumps(develop(g).tree)


def test_json_keeps_the_order_and_the_flags_and_reads_old_files():
    """Children in insertion order and every `central` flag, stale ones included, round-trip; a file
    made before RULES_VERSION 3 has no flags, and its nodes get the flags they were created with
    (its removes never moved a node across the plane); a node with a flag keeps it among nodes
    without."""
    g = core(sides=brick(central=True, up=hinge(0)), back=brick(central=False, left=brick()))
    text = to_json(g)
    assert from_json(text) == g and to_json(from_json(text)) == text
    body = json.loads(text)["body"]
    assert (list(body["children"]) == ["sides", "back"]
            and body["children"]["sides"]["central"] is True)
    old = core(sides=brick(up=hinge(0)), back=brick(sides=brick()))
    data = json.loads(to_json(old))
    stack = [data["body"]]
    while stack:
        node = stack.pop()
        del node["central"]
        stack += node.get("children", {}).values()
    assert from_json(json.dumps(data)) == old
    data["body"]["children"]["sides"]["central"] = True
    mixed = from_json(json.dumps(data))
    assert mixed.body.child("sides").central and mixed.body.child("sides").child("up").central


def test_seeded_regression():
    """A fixed seed gives a fixed genotype, body and offspring (sha256 of the JSON). Re-pinned for
    RULES_VERSION 3: initial bodies of N₀ ∈ 15..19 without rejection, 1–2 edits, the authors'
    re-attachment rules and 21-module limits, flags and insertion order in the JSON; the body's for
    RULES_VERSION 4 (the authors' BodyDeveloper: genotype and lineage unchanged)."""
    rng = np.random.default_rng(2025)
    g = random_genotype(rng)
    child, _ = mutate(g, rng, "sine")
    assert (genotype_size(g), gene_ids(g), g.alternating) == (18, (0, 1, 2, 3, 4), True)
    assert _sha256(to_json(g)) == "d4d9f4427d0d2c0ca515b187055de87e8e68c66484f76469f9bd0b58cc07b648"
    assert (_sha256(json.dumps(develop(g).tree))
            == "6ae62559129d564f79832e3895b2c6679d831f234bd7114d226314f7996b7df6")
    assert (_sha256(to_json(child))
            == "55d036f79ab98b8a719881e2c09a4a45197e55133eb5ec0f079964cdff16173c")
    # a 20-offspring lineage per controller, each with removes in it
    for controller, expected in (
            ("sine", "44b13978801e862aa056fb6c334edd39ba562280fcf5d0c716071738d299f553"),
            ("cpg", "abb336e8d2239fe702798e18c3f49dc21df85fb19213a05653e85b48d1f20e46")):
        rng = np.random.default_rng(2025)
        lineage, kinds = [random_genotype(rng)], set()
        for _ in range(19):
            offspring, kind = mutate(lineage[-1], rng, controller)
            lineage.append(offspring)
            kinds.add(kind)
        assert "remove" in kinds
        assert _sha256("".join(map(to_json, lineage))) == expected


def _sha256(text):
    return hashlib.sha256(text.encode()).hexdigest()


### genotype.py: check_genotype, check_tree, and every loader of genotypes and body trees

def genotype_text(**body_changes) -> str:
    body = {"type": "core", "rotation": 0.0, "children": {
        "front": {"type": "hinge", "rotation": 0.0, "gene": 0, "params": [0.1, 0.2, 0.3]},
        "back": {"type": "brick", "rotation": 0.0}}}
    body["children"].update(body_changes)
    return json.dumps({"alternating": False, "next_gene": 2, "body": body})


def hinge_json(gene=1, rotation=0.0, params=(0.5, 0.5, 0.5), **children):
    return {"type": "hinge", "rotation": rotation, "gene": gene, "params": list(params),
            **({"children": children} if children else {})}


def chain(n: int) -> dict:
    """A body tree of a core and n bricks in a row."""
    tree = node = {"type": "core", "rotation": 0.0}
    for _ in range(n):
        node["children"] = {"front": {"type": "brick", "rotation": 0.0}}
        node = node["children"]["front"]
    return tree


BAD_GENOTYPES = [
    (genotype_text(sides=hinge_json(rotation=math.pi)), "rotation"),
    (genotype_text(sides=hinge_json(rotation=0.3)), "rotation"),
    (genotype_text(sides=hinge_json(params=(0.5, 1.5, 0.5))), "params"),
    (genotype_text(sides=hinge_json(params=(0.5, 0.5))), "params"),
    (genotype_text(sides=hinge_json(gene=0)), "used twice"),
    (genotype_text(sides=hinge_json(gene=2)), "next_gene"),
    (genotype_text(sides=hinge_json(gene=True)), "gene"),
    (genotype_text(sides={"type": "wheel", "rotation": 0.0}), "wheel"),
    (genotype_text(sides={"type": "core", "rotation": 0.0}), "core"),
    (genotype_text(up={"type": "brick", "rotation": 0.0}), "no slot 'up'"),
    (genotype_text(sides={"type": "brick", "rotation": 0.0, "gene": 3}), "gene"),
    (genotype_text(sides={"type": "brick", "rotation": 0.0, "colour": "red"}), "unknown key"),
    (genotype_text(sides={"type": "brick"}), "lacks its type or rotation"),
    (genotype_text(sides={"type": "brick", "rotation": 0.0, "children": []}), "children"),
    # a pair below an off-plane pair
    (genotype_text(sides={"type": "brick", "rotation": 0.0, "children": {
        "sides": {"type": "brick", "rotation": 0.0}}}), "no slot 'sides'"),
    (genotype_text(back={"type": "brick", "rotation": 0.0, "central": 1}), "central flag"),
    (genotype_text().replace('"body": {"type": "core", "rotation": 0.0',
                             '"body": {"type": "core", "rotation": 0.0, "central": false'),
     "core is not central"),
    # no remove moves a node down
    (genotype_text(sides={"type": "brick", "rotation": 0.0, "children": {
        "up": {"type": "brick", "rotation": 0.0, "central": True}}}), "central below an off-plane"),
    (genotype_text(back={"type": "brick", "rotation": 0.0, "children": {  # nor into a brick's pair
        "sides": {"type": "brick", "rotation": 0.0, "central": True}}}),
     "central in a brick's mirrored pair"),
    # the flag decides the slots
    (genotype_text(back={"type": "brick", "rotation": 0.0, "central": False, "children": {
        "sides": {"type": "brick", "rotation": 0.0}}}), "no slot 'sides'"),
    (genotype_text().replace('"params": [0.1', '"params": [NaN'), "NaN"),
    (genotype_text().replace('"params": [0.1', '"params": [1e999'), "params"),
    (genotype_text().replace('"next_gene": 2', '"next_gene": -1'), "next_gene"),
    (genotype_text().replace('"alternating": false', '"alternating": 0'), "alternating"),
    (json.dumps({"alternating": False, "next_gene": 0, "body": chain(MAX_MODULES)}), "more than"),
    ('{"alternating": false, "next_gene": 0, "body": ' + '{"children": {"front": ' * 5000 + "{}"
     + "}}" * 5000 + "}", "nested"),
    ("[1, 2]", "not a JSON object"),
]


@pytest.mark.parametrize("text, word", BAD_GENOTYPES)
def test_invalid_genotypes_are_refused_with_a_message(text, word):
    with pytest.raises(ValueError, match=re.escape(word)):
        from_json(text)


def test_valid_genotypes_and_trees_pass_the_checks():
    from_json(genotype_text(sides=hinge_json(rotation=math.pi / 2,
                                             attachment={"type": "brick", "rotation": 0.0})))
    # what removes make: stale flags both ways, a pair below a central brick in the core's pair,
    # children in any order, a module count above 21 (the moved subtree counts twice)
    from_json(genotype_text(sides={"type": "brick", "rotation": 0.0, "central": True, "children": {
        "sides": {"type": "brick", "rotation": 0.0}, "front": {"type": "brick", "rotation": 0.0}}}))
    from_json(genotype_text(back={"type": "brick", "rotation": 0.0, "central": False, "children": {
        "left": {"type": "brick", "rotation": 0.0}}}))
    from_json(json.dumps({"alternating": False, "next_gene": 0, "body": {
        "type": "core", "rotation": 0.0, "children": {
            "back": {"type": "brick", "rotation": 0.0},
            "front": {"type": "brick", "rotation": 0.0}}}}))
    spine = core(front=brick_chain(9), back=brick(front=brick_chain(10)))
    assert n_nodes(spine) == 21 and genotype_size(spine) == 21
    doubled = remove_node(spine, ("back",))
    assert genotype_size(doubled) == 1 + 9 + 2 * 10 and from_json(to_json(doubled)) == doubled
    rng = np.random.default_rng(13)
    for k in range(40):
        g = random_genotype(rng)
        for _ in range(4):
            g, _ = genotype.mutate(g, rng, ("sine", "cpg")[k % 2])
        genotype.check_genotype(g)
        assert from_json(to_json(g)) == g
        genotype.check_tree(develop(g).tree)
    genotype.check_tree(PENGUIN["body"])
    genotype.check_tree(chain(MAX_MODULES - 1))


# the fourth brick comes back to the core's cell
LOOP = {"type": "core", "rotation": 0.0, "children": {
    "front": {"type": "brick", "rotation": 0.0, "children": {
        "left": {"type": "brick", "rotation": 0.0, "children": {
            "left": {"type": "brick", "rotation": 0.0, "children": {
                "left": {"type": "brick", "rotation": 0.0}}}}}}}}}
BAD_TREES = [
    (LOOP, "grid cell"), (chain(MAX_MODULES), "more than"),
    ({"type": "core", "children": {"front": {"type": "hinge", "rotation": 0.3}}}, "rotation"),
    ({"type": "core", "children": {"front": {"type": "hinge", "rotation": float("inf")}}},
     "rotation"),
    ({"type": "core", "children": {"front": {"type": "hinge"}}}, "no rotation"),
    ({"type": "core", "children": {"attachment": {"type": "brick", "rotation": 0.0}}}, "no face"),
    ({"type": "core", "children": {"front": {"type": "core", "rotation": 0.0}}}, "core"),
    ({"type": "core", "children": {"front": {"type": "hinge", "rotation": 0.0, "children": {
        "front": {"type": "brick", "rotation": 0.0}}}}}, "no face"),
    ({"type": "core", "children": {"front": "brick"}}, "not a JSON object"),
]


@pytest.mark.parametrize("tree, word", BAD_TREES)
def test_invalid_body_trees_are_refused_by_check_tree_and_show(tree, word, tmp_path, capsys):
    with pytest.raises(ValueError, match=re.escape(word)):
        genotype.check_tree(tree)
    file = tmp_path / "tree.json"
    # JSON has no inf: a number too large
    file.write_text(json.dumps({"body": tree}).replace("Infinity", "1e999"))
    assert reproduce.main(["--show", str(file), "--out", str(tmp_path / "out")]) == 2
    assert_one_line(capsys.readouterr().err, str(file), word)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("text, word", [case for case in BAD_GENOTYPES
                                        if case[1] in ("gene", "NaN", "nested")])
def test_invalid_genotype_files_are_one_line_in_show(text, word, tmp_path, capsys):
    file = tmp_path / "genotype.json"
    file.write_text(text)
    assert reproduce.main(["--show", str(file), "--out", str(tmp_path / "out")]) == 2
    assert_one_line(capsys.readouterr().err, str(file))
    assert not (tmp_path / "out").exists()


### genotype.py: tree edit distance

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
        # 2 relabels
        (core(front=brick(front=hinge(0))), core(front=hinge(0, attachment=brick())), 2),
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
        leaves = [path for path, node, _ in genotype.walk(g.body) if path and not node.children]
        assert leaves and all(tree_edit_distance(g, remove_node(g, leaf)) == 1 for leaf in leaves)


def random_small_trees(rng, most_adds: int) -> tuple[Genotype, Genotype]:
    """Two genotypes grown from a bare core by 0..most_adds - 1 random-walk adds each."""
    a, b = core(), core()
    for _ in range(rng.integers(0, most_adds)):
        a = random_walk_add(a, rng)
    for _ in range(rng.integers(0, most_adds)):
        b = random_walk_add(b, rng)
    return a, b


def test_tree_edit_distance_matches_oracle_on_small_trees():
    rng = np.random.default_rng(12)
    for _ in range(150):
        a, b = random_small_trees(rng, 7)
        assert tree_edit_distance(a, b) == oracle_distance(a, b)


### genotype.py: the authors' top-down distance

def _tree_size(tree):
    return 1 + sum(map(_tree_size, tree[1]))


@lru_cache(maxsize=None)
def _top_down_oracle(x, y):
    """Top-down distance of two `_as_tree` trees by trying every order-preserving matching of
    their child lists: unmatched children are deleted or inserted whole."""
    (label_x, xs), (label_y, ys) = x, y
    best = _tree_size(x) + _tree_size(y)
    for k in range(min(len(xs), len(ys)) + 1):
        for I in itertools.combinations(range(len(xs)), k):
            for J in itertools.combinations(range(len(ys)), k):
                cost = (sum(_tree_size(xs[i]) for i in range(len(xs)) if i not in I)
                        + sum(_tree_size(ys[j]) for j in range(len(ys)) if j not in J)
                        + sum(_top_down_oracle(xs[i], ys[j]) for i, j in zip(I, J)))
                best = min(best, cost)
    return (label_x != label_y) + best


def test_top_down_distance_hand_computed():
    chain = core(front=brick(front=brick(front=brick())))
    star = core(front=brick(), back=brick(), sides=brick())
    spliced = core(front=hinge(0, attachment=brick(up=hinge(1), down=hinge(2))))
    cases = [  # (a, b, top-down, Zhang–Shasha)
        # [b(h)] vs [h(b)]: match, relabel b->h, match, relabel h->b
        (core(front=brick(front=hinge(0))), core(front=hinge(0, attachment=brick())), 2, 2),
        # [b, b] vs [b]: delete one leaf
        (core(front=brick(), back=brick()), core(sides=brick()), 1, 1),
        # [b(b(b))] vs [b, b, b]: match the first brick (delete its subtree b(b): 2), insert two
        # leaves: 4
        (chain, star, 4, 4),
        # [h(b(h, h))] vs [b(h, h)]: match, relabel h->b (1); then [b(h, h)] vs [h, h]: match b with
        # one h (relabel 1 + delete its two leaves 2) and insert the other h (1) = 4; total 5.
        # Zhang–Shasha deletes the hinge alone: 1
        (spliced, core(front=brick(up=hinge(1), down=hinge(2))), 5, 1),
        # [b(b(h))] vs [b(h)]: match b, then [b(h)] vs [h]: relabel b->h 1 + delete h 1 = 2 (ZS 1)
        (core(front=brick(front=brick(front=hinge(0)))), core(front=brick(front=hinge(0))), 2, 1),
        # insert a subtree of 3 nodes
        (core(), core(front=brick(up=hinge(0), down=hinge(1))), 3, 3),
        # [b, h] vs [h, b]: two relabels, or delete b, match h, insert b: 2
        (core(front=brick(), back=hinge(0)), core(front=hinge(0), back=brick()), 2, 2),
        # slot names, rotations and the phase flag are not labels
        (core(front=brick()), core(alternating=True, back=brick()), 0, 0),
        (core(front=hinge(0)), core(front=hinge(0, math.pi / 2)), 0, 0),
    ]
    for a, b, top_down, zhang_shasha in cases:
        assert (top_down_distance(a, b) == top_down
                == _top_down_oracle(_as_tree(a.body), _as_tree(b.body)))
        assert tree_edit_distance(a, b) == zhang_shasha


def test_top_down_distance_properties():
    """A metric on labelled ordered trees, between Zhang–Shasha (it is a restricted edit mapping)
    and deleting every non-root node of a and inserting every one of b."""
    rng = np.random.default_rng(17)
    pool = _lineage(7, 15, "sine") + _lineage(8, 15,
                                              "cpg") + [random_genotype(rng) for _ in range(10)]
    for _ in range(120):
        a, b, c = (pool[i] for i in rng.choice(len(pool), 3, replace=False))
        ab, bc, ac = top_down_distance(a, b), top_down_distance(b, c), top_down_distance(a, c)
        n_a, n_b = _tree_size(_as_tree(a.body)), _tree_size(_as_tree(b.body))
        assert ab == top_down_distance(b, a) and ac <= ab + bc
        assert (ab == 0) == (_as_tree(a.body) == _as_tree(b.body))
        assert max(tree_edit_distance(a, b), abs(n_a - n_b)) <= ab <= n_a + n_b - 2
    for a, b in zip(pool, pool[1:15]):  # a lineage: parent and offspring
        assert top_down_distance(a, a) == 0 and tree_edit_distance(a, b) <= top_down_distance(a, b)


def test_top_down_distance_matches_the_brute_force_alignment():
    rng = np.random.default_rng(18)
    for _ in range(150):
        a, b = random_small_trees(rng, 8)
        assert top_down_distance(a, b) == _top_down_oracle(_as_tree(a.body), _as_tree(b.body))


### genotype.py: cross-check with the robot model (simulation.py, through the interface contract)

def mirror_image_body(body) -> bool:
    """Whether every module but the core has a twin under x -> -x, of its type and pointing the
    mirrored way, every hinge's joint axis the twin's reflected as an axis of rotation (a -> -M a:
    equal targets give mirror-image motions; on the plane: an axis along x, it pitches)."""
    M = genotype.MIRROR
    poses = {cell: (node, frame) for node, cell, frame in module_poses(body.tree)[1:]}
    for (x, y, z), (node, frame) in poses.items():
        twin = poses.get((-x, y, z))
        if twin is None or twin[0]["type"] != node["type"]:
            return False
        if not np.array_equal(twin[1][:, 0], M @ frame[:, 0]):
            return False
        if node["type"] == "hinge" and not np.array_equal(twin[1][:, 1], -M @ frame[:, 1]):
            return False
    return True


def test_equal_targets_give_mirror_image_motion():
    """Mirror-image bodies (the authors' developer makes many, not all: quirks and removes break the
    symmetry) are mirror-symmetric in motion too: with equal targets on every hinge the core never
    leaves the plane x = 0 of the core's pair."""
    from controllers import n_control_calls
    from simulation import compile_robot, run_episode

    rng = np.random.default_rng(3)
    duration_s, checked = 2.0, 0
    for _ in range(400):
        body = develop(random_genotype(rng))
        if checked == 3 or not mirror_image_body(body) or not body.hinges:
            continue
        k = np.arange(n_control_calls(duration_s))[:, None]  # (n_calls, 1)
        targets = np.repeat(0.8 * np.sin(0.2 * k), len(body.hinges), axis=1)  # (n_calls, H)
        # a symmetric ground
        trajectory = run_episode(compile_robot(body.tree, "plane"), targets, duration_s).trajectory
        if np.abs(trajectory[:, [1, 2]] - trajectory[0, [1, 2]]).max() < 1e-3:
            continue  # a body that barely moves shows nothing
        # contacts between the robot's own parts are solved in a fixed order, so rounding
        # differences between the two sides can grow (4e-6 m in 2 s for one body of this seed); a
        # one-sided body drifts by mm
        assert np.abs(trajectory[:, 0]).max() < 1e-5
        checked += 1
    assert checked == 3


### controllers.py: sine targets, the CPG network against Revolve2's, episode targets (SPEC §6)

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
    assert sine_targets(np.array([[1.0, 0.75, 0.0]]), np.array([False]), False,
                        1)[0, 0] == -JOINT_LIMIT  # -1.5


# Revolve2 1.2.4's connected pairs, 5 bodies
CPG_PAIRS = json.loads((DATA / "cpg_pairs.json").read_text())
CPG_RELATION = {1: "parent", 2: "grandparent"}  # cpg_pairs' class -> the oracle's word


def face_paths(tree, kind="hinge"):
    """'right/left/attachment'-style paths of a body tree's `kind` modules, depth-first
    pre-order."""
    paths = []

    def visit(node, path):
        if node["type"] == kind:
            paths.append("/".join(path))
        for face, child in node.get("children", {}).items():
            visit(child, path + [face])

    visit(tree, [])
    return paths


@pytest.mark.parametrize("name", sorted(CPG_PAIRS))
def test_cpg_pairs_are_the_pairs_revolve2s_cpg_network_connects(name):
    """Oracle: every pair Revolve2's active_hinges_to_cpg_network_structure_neighbor connects, no
    other, ancestor first, with the relation that picks the weight; hinges numbered in Revolve2's
    order."""
    reference = CPG_PAIRS[name]
    tree = reference["body"]
    genotype.check_tree(tree)  # a body tree this package builds
    paths = face_paths(tree)
    assert paths == reference["hinges"]
    ours = {(paths[i], paths[j], CPG_RELATION[c]) for i, j, c in cpg_pairs(tree)}
    assert ours == {tuple(pair) for pair in reference["pairs"]}
    assert len(cpg_pairs(tree)) == len(reference["pairs"])  # each pair once


def test_cpg_oracle_siblings_are_grid_neighbours_but_not_connected():
    """The oracle bodies tell the two rules apart: siblings at grid distance 2 are not connected."""
    tree = CPG_PAIRS["siblings"]["body"]
    poses = [(node, cell) for node, cell, _ in module_poses(tree) if node["type"] == "hinge"]
    near = {(i, j) for i, j in itertools.combinations(range(len(poses)), 2)
            if sum(abs(a - b) for a, b in zip(poses[i][1], poses[j][1])) <= 2}
    connected = {(i, j) for i, j, _ in cpg_pairs(tree)}
    # every tree relative is near on the grid, not every grid neighbour
    assert connected and connected < near
    siblings = next((i, j) for (i, j) in near - connected if poses[i][1][0] == poses[j][1][0] == 2)
    # left and right
    assert sum(abs(a - b) for a, b in zip(poses[siblings[0]][1], poses[siblings[1]][1])) == 2


def _cpg_hinge(gene, params, **children):
    return replace(hinge(gene, **children), params=params)


def test_cpg_siblings_on_one_brick_are_not_coupled():
    """Four hinges on one central brick (front, up, the two copies of its sides): siblings, 1–2
    cells apart on the grid, never coupled; the core's front hinge two levels up is their
    grandparent."""
    g = core(front=hinge(0, attachment=brick(front=hinge(1), up=hinge(2), sides=hinge(3))))
    body = check_body(g)
    assert [h.gene for h in body.hinges] == [0, 1, 2, 3, 3]
    assert cpg_pairs(body.tree) == [(0, 1, 2), (0, 2, 2), (0, 3, 2), (0, 4, 2)]
    # the same siblings, no hinge above
    g = core(front=brick(front=hinge(1), up=hinge(2), sides=hinge(3)))
    assert cpg_pairs(check_body(g).tree) == []


def test_cpg_hinge_brick_hinge_chain():
    """core -> hinge 0 -> brick -> hinge 1 -> hinge 2: 0–1 grandparent through the brick (0's
    second-neighbour weight), 1–2 parent (1's first-neighbour weight), 0–2 three levels apart:
    none."""
    g = core(front=_cpg_hinge(0, (0.5, 0.25, 1.0), attachment=brick(
        front=_cpg_hinge(1, (0.5, 0.875, 0.0), attachment=_cpg_hinge(2, (0.5, 0.0, 0.0))))))
    body = check_body(g)
    pairs = cpg_pairs(body.tree)
    assert pairs == [(0, 1, 2), (1, 2, 1)]
    params = hinge_params(params_vector(g), gene_ids(g), [h.gene for h in body.hinges])
    W, (x0, x1, x2) = cpg_weights(params, pairs), range(3)
    assert (W[x0, x1], W[x1, x0]) == (4.0, -4.0)  # the ancestor's p₂ = 1.0, not its p₁ or hinge 1's
    assert (W[x1, x2], W[x2, x1]) == (3.0, -3.0)  # hinge 1's p₁ = 0.875
    assert W[x0, x2] == W[x2, x0] == 0.0


def test_cpg_mirrored_pair_couples_each_copy_with_its_own_child_with_the_shared_key():
    """core sides -> hinge 0 (both copies) -> hinge 1: each copy drives its own child with gene 0's
    first-neighbour weight; the copies (siblings on the core, 2 cells apart) are not coupled, so
    equal parameters give equal trajectories."""
    g = core(sides=_cpg_hinge(0, (0.9, 0.75, 0.1), attachment=_cpg_hinge(1, (0.2, 0.3, 0.6))))
    body = check_body(g)
    assert [(h.gene, h.mirrored) for h in body.hinges] == [(0, False), (1, False),
                                                           (0, True), (1, True)]
    pairs = cpg_pairs(body.tree)
    assert pairs == [(0, 1, 1), (2, 3, 1)]
    params = hinge_params(params_vector(g), gene_ids(g), [h.gene for h in body.hinges])
    W = cpg_weights(params, pairs)
    assert W[0, 1] == W[2, 3] == 2.0 and W[1, 0] == W[3, 2] == -2.0  # 8 · 0.75 − 4, gene 0's key
    targets = episode_targets("cpg", params, body, False, 60)
    np.testing.assert_array_equal(targets[:, 0], targets[:, 2])
    np.testing.assert_array_equal(targets[:, 1], targets[:, 3])
    assert np.ptp(targets[:, 1]) > 0.1


def test_cpg_pairs_number_only_the_placed_hinges():
    """A subtree skipped by a collision holds hinge 1: the physical hinges are genes 0 and 2, and
    the pair is numbered (0, 1) among them."""
    g = core(front=hinge(0, attachment=brick(front=hinge(2))),
             sides=brick(right=brick(right=brick(front=hinge(1)))))
    body = check_body(g)
    assert [h.gene for h in body.hinges] == [0, 2] and gene_ids(g) == (0, 1, 2)
    assert cpg_pairs(body.tree) == [(0, 1, 2)]


def test_cpg_weight_matrix():
    params = np.array([[1.0, 0.5, 0.0], [0.75, 0.25, 1.0], [0.0, 1.0, 0.5]])
    # pairs (0,1,1), (0,2,2), (1,2,1)
    chain = core(front=hinge(0, attachment=hinge(1, attachment=hinge(2))))
    W = cpg_weights(params, cpg_pairs(develop(chain).tree))
    x, y = [0, 1, 2], [3, 4, 5]
    np.testing.assert_array_equal(W[x, y], [4.0, 2.0, -4.0])
    np.testing.assert_array_equal(W[y, x], [-4.0, -2.0, 4.0])
    assert W[0, 1] == 0.0 and W[1, 0] == -0.0  # w_0^1 = 8·0.5 − 4
    assert W[0, 2] == -4.0 and W[2, 0] == 4.0  # w_0^2
    assert W[1, 2] == -2.0 and W[2, 1] == 2.0  # w_1^1
    assert not W[3:, 3:].any()  # y neurons are not coupled to each other


def test_cpg_rk4_from_the_authors_initial_state_matches_solve_ivp():
    rng = np.random.default_rng(3)
    params = rng.uniform(0.3, 0.7, size=(4, 3))  # moderate weights
    pairs = cpg_pairs(develop(core(front=hinge(0,
                                               attachment=brick(front=hinge(1, attachment=hinge(2)),
                                                                  up=hinge(3))))).tree)
    assert pairs == [(0, 1, 2), (0, 3, 2), (1, 2, 1)]
    W = cpg_weights(params, pairs)
    n_calls = 40
    states = cpg_states(W, n_calls, clip=False)
    times = CONTROL_PERIOD * np.arange(1, n_calls + 1)
    # x = +½√2, y = −½√2 (Revolve2's make_uniform_state)
    start = 0.5 * math.sqrt(2) * np.repeat([1.0, -1.0], 4)
    exact = solve_ivp(lambda t, s: W @ s, (0, times[-1]), start,
                      t_eval=times, rtol=1e-12, atol=1e-12, method="DOP853").y.T
    np.testing.assert_allclose(states, exact, atol=1e-4)
    assert np.abs(exact).max() > 0.1
    targets = cpg_targets(params, pairs, n_calls)
    clipped = cpg_states(W, n_calls)
    assert np.abs(clipped).max() <= 1.0
    np.testing.assert_allclose(targets, clipped[:, :4] * JOINT_LIMIT)


def test_episode_targets_and_hinge_params():
    g = core(front=hinge(4, attachment=brick(sides=hinge(9))))
    body = develop(g)
    assert [(h.gene, h.mirrored) for h in body.hinges] == [(4, False), (9, False), (9, True)]
    vector = np.array([0.1, 0.2, 0.3, 0.5, 0.0, 0.5])  # gene_ids (4, 9)
    params = hinge_params(vector, (4, 9), [h.gene for h in body.hinges])
    np.testing.assert_array_equal(params, [[0.1, 0.2, 0.3], [0.5, 0.0, 0.5], [0.5, 0.0, 0.5]])
    sine = episode_targets("sine", params, body, True, 10)
    np.testing.assert_allclose(sine[:, 1], -sine[:, 2], atol=1e-12)  # mirrored copy in anti-phase
    cpg = episode_targets("cpg", params, body, True, 10)
    np.testing.assert_array_equal(cpg, cpg_targets(params, [(0, 1, 2), (0, 2, 2)], 10))
    with pytest.raises(ValueError):
        episode_targets("ann", params, body, True, 10)


### terrains.py: the authors' height fields (SPEC §4), against MuJoCo's own compiled copy of them

AUTHORS_TERRAINS = np.load(DATA / "authors_terrains.npz")
AUTHORS_EPISODES = json.loads((DATA / "authors_episodes.json").read_text())


@pytest.mark.parametrize("name", TERRAINS)
def test_terrain_is_the_authors_field_bit_for_bit(name):
    """The heights as the fork wrote them into hfield_data, its size, place and yaw, as MuJoCo 2.3.7
    compiled them in the fork's scene (data/authors_terrains.npz)."""
    ground = terrain(name)
    np.testing.assert_array_equal(ground.heights, AUTHORS_TERRAINS[f"{name}_data"])
    assert ground.heights.dtype == np.float32
    assert ground.size == tuple(AUTHORS_TERRAINS[f"{name}_size"])
    assert ground.pos == tuple(AUTHORS_TERRAINS[f"{name}_pos"])
    assert terrains.SCENE_QUAT == tuple(AUTHORS_TERRAINS[f"{name}_quat"])


@pytest.mark.parametrize("name", TERRAINS)
def test_compiled_field_holds_the_written_heights(name):
    robot = compile_robot(PENGUIN["body"], name)
    np.testing.assert_array_equal(robot.model.hfield_data, terrain(name).heights.ravel())
    np.testing.assert_array_equal(robot.model.hfield_size[0], terrain(name).size)


def _surface(name):
    """z of the compiled terrain's surface under (x, y) of the world, by a ray from above (−inf:
    none); the terrain alone, its heights written as compile_robot writes them."""
    assets, geoms = terrains.terrain_mjcf(terrain(name))
    model = mujoco.MjModel.from_xml_string(
            f"<mujoco><asset>{assets}</asset><worldbody>{geoms}</worldbody></mujoco>")
    model.hfield_data[:] = terrain(name).heights.ravel()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geom = np.zeros(1, dtype=np.int32)

    def height(x, y, top=10.0):
        distance = mujoco.mj_ray(model, data, np.array([x, y, top]), np.array([0, 0, -1.0]), None,
                                 1, -1, geom)
        return top - distance if distance >= 0 else -np.inf
    return height


def test_flat_field_extent():
    height = _surface("flat")
    for x, y in [(0, -0.99), (2.99, 0), (-2.99, 0), (0, 38.99), (1, 20)]:
        assert height(x, y) == pytest.approx(0.0, abs=1e-12)
    for x, y in [(3.01, 0), (-3.01, 0), (0, -1.01), (0, 39.01)]:
        assert height(x, y) == -np.inf  # nothing there: a robot can fall off


VERTEX_SPACING = 20 / 49  # m; hills and steps: 50 vertices over 20 m along y


def test_hills_ridges_along_world_y():
    """Ten one-vertex ridges of 0.2 m, every fifth vertex from the far end; none within 0.9 of the
    field's rows, so the first stands at world y = 19 − 45·20/49 ≈ 0.633 m."""
    height = _surface("hills")
    peaks = 19.0 - VERTEX_SPACING * np.arange(5, 46, 5)  # (and one on the far edge, y = 19)
    assert peaks.min() == pytest.approx(0.633, abs=1e-3)
    for x in (-2.9, 0.0, 2.9):
        for peak in peaks:
            # (a ray exactly on a vertex row may slip)
            assert height(x, peak + 1e-7) == pytest.approx(0.2, abs=1e-6)
            # triangular flanks
            assert height(x, peak - VERTEX_SPACING / 2) == pytest.approx(0.1, abs=1e-6)
            assert height(x, peak + 2 * VERTEX_SPACING) == pytest.approx(0.0, abs=1e-6)
    assert height(0.0, 0.0) == pytest.approx(0.0, abs=1e-12)


def test_steps_climb_from_the_start():
    height = _surface("steps")
    assert height(0.0, 0.0) == pytest.approx(0.0, abs=1e-12)
    # mid-cell, far end first
    treads = [height(1.0, 19.0 - VERTEX_SPACING * (j + 0.5)) for j in range(49)]
    assert (treads[-1] == pytest.approx(0.0, abs=1e-6)
            and max(treads) == pytest.approx(2.25, abs=1e-6))
    # higher further on
    assert all(later <= earlier + 1e-9 for earlier, later in zip(treads, treads[1:]))
    assert sorted(set(np.round(treads, 6)))[:3] == [0.0, 0.125, 0.25]  # ramps between 0.25 m treads


def test_rugged_field_walls_and_start_zone():
    ground = terrain("rugged")
    height = _surface("rugged")
    x, y = terrains.world_x_of_columns(ground), terrains.world_y_of_rows(ground)
    walls = [int(np.argmin(np.abs(x - w))) for w in (2.93, -3.13)]
    assert walls == [35, 65]
    np.testing.assert_array_equal(ground.heights[:, walls] * ground.size[2], np.float32(2.0) * 0.3)
    start = y < 0.62
    assert (start.sum() == 9
            and np.all(ground.heights[np.ix_(start, np.setdiff1d(np.arange(100), walls))] == 0))
    noise = ground.heights[~start][:, np.setdiff1d(np.arange(100), walls)] * ground.size[2]
    assert (noise.min() == pytest.approx(-0.1458, abs=1e-4)
            and noise.max() == pytest.approx(0.1355, abs=1e-4))
    # the compiled surface passes through every vertex (mj_ray finds those above 0)
    for r in range(3, 90, 5):
        for c in [c for c in range(2, 99, 7) if ground.heights[r, c] > 0]:
            assert height(x[c], y[r]) == pytest.approx(ground.heights[r, c] * 0.3, abs=1e-6)
    assert height(x[35], 5.0) == pytest.approx(0.6, abs=1e-6)


def test_pnoise2_is_gradient_noise():
    """0 on the integer lattice (one octave), bounded and not flat between; its fBm is normalised by
    the sum of the amplitudes, so that 10 octaves stay within [−1, 1]."""
    lattice = np.arange(-3.0, 40.0, dtype=np.float32)
    assert np.all(terrains.noise2(*np.meshgrid(lattice, lattice)) == 0.0)
    points = np.random.default_rng(1).random((2, 10_000)).astype(np.float32) * 30
    one = terrains.noise2(*points)
    assert np.abs(one).max() <= 1.0 and one.std() > 0.1
    fbm = terrains.pnoise2(*points, 10)
    assert np.abs(fbm).max() <= 1.0 and 0.05 < fbm.std() < one.std()


def test_a_genotype_of_the_authors_database_is_shown_as_their_body_with_their_brain(tmp_path):
    """--show of an authors' body row, alone or with its brain row: the authors' developed body, the
    brain's parameters (0.5 each without one); a malformed brain is refused by name."""
    entry = json.loads((DATA / "authors_bodies.json").read_text())["bodies"][0]
    serialized = entry["genotype"]
    genes = genotype.gene_ids(genotype.from_authors(serialized, "sine"))
    values = [(round(0.1 * (k + 1), 1), 0.25, 0.75) for k in range(len(genes))]
    brain = ";".join(f"{uuid.UUID(int=g)}:{','.join(map(str, v))}" for g, v in zip(genes, values))
    config = dataclasses.replace(evolution.PAPER, duration=0.4)
    (tmp_path / "body.json").write_text(json.dumps(serialized))
    (tmp_path / "row.json").write_text(json.dumps({"serialized_body": json.dumps(serialized),
                                                   "serialized_brain": brain}))
    alone = render.json_subject(str(tmp_path / "body.json"), config, None, 0)
    with_brain = render.json_subject(str(tmp_path / "row.json"), config, None, 0)
    expected = develop(genotype.from_authors(serialized, "sine")).tree
    assert alone.tree == with_brain.tree == expected
    params = genotype.authors_brain(brain)
    assert [params[g] for g in genes] == values
    own = genotype.params_vector(genotype.from_authors(serialized, "sine", params))
    assert not np.array_equal(alone.targets, with_brain.targets)
    assert with_brain.targets.shape == (
            n_control_calls(0.4), len(develop(genotype.from_authors(serialized, "sine")).hinges))
    assert own.tolist() == [v for triple in values for v in triple]
    with pytest.raises(ValueError, match="is not UUID:a,p,o"):
        genotype.authors_brain("not-a-uuid:0.1,0.2,0.3")
    with pytest.raises(ValueError, match="needs 3 values"):
        genotype.authors_brain(f"{uuid.UUID(int=0)}:0.1,0.2")


def test_pnoise2_equals_the_noise_package():
    """The C package itself, where it is installed (an optional test oracle: pip install noise)."""
    noise = pytest.importorskip("noise", reason="the noise package (pip install noise) is the "
                                "oracle of this test")
    points = np.random.default_rng(2).random((2, 500)) * 60
    ours = terrains.pnoise2(points[0], points[1], 10)
    theirs = [noise.pnoise2(float(a), float(b), 10) for a, b in points.T]
    np.testing.assert_array_equal(ours, theirs)


### simulation.py: the robot model against the Revolve2 oracle (SPEC §2)

# Revolve2's world is ours: the same 180° yaw of the robot (terrains.SCENE_QUAT)
REVOLVE2_TO_OURS = np.eye(3)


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


def revolve2_hinge_joints(robot, revolve2):
    """For each of our hinges (pre-order), the joint id of the same hinge in Revolve2's model: the
    one whose anchor is at the same place in the core's frame (Revolve2 orders its joints
    otherwise)."""
    model, data = spawned(robot)
    ref_model, ref_data = revolve2
    core = ref_data.body("mbs1/")
    R, p = core.xmat.reshape(3, 3), core.xpos
    theirs = [j for j in range(ref_model.njnt)
              if ref_model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    joints = []
    ours = data.body("core").xmat.reshape(3, 3)
    for i in range(robot.n_hinges):
        anchor = ours.T @ (data.joint(f"hinge{i}").xanchor - data.body("core").xpos)
        distance, j = (min((np.linalg.norm(R.T @ (ref_data.xanchor[j] - p) - anchor),
                            j) for j in theirs))
        assert distance < 1e-9
        joints.append(j)
    assert len(set(joints)) == robot.n_hinges
    return joints


def revolve2_body_pairs(robot, revolve2):
    """(our body id, Revolve2's body id) for the core and every hinge body, with their frames
    checked to coincide in the core's frame."""
    model, data = spawned(robot)
    ref_model, ref_data = revolve2
    core = ref_data.body("mbs1/")
    pairs = [(robot.core, core.id)]
    pairs += [(model.body(f"hinge{i}").id, ref_model.jnt_bodyid[j])
              for i, j in enumerate(revolve2_hinge_joints(robot, revolve2))]
    R, ours_core = core.xmat.reshape(3, 3), data.body("core").xmat.reshape(3, 3)
    for ours, theirs in pairs:
        np.testing.assert_allclose(ours_core.T @ data.xmat[ours].reshape(3, 3),
                                   R.T @ ref_data.xmat[theirs].reshape(3, 3), atol=1e-12)
    return pairs


def full_inertia(model, body):
    """The (3, 3) inertia tensor of a body about its centre of mass, in the body's frame (the
    principal axes' order and signs in body_iquat are not unique)."""
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, model.body_iquat[body])
    R = R.reshape(3, 3)
    return R @ np.diag(model.body_inertia[body]) @ R.T


def test_penguin_masses_match_revolve2(penguin_on_plane):
    reference = PENGUIN["compiled_model_from_revolve2"]
    model = penguin_on_plane.model
    robot_bodies = [b for b in range(model.nbody) if model.body_rootid[b] == model.body("core").id]
    masses = model.body_mass[robot_bodies]
    assert len(masses) == len(reference["body_masses_kg"]) == 1 + PENGUIN["hinges"]
    np.testing.assert_allclose(sorted(masses), sorted(reference["body_masses_kg"]), rtol=0,
                               atol=1e-6)
    assert abs(masses.sum() - reference["total_robot_mass_kg"]) < 1e-6
    # density-derived root
    assert abs(model.body("core").mass[0] - reference["body_masses_kg"][0]) < 1e-6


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
    theirs_com = sorted(tuple(np.round(REVOLVE2_TO_OURS @ ref_data.xipos[b],
                                       9)) + (round(ref_model.body_mass[b], 9),)
                        for b in range(1, ref_model.nbody) if ref_model.body_mass[b] > 0)
    np.testing.assert_allclose(ours_com, theirs_com, atol=1e-12)


INERTIA_ATOL = 1e-12  # kg·m² (inertias are 1e-5…4e-4): the same digits as Revolve2's saved model


def test_penguin_inertials_equal_revolve2s(penguin_on_plane, revolve2):
    """Every body's mass, centre of mass and full inertia tensor (SPEC §2: Revolve2's formula, its
    7-digit URDF, MuJoCo's eigen-decomposition, 6-digit saved model) are Revolve2's."""
    model, ref_model = penguin_on_plane.model, revolve2[0]
    pairs = revolve2_body_pairs(penguin_on_plane, revolve2)
    assert len(pairs) == 1 + PENGUIN["hinges"]
    for ours, theirs in pairs:
        assert abs(model.body_mass[ours] - ref_model.body_mass[theirs]) < 1e-12
        np.testing.assert_allclose(model.body_ipos[ours], ref_model.body_ipos[theirs], rtol=0,
                                   atol=1e-12)
        np.testing.assert_allclose(full_inertia(model, ours), full_inertia(ref_model, theirs),
                                   rtol=0, atol=INERTIA_ATOL)
    worst = max(np.abs(full_inertia(model, ours) - full_inertia(ref_model, theirs)).max()
                for ours, theirs in pairs)
    assert worst == 0.0  # measured: bit for bit, the root's density-derived inertia included


def _same_quat(q1, q2):
    return min(np.abs(q1 - q2).max(), np.abs(q1 + q2).max())


def test_penguin_bodies_geoms_and_joint_range_are_revolve2s_numbers(penguin_on_plane, revolve2):
    """Body and geom frames and box sizes, in each body's frame, are the numbers of Revolve2's
    saved model (6 significant digits): equal to the last bit, as is the joint range (1.0472
    rad)."""
    model, ref_model = penguin_on_plane.model, revolve2[0]
    for ours, theirs in revolve2_body_pairs(penguin_on_plane, revolve2):
        if ours != penguin_on_plane.core:  # the root's frame is Revolve2's rotated 180° about z
            np.testing.assert_array_equal(model.body_pos[ours], ref_model.body_pos[theirs])
            assert _same_quat(model.body_quat[ours], ref_model.body_quat[theirs]) == 0.0
        our_geoms = np.flatnonzero(model.geom_bodyid == ours)
        their_geoms = np.flatnonzero(ref_model.geom_bodyid == theirs)
        assert len(our_geoms) == len(their_geoms)
        for g in our_geoms:
            h = min(their_geoms,
                    key=lambda h: np.abs(model.geom_pos[g] - ref_model.geom_pos[h]).max())
            np.testing.assert_array_equal(model.geom_pos[g], ref_model.geom_pos[h])
            np.testing.assert_array_equal(model.geom_size[g], ref_model.geom_size[h])
            assert _same_quat(model.geom_quat[g], ref_model.geom_quat[h]) == 0.0
    np.testing.assert_array_equal(model.jnt_range[1:], ref_model.jnt_range[1:])


def test_revolve2_number_is_the_saved_xml_format():
    assert revolve2_number(1.047197551) == 1.0472 and revolve2_number(0.0165891 / 2) == 0.00829455
    assert (revolve2_number(6.030951e-05) == 6.03095e-05
            and revolve2_number(0.7071067811865476) == 0.707107)
    assert revolve2_number(3e-17) == 0.0 and revolve2_number(-0.9999999999999999) == -1.0


def test_penguin_joints_and_actuators(penguin_on_plane):
    model = penguin_on_plane.model
    assert penguin_on_plane.n_hinges == PENGUIN["hinges"] == model.njnt - 1
    for i in range(penguin_on_plane.n_hinges):
        joint = model.joint(f"hinge{i}")
        assert joint.range[1] == revolve2_number(JOINT_LIMIT) == 1.0472  # as Revolve2's saved model
        assert joint.armature[0] == 0.02
        assert joint.damping[0] == 0.0 and joint.frictionloss[0] == 0.0
        position, velocity = (model.actuator(f"hinge{i}_position"),
                              model.actuator(f"hinge{i}_velocity"))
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
    core, yaw = data.body("core").xpos, data.body("core").xmat.reshape(3, 3)
    # Revolve2's identity pose: a 180° yaw
    np.testing.assert_array_equal(yaw, np.diag([-1.0, -1.0, 1.0]))
    joint = lambda i: data.joint(f"hinge{i}")
    np.testing.assert_allclose(yaw.T @ (joint(0).xanchor - core), [0.0445 + 0.034525, 0, 0],
                               atol=1e-12)
    np.testing.assert_allclose(yaw.T @ (joint(1).xanchor - core),
                               [0.0445 + 2 * 0.034525 + 0.04915, 0, 0], atol=1e-12)
    np.testing.assert_allclose(yaw.T @ (joint(2).xanchor - core), [0, 0.0445 + 0.034525, 0],
                               atol=1e-12)
    np.testing.assert_allclose(np.abs(joint(0).xaxis), [0, 1, 0], atol=1e-12)  # pitches up and down
    # rolled π/2: swings sideways
    np.testing.assert_allclose(np.abs(joint(1).xaxis), [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(np.abs(joint(2).xaxis), [1, 0, 0], atol=1e-12)


@pytest.mark.parametrize("terrain,clearance", [("plane", 0.0)] + [(t, 0.1) for t in TERRAINS])
def test_spawn_lowest_point_and_joints_at_zero(terrain, clearance):
    robot = compile_robot(PENGUIN["body"], terrain)
    model, data = spawned(robot)
    assert abs(revolve2_aabb_z(model, data)[0] - clearance) < 1e-12
    np.testing.assert_array_equal(data.qpos[7:], 0.0)
    np.testing.assert_allclose(data.body("core").xpos[:2], 0.0)


def fork_penguin_targets(n_hinges, n_calls):
    """The controller of data/authors_episodes.json as its text says, written out here: amplitude
    0.8, offset 0, phase (i·π/2) mod 2π for hinge i, t advanced by 0.05·4 after every call."""
    targets, t = np.empty((n_calls, n_hinges)), 0.0
    for k in range(n_calls):
        targets[k] = [0.8 * math.sin(t + (i * math.pi / 2) % (2 * math.pi)) + 0
                      for i in range(n_hinges)]
        t += 0.05 * 4
    return np.clip(targets, -JOINT_LIMIT, JOINT_LIMIT)


# The penguin's episodes under MuJoCo 4.0.1 (this package's model, fields and loop): how far they
# move from the authors' 2.3.7 episodes (data/authors_episodes.json) is printed by the test.
PENGUIN_ON_FIELDS_401 = {"flat": 1.094514368645756, "hills": 0.14207906670689605,
                         "steps": 0.5506522264833589, "rugged": 0.8507074197878463}


@pytest.mark.mujoco_version
@pytest.mark.slow
@pytest.mark.parametrize("episode", AUTHORS_EPISODES["episodes"], ids=lambda e: e["terrain"])
def test_penguin_episode_is_the_authors_fork_bit_for_bit(episode):
    """The penguin on each of the authors' terrains, 30 s, by this package's model, terrain and
    episode loop: under MuJoCo 2.3.7 the core's first and last positions and the fitness are the
    authors' fork's, bit for bit; under another MuJoCo the test pins that version's own episode and
    prints the difference."""
    robot = compile_robot(PENGUIN["body"], episode["terrain"])
    result = run_episode(robot, fork_penguin_targets(robot.n_hinges, n_control_calls(30.0)), 30.0)
    assert result.trajectory[0].tolist() == episode["begin_pos"]
    if mujoco.__version__ == numeric_platform.AUTHORS_MUJOCO:
        assert result.trajectory[-1].tolist() == episode["end_pos"]
        assert result.fitness == episode["forward_displacement_y"] and result.reason == "ok"
    else:
        print(f"MuJoCo {mujoco.__version__}: {result.fitness!r} m against the authors' "
              f"{episode['forward_displacement_y']!r} m "
              f"({result.fitness / episode['forward_displacement_y'] - 1:+.1%})")
        assert result.fitness == PENGUIN_ON_FIELDS_401[episode["terrain"]], result.fitness


def xy_displacement(episode):
    return float(np.linalg.norm(episode.trajectory[-1, :2] - episode.trajectory[0, :2]))


@pytest.mark.slow
def test_revolve2_xml_through_our_episode_loop_gives_revolve2s_displacement(
        penguin_on_plane, revolve2):
    """Revolve2's own model, run by run_episode (its control and sampling instants, data.xpos of
    the core): 1.559296580785 m against Revolve2's 1.559296580784 (mujoco 4.0.1), printed to 12
    decimals. Sampling qpos instead of xpos would give 1.559296585555 m (+4.8e-9 m)."""
    ref_model, ref_data = revolve2
    joints = revolve2_hinge_joints(penguin_on_plane, revolve2)
    # the position servos
    position = [next(a for a in range(ref_model.nu) if ref_model.actuator_trnid[a, 0] == j
                     and ref_model.actuator_biasprm[a, 1] != 0) for j in joints]
    core = ref_model.body("mbs1/")
    xml_robot = Robot(ref_model, ref_data, len(joints), np.array(position),
                      slice(ref_model.jnt_qposadr[core.jntadr[0]],
                            ref_model.jnt_qposadr[core.jntadr[0]] + 3), core.id)
    episode = run_episode(xml_robot, penguin_fixture_targets(len(joints), n_control_calls(30.0)))
    expected = PENGUIN["episode"]["xy_displacement_m"]["mujoco_" + mujoco.__version__]
    assert episode.trajectory.shape == (151, 3) and not episode.failed
    assert abs(xy_displacement(episode) - expected) < 1e-9, xy_displacement(episode)


@pytest.mark.slow
def test_penguin_displacement_on_plane_matches_revolve2(penguin_on_plane):
    """Our model of the penguin (compiled from data/penguin.json): 1.559296580785 m with mujoco
    4.0.1, Revolve2's 1.559296580784 m (+4e-13 relative; the bar is 0.1 %)."""
    targets = penguin_fixture_targets(penguin_on_plane.n_hinges, n_control_calls(30.0))
    episode = run_episode(penguin_on_plane, targets)
    assert episode.trajectory.shape == (151, 3) and not episode.failed
    start = np.array(PENGUIN["episode"]["start_core_position_m"])
    np.testing.assert_allclose(episode.trajectory[0], start, atol=1e-12)
    expected = PENGUIN["episode"]["xy_displacement_m"]["mujoco_" + mujoco.__version__]
    # SPEC's bar
    assert abs(xy_displacement(episode) - expected) / expected < 1e-3, xy_displacement(episode)
    # what the model achieves
    assert abs(xy_displacement(episode) - expected) < 1e-9, xy_displacement(episode)


### simulation.py: episodes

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
    # along world +y
    assert first.fitness == again.fitness == first.trajectory[-1, 1] - first.trajectory[0, 1]
    assert not np.array_equal(first.trajectory, other.trajectory)


def test_control_schedule_and_clipping(penguin_on_flat):
    duration = 0.2  # calls at 0.05, 0.10, 0.15 s
    targets = np.full((n_control_calls(duration), penguin_on_flat.n_hinges), 0.3)
    targets[-1] = 5.0
    targets[-1, ::2] = -5.0
    run_episode(penguin_on_flat, targets, duration)
    assert n_control_calls(duration) == 3 and n_control_calls(30.0) == 599
    assert penguin_on_flat.data.time == pytest.approx(duration)
    ctrl = penguin_on_flat.data.ctrl[penguin_on_flat.position_actuators]
    np.testing.assert_array_equal(ctrl[::2], -JOINT_LIMIT)  # clipped on both sides
    np.testing.assert_array_equal(ctrl[1::2], JOINT_LIMIT)
    with pytest.raises(ValueError):
        run_episode(penguin_on_flat, targets[:-1], duration)


def test_robot_pushed_off_the_strip_scores_zero():
    robot = compile_robot(PENGUIN["body"], "flat")
    robot.model.qpos0[robot.root_qpos.start] = 3.6  # beside the strip (x ∈ [−3, 3])
    robot.model.opt.gravity[1] = 3.0  # and pushed forward (+y) while it falls
    duration = 1.6
    episode = run_episode(robot, np.zeros((n_control_calls(duration), robot.n_hinges)), duration)
    assert episode.trajectory[-1, 2] < -1.0 and episode.trajectory[-1, 1] > 1.0
    assert episode.fitness == 0.0 and not episode.failed and episode.reason == simulation.FELL


def test_unstable_model_is_flagged_not_raised(tmp_path, monkeypatch):
    # MuJoCo's default printer would append its warnings to ./MUJOCO_LOG.TXT
    monkeypatch.chdir(tmp_path)
    robot = compile_robot(PENGUIN["body"], "flat")
    robot.model.actuator_gainprm[robot.position_actuators, 0] = 1e12  # absurd position gains
    robot.model.actuator_biasprm[robot.position_actuators, 1] = -1e12
    duration = 2.0
    targets = penguin_fixture_targets(robot.n_hinges, n_control_calls(duration))
    episode = run_episode(robot, targets, duration)
    assert episode.failed and episode.fitness == 0.0 and episode.reason == simulation.UNSTABLE
    nan = run_episode(compile_robot(PENGUIN["body"], "flat"), np.full_like(targets, np.nan),
                      duration)
    assert nan.failed and nan.fitness == 0.0 and nan.reason == simulation.UNSTABLE
    # flagged in the episode, not littered into the folder
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def forward_walk() -> np.ndarray:
    """A smooth walk 1 m forward (world +y) with wobble, its first sample one regular step from the
    origin."""
    t = np.linspace(0.0, 1.0, 151)
    return np.stack([0.1 * np.sin(7 * t), t + t[1], np.full_like(t, 0.05)], axis=1)


def jumped(trajectory: np.ndarray, *at: int) -> np.ndarray:
    """`trajectory` with a 0.5 m forward jump at each sample index of `at`."""
    jumps = trajectory.copy()
    for k in at:
        jumps[k:, 1] += 0.5
    return jumps


def test_fitness_is_the_cores_signed_displacement_along_world_y():
    walk = forward_walk()
    assert judge(walk) == (pytest.approx(1.0), "ok")
    assert judge(-walk * [1, 1, -1])[0] == pytest.approx(-1.0)  # backward scores negative


def test_one_outlier_step_is_tolerated_and_two_score_zero():
    assert judge(jumped(forward_walk(), 80)) == (pytest.approx(1.5), "ok")
    assert judge(jumped(forward_walk(), 80, 120)) == (0.0, "outlier")


def test_falling_off_scores_zero_and_is_the_reason_given_first():
    fell = forward_walk()
    fell[-1, 2] = -1.01
    assert judge(fell) == (0.0, "fell")
    fell_with_jumps = jumped(forward_walk(), 80, 120)
    fell_with_jumps[-1, 2] = -1.01
    assert judge(fell_with_jumps) == (0.0, "fell")


def test_outlier_fences_are_quartiles_plus_minus_2_5_iqr_of_steps_from_the_origin():
    """SPEC §3's numbers: steps of 1 and 2 (Q1 = 1, Q3 = 2, so the fences are 1 - 2.5 and
    2 + 2.5 = 4.5)."""
    along_y = lambda steps: np.c_[np.zeros(len(steps)), np.cumsum(steps),  # noqa: E731
                                  np.zeros(len(steps))]
    base = [1.0] * 75 + [2.0] * 74
    # 4.6 the one outlier: Tukey's 1.5 is not
    assert judge(along_y(base + [4.4, 4.6]))[0] == pytest.approx(231.0)
    # ... and 3.0 would keep this one
    assert judge(along_y(base + [4.6, 4.6]))[0] == 0.0
    # the step from the origin (0) is the 2nd outlier
    assert judge(along_y([0.0] + [1.0] * 149 + [3.0]))[0] == 0.0


### simulation.py: Revolve2's control and sampling instants (SPEC §3): the schedule against its loop

from controllers import PAPER_TIMESTEP, SAMPLE_PERIOD, control_steps, step_times  # noqa: E402
from simulation import episode_schedule  # noqa: E402

# Hz: revolve2.standards.simulation_parameters
REVOLVE2_CONTROL_FREQUENCY, REVOLVE2_SAMPLING_FREQUENCY = 20, 5
FREE_BALL = f"""<mujoco><option timestep="{PAPER_TIMESTEP!r}" integrator="RK4"/>
<worldbody><body><freejoint/><geom size="0.1"/></body></worldbody></mujoco>"""


def revolve2_loop(model, data, duration_s, body, on_call=lambda call: None):
    """Revolve2's simulate_scene, step by step: its float tests of data.time, floor/int, one
    mj_step per iteration. Returns (steps before each call, before each sample, data.time before
    each step, data.xpos[body] at every sample)."""
    control_step, sample_step = 1.0 / REVOLVE2_CONTROL_FREQUENCY, 1.0 / REVOLVE2_SAMPLING_FREQUENCY
    last_control = last_sample = 0.0
    calls, samples, times = [], [], []
    mujoco.mj_forward(model, data)
    xpos = [data.xpos[body].copy()]
    while (t := data.time) < duration_s:
        if t >= last_control + control_step:
            last_control = math.floor(t / control_step) * control_step
            on_call(len(calls))
            calls.append(len(times))
        if t >= last_sample + sample_step:
            last_sample = int(t / sample_step) * sample_step
            samples.append(len(times))
            xpos.append(data.xpos[body].copy())
        times.append(t)
        mujoco.mj_step(model, data)
    xpos.append(data.xpos[body].copy())
    return calls, samples, times, np.array(xpos)


def test_revolve2_periods_are_our_constants():
    assert (1.0 / REVOLVE2_CONTROL_FREQUENCY == CONTROL_PERIOD
            and 1.0 / REVOLVE2_SAMPLING_FREQUENCY == SAMPLE_PERIOD)
    assert PHYSICS["paper"].timestep == PAPER_TIMESTEP


@pytest.mark.parametrize("duration", [0.2, 1.0, 2.0, 6.0, 10.0, 30.0])
def test_schedule_is_revolve2s_loop_step_by_step(duration):
    """The replayed data.time (time += timestep, as mj_step does with RK4) and the control and
    sample steps equal those of Revolve2's loop run with MuJoCo."""
    model = mujoco.MjModel.from_xml_string(FREE_BALL)
    calls, samples, times, _ = revolve2_loop(model, mujoco.MjData(model), duration, body=1)
    assert step_times(duration, PAPER_TIMESTEP) == tuple(times)  # bit for bit
    schedule = episode_schedule(duration)
    np.testing.assert_array_equal(schedule.control_steps, calls)
    np.testing.assert_array_equal(control_steps(duration), calls)
    np.testing.assert_array_equal(schedule.sample_steps, samples)
    assert schedule.n_steps == len(times) and n_control_calls(duration) == len(calls)
    assert sum(steps for steps, _, _ in schedule.chunks) == len(times)


def test_schedule_figures():
    """SPEC §3: 599 calls in 30 s, 50 steps apart except two 49- and two 51-step gaps; 151 samples.
    Revolve2's loop makes one step more than duration/timestep for 2 s and 10 s."""
    gaps = Counter(np.diff(control_steps(30.0)).tolist())
    assert (n_control_calls(30.0) == 599 and gaps == {50: 594, 49: 2, 51: 2}
            and control_steps(30.0)[0] == 50)
    assert len(episode_schedule(30.0).sample_steps) + 2 == 151
    assert (n_control_calls(6.0), n_control_calls(10.0), n_control_calls(0.2)) == (119, 199, 3)
    assert [episode_schedule(d).n_steps
            for d in (2.0, 6.0, 10.0, 30.0)] == [2001, 6000, 10001, 30000]


def test_chunked_episode_is_revolve2s_loop_bit_for_bit(penguin_on_flat):
    """run_episode (precomputed schedule, mj_step(nstep=…)) against Revolve2's loop step by step on
    the penguin: the same trajectory to the last bit, and on_period once per control period,
    just before each call (period k ends at call k) and at the end."""
    duration = 2.0
    robot = penguin_on_flat
    targets = penguin_fixture_targets(robot.n_hinges, n_control_calls(duration))
    periods = []
    episode = run_episode(robot, targets, duration,
                          on_period=lambda period, data: periods.append((period, data.time)))

    def write(call):
        robot.data.ctrl[robot.position_actuators] = targets[call]
    mujoco.mj_resetData(robot.model, robot.data)
    calls, _, times, xpos = revolve2_loop(robot.model, robot.data, duration, robot.core, write)
    np.testing.assert_array_equal(episode.trajectory, xpos)
    assert [period for period, _ in periods] == list(range(len(calls) + 1))
    assert [t for _, t in periods] == [times[step] for step in calls] + [robot.data.time]


### gp.py: a naive dense GP (explicit inverse), independent of gp.py (SPEC §7)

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
    noise = rng.choice([1e-10, 2.0], size=n)  # SPEC §7's own and inherited noise, written out
    return X, y, noise


### gp.py: posterior

@pytest.mark.parametrize("dim, n", [(1, 1), (2, 8), (3, 20), (6, 30), (30, 60)])
def test_posterior_equals_naive_dense(dim, n):
    rng = np.random.default_rng(dim * 100 + n)
    X, y, noise = random_problem(rng, dim, n)
    Xs = np.concatenate([rng.random((200, dim)), X + rng.normal(0, 0.05, X.shape)])
    bo = told(dim, X, y, noise)
    mu, sigma = bo.predict(Xs)
    mu_ref, sigma_ref = naive_posterior(X, y, noise, Xs)
    np.testing.assert_allclose(mu, mu_ref, rtol=0, atol=1e-8)
    np.testing.assert_allclose(sigma, sigma_ref, rtol=0, atol=1e-8)
    post = bo.posterior()  # the acquisition, κ = 3 (SPEC §7), in each of its three forms
    np.testing.assert_allclose(gp.ucb(post, Xs), naive_ucb(X, y, noise, Xs), rtol=0, atol=1e-8)
    np.testing.assert_allclose(gp.ucb_with_gradient(post, Xs)[0], naive_ucb(X, y, noise, Xs),
                               rtol=0, atol=1e-8)
    np.testing.assert_allclose(gp.negative_ucb_fitness_units(post, Xs), -(mu_ref + 3.0 * sigma_ref),
                               rtol=0, atol=1e-8)


def test_single_point_standardisation_uses_unit_scale():
    bo = told(3, [[0.2, 0.4, 0.6]], [7.5], [gp.OWN_NOISE])
    mu, sigma = bo.predict([[0.2, 0.4, 0.6], [0.9, 0.9, 0.9]])
    assert mu[0] == pytest.approx(7.5, abs=1e-8)           # interpolated, prior mean 7.5 - 0
    assert sigma[1] == pytest.approx(
            np.sqrt(1 - naive_matern52([[0.2, 0.4, 0.6]], [[0.9] * 3])[0, 0] ** 2
                    / (1 + gp.OWN_NOISE)), abs=1e-8)


def test_empty_optimizer_predicts_prior_and_asks_uniform():
    bo = gp.BayesianOptimizer(4, np.random.default_rng(3), "exact")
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
        # SPEC §7's noises, written out
        its_noise = {"own": 1e-10, "inherited": 2.0}[label]
        reference = naive_posterior(np.vstack([X, x_new]), np.append(y, y_new),
                                    np.append(noise, its_noise), [x_new])
        np.testing.assert_allclose((mu[0], sigma[0]), (reference[0][0], reference[1][0]), rtol=0,
                                   atol=1e-8)
    assert moved["inherited"][0] < 0.8 * moved["own"][0]     # mean pulled less towards y_new
    assert moved["inherited"][1] > 10 * moved["own"][1]      # and less certain there
    assert moved["own"][0] == pytest.approx(abs(y_new - before), rel=1e-6)


def test_exact_points_are_interpolated():
    rng = np.random.default_rng(2)
    X, y, _ = random_problem(rng, 5, 25)
    mu, sigma = told(5, X, y, np.full(25, gp.OWN_NOISE)).predict(X)
    np.testing.assert_allclose(mu, y, rtol=0, atol=1e-6 * np.ptp(y))
    assert np.all(sigma < 1e-4 * np.std(y))


### gp.py: duplicates and near-duplicates (K + diag(1e-10) nearly singular)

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


### gp.py: acquisition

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


### gp.py: optimisation on standard test functions rescaled to [0, 1]^D

branin, hartmann6 = bench.branin, bench.hartmann6  # negated, on [0, 1]^D


def bo_best(objective, dim, seed, budget=30):
    bo = gp.BayesianOptimizer(dim, np.random.default_rng(seed), "exact")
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
        bo = gp.BayesianOptimizer(6, np.random.default_rng(seed), "exact")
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


### gp.py: acquisition (SPEC §7 --acquisition): bayes_opt 2.0.3 as the authors ran it, and exact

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
    high, low = (gp.bayes_opt_local_search(post, np.array([[x0]]), keep="worst")
                 for x0 in (0.2, 0.8))
    assert (abs(high[0][0] - 0.275) < 0.005 and abs(low[0][0] - 0.725) < 0.005
            and low[1] > high[1] + 0.3)
    both = np.array([[0.2], [0.8]])
    # 2.0.3: largest −UCB; 2.0.4
    for keep, expected in (("worst", low), ("best", high)):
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
        for keep_largest, maximise in ((True, gp.authors_maximise_ucb),
                                       (False, gp.bayes_opt_204_maximise_ucb)):
            expected = plain_bayes_opt(post, np.random.default_rng(seed), keep_largest)
            np.testing.assert_allclose(maximise(post, np.random.default_rng(seed)),
                                       expected, rtol=0, atol=1e-12)


def test_acquisition_setting_selects_the_maximiser():
    assert gp.ACQUISITIONS == ("authors", "exact")
    X, y, noise = random_problem(np.random.default_rng(50), 4, 15)
    asked = {}
    for name, maximise in (("authors", gp.authors_maximise_ucb), ("exact", gp.exact_maximise_ucb)):
        bo = told(4, X, y, noise, seed=5, acquisition=name)
        asked[name] = bo.ask()
        np.testing.assert_array_equal(asked[name], maximise(bo.posterior(),
                                                            np.random.default_rng(5)))
    assert not np.array_equal(asked["authors"], asked["exact"])
    with pytest.raises(TypeError):  # no default of its own: evolution.Config's is the package's one
        gp.BayesianOptimizer(4, np.random.default_rng(0))
    assert Config().acquisition == "authors"
    with pytest.raises(ValueError, match="authors, exact"):
        gp.BayesianOptimizer(4, np.random.default_rng(0), acquisition="sklearn")


@pytest.mark.slow
def test_exact_reaches_bayes_opt_204s_ucb():
    # SPEC §7 `exact`: at least bayes_opt 2.0.4's UCB (10 000 random points + 10 L-BFGS-B runs
    # keeping the best) in ≥ 99 % of asks, on random posteriors over D × n, own and inherited noise.
    shortfalls = np.concatenate(list(bench.ucb_shortfalls(per_cell=10, seed=1).values()))
    assert len(shortfalls) == 120
    assert np.mean(shortfalls > bench.SHORTFALL_TOLERANCE) <= 0.01, np.sort(shortfalls)[-5:]


### evolution.py: a tiny run's invariants (SPEC §8-10)

def read_run(path):
    store = ResultsStore.open(path)
    config = store.config()
    individuals = {i: store.individual(i) for i in store.individual_ids()}
    evaluations = {i: store.evaluations(i) for i in individuals}
    populations = {g: store.population(g) for g in range(store.last_generation() + 1)}
    store.close()
    return config, individuals, evaluations, populations


def replay_search(config: Config, generation: int, index: int, inherited: list[dict],
                  own: list[dict]) -> None:
    """A stored search, redone with gp alone: the inherited samples told with noise 2, then each own
    evaluation told with noise 1e-10; every one not given in advance (the genotype's controller, or
    the parent's best under reevaluate) is what ask() proposes from the learning stream of
    (generation, index)."""
    bo = gp.BayesianOptimizer(len(own[0]["params"]), stream(config, generation, index,
                                                            evolution.LEARNING),
                              config.acquisition)
    for e in inherited:
        bo.tell(np.array(e["params"]), e["fitness"], noise=2.0)
    given = 0 if inherited else sum(e["kind"] == evolution.REEVALUATED for e in own) or 1
    for k, e in enumerate(own):
        if k >= given:
            assert bo.ask().tolist() == e["params"], (generation, index, k)
        bo.tell(np.array(e["params"]), e["fitness"], noise=1e-10)


@pytest.fixture(scope="module")
def tiny_whole_run(tmp_path_factory):
    """The TINY runs of every method under both controllers, in one folder (read, never written, by
    its tests)."""
    folder = tmp_path_factory.mktemp("tiny-whole")
    for controller in ("sine", "cpg"):
        run_tiny(folder, "--controller", controller, "--method", "all")
    return folder


@dataclasses.dataclass
class StoredRun:
    """One tiny run's rows, read back (tests of the stored experiment's rules, one rule each)."""
    config: dict
    individuals: dict
    evaluations: dict
    populations: dict
    trajectories: dict

    def own(self, i: int) -> list[dict]:
        return [e for e in self.evaluations[i] if e["kind"] != evolution.INHERITED]

    def inherited(self, i: int) -> list[dict]:
        return [e for e in self.evaluations[i] if e["kind"] == evolution.INHERITED]

    def index(self, i: int) -> int:
        """Offspring j of generation g has id population + (g - 1)·offspring + j; an initial robot
        i, index i."""
        g = self.individuals[i]["generation"]
        return i if g == 0 else i - self.config["population"] - (g - 1) * self.config["offspring"]

    def learned_offspring(self):
        """(id, row, the parent's own evaluations) of each offspring that learned from a parent that
        did."""
        for i, row in self.individuals.items():
            if row["parent"] is not None and self.own(i) and self.own(row["parent"]):
                yield i, row, self.own(row["parent"])


TINY_RUNS = [(controller, method) for controller in ("sine", "cpg") for method in evolution.METHODS]


@pytest.fixture(scope="module", params=TINY_RUNS, ids=[f"{c}-{m}" for c, m in TINY_RUNS])
def stored_run(request, tiny_whole_run):
    controller, method = request.param
    (path,) = [p for p in run_files(tiny_whole_run)
               if os.path.basename(p).startswith(f"{controller}-flat-{method}-")]
    config, individuals, evaluations, populations = read_run(path)
    with ResultsStore.open(path) as store:
        trajectories = {i: store.trajectory(i) for i in individuals}
    assert (config["controller"], config["method"]) == (controller, method)
    return StoredRun(config, individuals, evaluations, populations, trajectories)


@pytest.mark.slow
def test_each_robot_spends_its_budget_exactly_and_nothing_without_hinges(stored_run):
    for i, row in stored_run.individuals.items():
        hinges = develop(from_json(row["genotype"])).hinges
        assert len(stored_run.own(i)) == (stored_run.config["budget"] if hinges else 0)


@pytest.mark.slow
def test_each_search_is_the_bo_loop_redone_by_hand_with_specs_noises(stored_run):
    searches = 0
    for i, row in stored_run.individuals.items():
        if stored_run.own(i):
            replay_search(Config(**stored_run.config), row["generation"], stored_run.index(i),
                          stored_run.inherited(i), stored_run.own(i))
            searches += 1
    assert searches > stored_run.config["population"]


@pytest.mark.slow
def test_fitness_is_the_best_own_evaluation_and_inherited_values_never_count(stored_run):
    for i, row in stored_run.individuals.items():
        assert row["fitness"] == max((e["fitness"] for e in stored_run.own(i)), default=0.0)


@pytest.mark.slow
def test_every_evaluation_has_three_parameters_per_hinge_in_0_1(stored_run):
    for i, row in stored_run.individuals.items():
        assert all(len(e["params"]) == 3 * row["hinges"] for e in stored_run.evaluations[i])
        assert all(0.0 <= p <= 1.0 for e in stored_run.evaluations[i] for p in e["params"])


@pytest.mark.slow
def test_every_evaluation_says_why_it_scored_and_only_ok_scores_non_zero(stored_run):
    for evaluations in stored_run.evaluations.values():
        assert all(e["reason"] in vocabulary.REASONS and e["failed"] == (e["reason"] == "unstable")
                   and (e["reason"] == "ok" or e["fitness"] == 0.0) for e in evaluations)


@pytest.mark.slow
def test_the_best_evaluations_trajectory_is_stored_and_replays(stored_run):
    for i, row in stored_run.individuals.items():
        own = stored_run.own(i)
        assert (stored_run.trajectories[i] is None) == (not own)
        if own:
            best = next(e for e in own if e["fitness"] == row["fitness"])
            evaluate = body_evaluator(from_json(row["genotype"]), Config(**stored_run.config))
            np.testing.assert_array_equal(stored_run.trajectories[i],
                                          evaluate(np.array(best["params"])).trajectory.astype(
                                                  np.float32))


@pytest.mark.slow
def test_inherit_hands_over_the_parents_own_samples_with_their_values(stored_run):
    if stored_run.config["method"] != "inherit":
        # only inherit inherits
        assert not any(stored_run.inherited(i) for i in stored_run.individuals)
        return
    for i, row, parent_own in stored_run.learned_offspring():
        child, parent = (from_json(row["genotype"]),
                         from_json(stored_run.individuals[row["parent"]]["genotype"]))
        inherited = stored_run.inherited(i)
        assert [e["fitness"] for e in inherited] == [e["fitness"] for e in parent_own]
        assert [e["params"] for e in inherited] == [remapped(e["params"], parent, child)
                                                    for e in parent_own]
        assert all(e["kind"] == evolution.OWN for e in stored_run.own(i))


@pytest.mark.slow
def test_reevaluate_starts_with_the_parents_five_best_remapped(stored_run):
    if stored_run.config["method"] != "reevaluate":
        return
    offspring = list(stored_run.learned_offspring())
    for i, row, parent_own in offspring:
        child, parent = (from_json(row["genotype"]),
                         from_json(stored_run.individuals[row["parent"]]["genotype"]))
        # stable: the earlier sample wins ties
        best = sorted(parent_own, key=lambda e: -e["fitness"])[:5]
        own = stored_run.own(i)
        assert [e["params"] for e in own[:5]] == [remapped(e["params"], parent, child)
                                                  for e in best]
        assert all(e["kind"] == evolution.REEVALUATED for e in own[:5])
    assert offspring


@pytest.mark.slow
def test_without_inheritance_evaluation_one_is_the_offsprings_own_controller(stored_run):
    if stored_run.config["method"] != "none":
        return
    offspring = list(stored_run.learned_offspring())
    for i, row, _ in offspring:
        assert stored_run.own(i)[0]["params"] == params_vector(from_json(row["genotype"])).tolist()
    assert offspring


@pytest.mark.slow
def test_the_population_keeps_its_size_and_each_generation_removes_the_oldest(stored_run):
    config, individuals, populations = (stored_run.config, stored_run.individuals,
                                        stored_run.populations)
    assert {len(p) for p in populations.values()} == {config["population"]}
    for g in range(1, len(populations)):
        before, after = set(populations[g - 1]), set(populations[g])
        assert {i for i, r in individuals.items() if r["generation"] == g} <= after
        assert len(before - after) == config["offspring"]
        for removed, kept in itertools.product(before - after, before & after):
            a, b = individuals[removed], individuals[kept]
            assert (a["generation"], a["fitness"]) <= (b["generation"], b["fitness"])


def remapped(params, parent_genotype, child_genotype):
    """Independent statement of SPEC §8's remapping, gene by gene."""
    parent_values = dict(zip(gene_ids(parent_genotype), np.reshape(params, (-1, 3)).tolist()))
    child_values = dict(zip(gene_ids(child_genotype),
                            params_vector(child_genotype).reshape(-1, 3).tolist()))
    return [v for g in gene_ids(child_genotype) for v in parent_values.get(g, child_values[g])]


### evolution.py: same seed, same results: the pinned digest of a tiny whole run

def run_digest(out) -> str:
    """sha256 of the deterministic contents of every run file in `out` (package versions left
    out)."""
    digest = hashlib.sha256()
    for name in sorted(f for f in os.listdir(out) if f.endswith(".sqlite")):
        contents = dump(os.path.join(out, name))
        contents["meta"] = [row for row in contents["meta"] if row[0] != "versions"]
        digest.update(name.encode())
        digest.update(json.dumps(contents, sort_keys=True, default=bytes.hex).encode())
    return digest.hexdigest()


@pytest.mark.mujoco_version
@pytest.mark.slow
@needs_pinned_mujoco
def test_pinned_digest_of_a_tiny_whole_run(tiny_whole_run):
    digest = run_digest(tiny_whole_run)
    assert digest == PINNED_DIGEST, f"the results changed: the new digest is {digest}"


### evolution.py: selection and replacement on hand-made populations (SPEC §9)

def individual(id, generation, fitness):
    return evolution.Individual(id, generation, None, random_genotype(np.random.default_rng(id)),
                                fitness, ())


class Draws:
    """A stand-in generator whose integers() returns fixed indices, recording what was asked."""

    def __init__(self, indices):
        self.indices, self.asked = np.array(indices), []

    def integers(self, high, size):
        self.asked.append((high, size))
        return self.indices[:size]


def test_tournament_draws_size_contestants_with_replacement_and_the_first_drawn_wins_ties():
    population = [individual(i, 0, f) for i, f in enumerate([0.1, 0.9, 0.5, 0.9, 0.3])]
    draws = Draws([2, 2, 0, 4, 2])  # with replacement: 2 drawn three times; 1 and 3 not drawn
    assert evolution.tournament(population, draws, 5).id == 2
    assert draws.asked == [(5, 5)]
    # 3 and 1 tie at 0.9: 3 came first
    assert evolution.tournament(population, Draws([0, 3, 1, 4]), 4).id == 3
    assert evolution.tournament(population, Draws([0, 1, 3]), 3).id == 1
    assert evolution.tournament(population, Draws([4, 0]), 2).id == 4  # only the drawn ones compete
    rng, twin = np.random.default_rng(5), np.random.default_rng(5)
    # with a real generator: the fittest of `size` uniform draws, first among equals
    for _ in range(50):
        drawn = [population[i] for i in twin.integers(len(population), size=3)]
        best = max(d.fitness for d in drawn)
        assert evolution.tournament(population, rng,
                                    3) is next(d for d in drawn if d.fitness == best)


def test_best_controller_is_the_best_own_sample_never_an_inherited_one():
    g = random_genotype(np.random.default_rng(0))
    D = genotype.search_dimension(g)
    inherited = evolution.Sample(np.full(D, 0.8), 9.9, evolution.INHERITED, "ok")
    own = [evolution.Sample(np.full(D, v), f, kind, "ok") for v, f, kind in
           [(0.1, 0.3, evolution.REEVALUATED), (0.2, 0.5, evolution.OWN),
            (0.3, 0.5, evolution.OWN)]]
    individual = evolution.Individual(0, 1, None, g, 0.5, (inherited, *own))
    # the earliest of equals
    np.testing.assert_array_equal(evolution.best_controller(individual), own[1].x)
    # no own sample: the genotype's controller
    bare = evolution.Individual(1, 1, None, g, 0.0, (inherited,))
    np.testing.assert_array_equal(evolution.best_controller(bare), params_vector(g))


def test_survivors_remove_the_oldest_and_the_less_fit_first_within_an_age():
    old = [individual(0, 0, 0.9), individual(1, 0, 0.2), individual(2, 0, 0.5)]
    middle = [individual(3, 1, 0.1), individual(4, 1, 0.1), individual(5, 1, 0.8)]
    young = [individual(6, 2, 0.0), individual(7, 2, 0.0)]
    everyone = young + middle + old  # order of the input does not matter
    # the two less fit of gen 0
    assert [i.id for i in evolution.survivors(everyone, 2)] == [0, 3, 4, 5, 6, 7]
    # all of gen 0, then 3 (tie: lower id)
    assert [i.id for i in evolution.survivors(everyone, 4)] == [4, 5, 6, 7]
    # the young survive even at fitness 0
    assert [i.id for i in evolution.survivors(everyone, 6)] == [6, 7]
    assert [i.id for i in evolution.survivors(everyone, 0)] == list(range(8))


### evolution.py: a killed run resumes identically; --resume refuses other flags

def stored_individuals(path):
    """How many robots a run file being written holds (0 while it cannot be read yet)."""
    try:
        store = ResultsStore.open(path)
    except database.StoreError:
        return 0
    try:
        return len(store.individual_ids())
    except sqlite3.Error:  # the schema is not committed yet
        return 0
    finally:
        store.close()


@pytest.mark.slow
def test_killed_run_resumes_identically(tmp_path):
    """SIGKILL after a seeded number of stored robots (so mid-run, not before or after it), then
    --resume: the file ends up exactly as an uninterrupted run's."""
    flags = [*TINY, "--method", "reevaluate", "--generations", "4", "--workers", "1"]
    reference = run_tiny(tmp_path / "reference", "--method", "reevaluate", "--generations", "4")[0]
    total = 4 + 4 * 2  # population + generations × offspring
    # robots stored when the kill lands
    kill_after = int(np.random.default_rng(11).integers(2, total - 2))
    out = tmp_path / "killed"
    command = [sys.executable, os.path.join(HERE, "reproduce.py"), *flags, "--out", str(out)]
    process = subprocess.Popen(command, cwd=HERE)
    path = os.path.join(out, os.path.basename(reference))
    deadline = time.time() + 120
    while (stored_individuals(path) < kill_after and process.poll() is None
           and time.time() < deadline):
        time.sleep(0.005)
    process.send_signal(signal.SIGKILL)
    process.wait()
    store = ResultsStore.open(path)
    stored, last = len(store.individual_ids()), store.last_generation()
    store.close()
    assert kill_after <= stored < total and (last is None
                                             or last < 4), "the kill did not land mid-run"
    assert subprocess.run([*command, "--resume"], cwd=HERE).returncode == 0
    assert dump(path) == dump(reference)


@pytest.mark.slow
def test_resume_refuses_other_flags_and_skips_complete_runs(tmp_path):
    path = run_tiny(tmp_path, "--method", "none")[0]
    before = dump(path)
    assert reproduce.main([*TINY, "--method", "none", "--out", str(tmp_path), "--resume",
                           "--budget", "7"]) == 2
    assert reproduce.main([*TINY, "--method", "none", "--out", str(tmp_path)]) == 2
    assert reproduce.main([*TINY, "--method", "none", "--out", str(tmp_path), "--resume"]) == 0
    assert dump(path) == before


def test_resume_of_a_missing_file_says_it_starts_a_new_run(tmp_path, capsys):
    assert reproduce.main([*TINY, "--method", "none", "--generations", "0", "--out",
                           str(tmp_path), "--resume"]) == 0
    assert "no such results file yet: --resume starts it as a new run" in capsys.readouterr().out
    assert os.path.exists(tmp_path / "sine-flat-none-run00.sqlite")


### execution.py: workers and Dask clusters do not change results

@pytest.mark.slow
def test_workers_do_not_change_results(tmp_path):
    one = run_tiny(tmp_path / "one", "--method", "inherit", workers=1)
    two = run_tiny(tmp_path / "two", "--method", "inherit", workers=2)
    assert dump(one[0]) == dump(two[0])


@pytest.mark.slow
def test_dask_cluster_gives_identical_results(tmp_path):
    distributed = pytest.importorskip("distributed",
                                      reason="the optional extra 'distributed' is not installed")
    local = run_tiny(tmp_path / "local", "--method", "reevaluate")[0]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None, processes=True) as cluster:
        dask = run_tiny(tmp_path / "dask", "--method", "reevaluate", "--scheduler",
                        cluster.scheduler_address)[0]
        # (this process's scheduler)
        learned = cluster.scheduler.task_prefixes["learn"].state_counts["forgotten"]
    assert dump(local) == dump(dask)
    with ResultsStore.open(dask) as store:
        # every robot learned on the cluster's workers
        assert learned == len(store.individual_ids()) > 0


@pytest.mark.slow
def test_dask_workers_on_another_numeric_platform_are_refused_before_anything_is_written(
        tmp_path, capsys):
    distributed = pytest.importorskip("distributed",
                                      reason="the optional extra 'distributed' is not installed")
    # an older node's kernels
    elsewhere = {numeric_platform.SWITCH: "native", "OPENBLAS_CORETYPE": "Sandybridge"}
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None, processes=True, env=elsewhere) as cluster:
        code = reproduce.main([*TINY, "--method", "none", "--out", str(tmp_path), "--scheduler",
                               cluster.scheduler_address])
    assert code == 2
    assert_one_line(capsys.readouterr().err, "computes on another numeric platform", "Sandybridge",
                    "OPENBLAS_CORETYPE=Haswell")
    assert not os.listdir(tmp_path)


def test_a_scheduler_that_cannot_be_reached_is_one_line(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed", reason="the optional extra 'distributed' is not installed")
    monkeypatch.setattr(execution, "SCHEDULER_TIMEOUT", 1.0)
    assert reproduce.main([*TINY, "--out", str(tmp_path), "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert_one_line(capsys.readouterr().err, "tcp://127.0.0.1:1", "cannot reach")
    assert not os.listdir(tmp_path)


DASK_CLI = (sys.executable, "-m")  # + distributed.cli.dask_scheduler or dask_worker


@pytest.mark.slow
@pytest.mark.parametrize("lacking", ["scheduler", "workers"])
def test_dask_scheduler_or_worker_without_the_package_is_a_one_line_error(tmp_path, lacking):
    distributed = pytest.importorskip("distributed",
                                      reason="the optional extra 'distributed' is not installed")
    bare = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    with_package = dict(bare, PYTHONPATH=HERE)
    file = tmp_path / "scheduler.json"
    started = []
    try:
        started.append(subprocess.Popen([*DASK_CLI, "distributed.cli.dask_scheduler", "--host",
                                         "127.0.0.1", "--port", "0", "--no-dashboard",
                                         "--scheduler-file", str(file)], cwd=tmp_path,
                                        env=bare if lacking == "scheduler" else with_package,
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        for _ in range(600):
            if file.exists() and file.stat().st_size:
                break
            time.sleep(0.1)
        started.append(subprocess.Popen([*DASK_CLI, "distributed.cli.dask_worker",
                                         "--scheduler-file", str(file), "--nthreads", "1",
                                         "--no-dashboard"], cwd=tmp_path,
                                        env=bare if lacking == "workers" else with_package,
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        address = json.loads(file.read_text())["address"]
        with distributed.Client(address) as client:
            client.wait_for_workers(1, timeout=120)
        shown = subprocess.run([sys.executable, "reproduce.py", "--population",
                                "4", "--offspring", "2", "--generations", "1", "--budget", "4",
                                "--duration", "0.4", "--method", "none",
                                "--quiet", "--out", str(tmp_path / "runs"), "--scheduler", address],
                               cwd=HERE, env=with_package, capture_output=True,
                               text=True, timeout=300)
    finally:
        for process in started:
            process.terminate()
            process.wait(timeout=60)
    assert shown.returncode == 2, shown.stderr
    assert shown.stderr == (f"reproduce.py: error: the Dask {lacking} at {address} cannot import "
                            f"this package (No module named 'evolution'): start the scheduler and "
                            f"the workers with PYTHONPATH={HERE}\n")


### execution.py: SIGTERM and SIGHUP stop a run as Ctrl-C does; pool workers never outlive it

def children(pid: int) -> list[int]:
    """Processes whose parent is `pid` (Linux /proc)."""
    found = []
    for entry in filter(str.isdigit, os.listdir("/proc")):
        try:
            fields = pathlib.Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(entry))
    return found


def running(pid: int) -> bool:
    try:
        return pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def start_run(folder, workers: int):
    """A TINY inherit run in a subprocess, returned once it has stored 2 robots (and started its
    workers)."""
    process = subprocess.Popen([*REPRODUCE, *TINY, "--method", "inherit", "--workers",
                                str(workers), "--out",
                                str(folder)], cwd=HERE, stderr=subprocess.PIPE, text=True)
    path = os.path.join(folder, RUN_NAME.format("inherit"))
    deadline = time.time() + 120
    # the pool's workers (and multiprocessing's resource tracker)
    need = workers if workers > 1 else 0
    while (stored_individuals(path) < 2 or len(children(process.pid)) < need) \
            and process.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    return process, path


@pytest.mark.slow
@pytest.mark.skipif(not os.path.isdir("/proc"), reason="finds worker processes in /proc")
@pytest.mark.parametrize("stop, workers", [(signal.SIGTERM, 2), (signal.SIGHUP, 1)])
def test_stop_signals_end_the_run_resumably_and_no_worker_remains(
        stop, workers, tiny_runs, tmp_path):
    process, path = start_run(tmp_path, workers)
    pool = children(process.pid)
    assert len(pool) >= (workers if workers > 1
                         else 0) and process.poll() is None, "the run ended before the signal"
    process.send_signal(stop)
    _, err = process.communicate(timeout=30)
    assert process.returncode == 128 + stop
    assert_one_line(err, f"stopped by {signal.Signals(stop).name}", "--resume")
    deadline = time.time() + 10
    while any(map(running, pool)) and time.time() < deadline:
        time.sleep(0.05)
    assert not any(map(running, pool)), "a worker outlived its run"
    store = ResultsStore.open(path)
    stored, last = len(store.individual_ids()), store.last_generation()
    store.close()
    assert 2 <= stored < 8 and (last is None or last < 2), "the signal did not land mid-run"
    assert subprocess.run([*REPRODUCE, *TINY, "--method", "inherit", "--workers",
                           str(workers), "--out", str(tmp_path), "--resume"], cwd=HERE,
                          capture_output=True).returncode == 0
    assert dump(path) == tiny_runs[1]["inherit"]


@pytest.mark.slow
@pytest.mark.skipif(not os.path.isdir("/proc"), reason="finds worker processes in /proc")
def test_pool_workers_exit_when_the_main_process_is_killed(tmp_path):
    process, _ = start_run(tmp_path, 2)
    pool = children(process.pid)
    assert len(pool) >= 2 and process.poll() is None
    process.kill()
    process.communicate()
    deadline = time.time() + execution.PARENT_CHECK + 15
    while any(map(running, pool)) and time.time() < deadline:
        time.sleep(0.05)
    assert not any(map(running, pool)), "a worker outlived its killed main process"


def test_an_interruption_cancels_queued_jobs_and_keeps_finished_ones():
    handed = []

    def interrupt(n, total):  # Ctrl-C right after the first result was handed over
        time.sleep(0.3)  # meanwhile b finishes, c and d start, e waits in the queue
        raise KeyboardInterrupt
    ran, submitted = [], []
    jobs = [("a", time.sleep, 0.0), ("b", time.sleep, 0.05), ("c", time.sleep, 1.0),
            ("d", time.sleep, 1.0), ("e", ran.append, "e")]

    class Recording(ThreadPoolExecutor):
        def submit(self, function, task):
            submitted.append(task)
            return super().submit(function, task)
    with Recording(2) as pool:
        started = time.perf_counter()
        with pytest.raises(KeyboardInterrupt):
            execution.run_jobs(jobs, execution.Workers(pool, lambda: 2),
                               lambda key, result: handed.append(key), interrupt)
        assert time.perf_counter() - started < 0.9  # c and d, still running, are not waited for
    assert handed == ["a", "b"]  # b had finished: kept
    # e was queued behind c and d, and cancelled: it never ran
    assert "e" in submitted and ran == []


### execution.py: the grid on one pool (runs interleave on shared workers, results as run by run)

LOUD_TINY = [flag for flag in TINY if flag != "--quiet"]


@pytest.mark.slow
def test_a_grid_on_one_pool_equals_its_runs_one_at_a_time(tiny_runs, tmp_path, capsys):
    """The tiny_runs were made one after another (workers 1); on 2 workers the second run starts
    while the first is still learning its initial population, and every file comes out the same."""
    assert reproduce.main([*LOUD_TINY, "--method", "none,inherit", "--workers", "2", "--out",
                           str(tmp_path)]) == 0
    for method in ("none", "inherit"):
        assert dump(tmp_path / RUN_NAME.format(method)) == tiny_runs[1][method]
    lines = capsys.readouterr().out.splitlines()
    second_started = next(i for i, line in enumerate(lines) if line.startswith("run ")
                          and "inherit" in line)
    first_done = lines.index(next(line for line in lines
                                  if line.startswith("sine-flat-none-run00 done in")))
    assert second_started < first_done, "the runs did not interleave"
    # per-run lines, named
    assert any(line.startswith("sine-flat-inherit-run00 gen 2/2  evals") for line in lines)
    grid_lines = [line for line in lines if line.startswith("grid ")]
    assert re.fullmatch(r"grid 1/2 runs done  gen [0-9.]+/2 \(mean\)  robots \d+/16  [0-9.]+ "
                        r"robots/min  eta \S+", grid_lines[0]), grid_lines
    assert grid_lines[-1].startswith("grid 2/2 runs done  gen 2.0/2 (mean)  robots 16/16")


def test_evolve_grid_equals_evolve_run_by_run(tmp_path):
    """evolve_grid on a thread pool against evolve without one, on three very small runs (their
    initial populations of 3 on 2 workers' 4 slots: the runs interleave)."""
    configs = [Config(population=3, offspring=2, generations=2, budget=1, reevaluated=1,
                      duration=0.2, method=m,
                      run=r) for m, r in [("none", 0), ("inherit", 0), ("reevaluate", 1)]]

    def stores(folder):
        return [ResultsStore.create(str(tmp_path / folder / f"{i}.sqlite"),
                                    {"config": config_json(c)})
                for i, c in enumerate(configs)]
    os.makedirs(tmp_path / "one")
    os.makedirs(tmp_path / "grid")
    one, grid, lines = stores("one"), stores("grid"), []
    alone = [execution.evolve(c, s, None, log=None) for c, s in zip(configs, one)]

    # the order tasks are handed out: (run's method, generation)
    class Recording(ThreadPoolExecutor):
        handed = []

        def submit(self, function, task):
            self.handed.append((task.config.method, task.generation))
            return super().submit(function, task)
    with Recording(2) as pool:
        together = execution.evolve_grid([(c, bench.run_of(c, s)) for c, s in zip(configs, grid)],
                                         execution.Workers(pool, lambda: 2), lines.append)
    methods = [method for method, _ in Recording.handed]
    assert (len(methods) == 3 * (3 + 2 * 2)
            and methods.index("inherit") < len(methods) - methods[::-1].index("none") - 1)
    # run 1 fills the slot run 0 leaves
    assert Recording.handed[:4] == [("none", 0)] * 3 + [("inherit", 0)]
    assert [[i.id for i in p] for p in together] == [[i.id for i in p] for p in alone]
    assert [s.deterministic_dump() for s in grid] == [s.deterministic_dump() for s in one]
    assert [line.split("  ")[0] for line in lines] == ["grid 1/3 runs done", "grid 2/3 runs done",
                                                       "grid 3/3 runs done"]
    for store in one + grid:
        store.close()


def test_keep_busy_fills_every_slot_and_pulls_jobs_as_results_come():
    in_flight, most, handed = [0], [0], []
    more = iter(range(10))

    def job(n):
        time.sleep(0.02)
        return n

    def ready(free):
        jobs = [(n, job, n) for n in itertools.islice(more, free)]
        in_flight[0] += len(jobs)
        most[0] = max(most[0], in_flight[0])
        return jobs

    def on_result(key, result):
        in_flight[0] -= 1
        handed.append(result)
    with ThreadPoolExecutor(2) as pool:
        execution.keep_busy(ready, execution.Workers(pool, lambda: 2), on_result, per_worker=2)
    assert sorted(handed) == list(range(10)) and most[0] == 4
    handed.clear()
    more, most[0] = iter(range(3)), 0
    # in this process: one at a time, in order
    execution.keep_busy(ready, None, on_result, per_worker=2)
    assert handed == [0, 1, 2] and most[0] == 1


def test_batch_progress_every_tenth_and_after_a_long_silence(monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(execution.time, "perf_counter", lambda: clock[0])
    lines = []
    progress = execution.batch_progress(lines.append, "searches done")
    for n in range(1, 101):  # 100 jobs of 10 s, then one of them takes the period and more
        clock[0] += execution.BATCH_PROGRESS_PERIOD + 1 if n == 33 else 10.0
        progress(n, 100)
    assert [int(line.split()[2].split("/")[0])
            for line in lines] == [10, 20, 30, 33, 40, 50, 60, 70, 80, 90, 100]
    assert lines[0] == "  searches done 10/100  100.0 s  eta 15m00s"
    assert execution.batch_progress(None, "x") is None
    progress = execution.batch_progress(lines.append, "x")
    for n in range(1, execution.BATCH_PROGRESS):  # a batch too small to report on, however slow
        clock[0] += execution.BATCH_PROGRESS_PERIOD
        progress(n, execution.BATCH_PROGRESS - 1)
    assert len(lines) == 11


def start_grid(folder, workers: int = 2):
    """A TINY grid of methods none and inherit in a subprocess, returned once both runs have stored
    robots."""
    process = subprocess.Popen([*REPRODUCE, *TINY, "--method", "none,inherit", "--workers",
                                str(workers), "--out",
                                str(folder)], cwd=HERE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 180
    while stored_individuals(os.path.join(folder, RUN_NAME.format("inherit"))) < 2 \
            and process.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    return process


@pytest.mark.slow
@pytest.mark.parametrize("stop", [signal.SIGKILL, signal.SIGTERM])
def test_a_grid_stopped_mid_way_resumes_to_the_uninterrupted_grid(stop, tiny_runs, tmp_path):
    process = start_grid(tmp_path)
    assert process.poll() is None, "the grid ended before the signal"
    process.send_signal(stop)
    _, err = process.communicate(timeout=60)
    if stop == signal.SIGTERM:
        assert process.returncode == 128 + stop
        assert_one_line(err, "stopped by SIGTERM", "--resume")
    paths = [tmp_path / RUN_NAME.format(m) for m in ("none", "inherit")]
    lasts = []
    for path in paths:
        store = ResultsStore.open(str(path))
        lasts.append(store.last_generation())
        store.close()
    assert stored_individuals(paths[1]) >= 2 and lasts[1] != 2, "the signal did not land mid-grid"
    assert subprocess.run([*REPRODUCE, *TINY, "--method", "none,inherit", "--workers", "2",
                           "--out", str(tmp_path),
                           "--resume"], cwd=HERE, capture_output=True).returncode == 0
    for method, path in zip(("none", "inherit"), paths):
        assert dump(path) == tiny_runs[1][method]


def test_resuming_a_finished_grid_says_it_is_complete_and_projects_no_rate(
        tiny_runs, tmp_path, capsys):
    folder = tmp_path / "runs"
    shutil.copytree(tiny_runs[0], folder)
    assert reproduce.main([*LOUD_TINY, "--method", "none,inherit", "--workers", "1",
                           "--out", str(folder), "--resume"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "the grid is complete already: 2 runs, nothing left to learn" in lines
    assert [line for line in lines if line.endswith("complete already")] == [
        f"{folder / RUN_NAME.format(m)}: complete already" for m in ("none", "inherit")]
    assert not [line for line in lines if line.startswith("grid ")
                or "robots/min" in line or "eta" in line]


### database.py: helpers for nothing lost (every refusal: one line, exit 2, files byte-identical)

def snapshot(folder) -> dict[str, bytes]:
    """Every file below `folder` with its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes()
            for p in sorted(pathlib.Path(folder).rglob("*")) if p.is_file()}


def truncate(path, generation: int) -> None:
    """Make `path` what a run stopped after `generation` holds: later robots and generations not
    stored."""
    db = sqlite3.connect(path)
    for table in ("evaluations", "trajectories"):
        db.execute(f"DELETE FROM {table} WHERE individual IN (SELECT id FROM individuals WHERE "
                   f"generation > ?)", (generation,))
    for table in ("individuals", "populations", "generations", "timings"):
        db.execute(f"DELETE FROM {table} WHERE generation > ?", (generation,))
    db.commit()
    db.close()


def stopped_copy(tiny_runs, folder, method="none", generation=1) -> pathlib.Path:
    """A copy of the complete TINY run of `method`, stopped after `generation`, in `folder`."""
    os.makedirs(folder, exist_ok=True)
    path = pathlib.Path(folder) / RUN_NAME.format(method)
    shutil.copy(tiny_runs[0] / RUN_NAME.format(method), path)
    truncate(path, generation)
    return path


def resume_tiny(folder, method="none", *flags) -> int:
    return reproduce.main([*TINY, "--method", method, "--workers", "1", "--out", str(folder),
                           "--resume", *flags])


### database.py: a results file appears only complete (kills in the creation window)

KILL_AT = {  # where a subprocess creating a results file kills itself (database._create's steps)
    "rename": "os.replace = kill  # the moment the complete file would appear under its name",
    "meta": "database.transaction.__enter__ = kill  # schema built, meta rows not yet",
}


@pytest.mark.slow
def test_kills_in_the_creation_window_leave_nothing_and_resume_starts_afresh(
        tiny_runs, tmp_path, capsys):
    path = tmp_path / RUN_NAME.format("none")
    for step, patch in KILL_AT.items():
        code = (f"import os, signal, sys, database\ndef kill(*args): os.kill(os.getpid(), "
                f"signal.SIGKILL)\n{patch}\ndatabase.ResultsStore.create(sys.argv[1], {{'config': "
                f"'{{}}'}})")
        assert subprocess.run([sys.executable, "-c", code, str(path)],
                              cwd=HERE).returncode == -signal.SIGKILL
        assert not path.exists() and os.path.exists(str(path) + database.PART_SUFFIX), step
    # the leftover PATH.part is removed, the run made from scratch
    assert resume_tiny(tmp_path) == 0
    assert dump(path) == tiny_runs[1]["none"] and sorted(os.listdir(tmp_path)) == [path.name]
    # what code before atomic creation could leave: an empty file, or the schema without meta rows
    schema_only = (f"BEGIN; {database.SCHEMA} PRAGMA application_id = {database.APPLICATION_ID};"
                   f" PRAGMA user_version = {database.SCHEMA_VERSION}; COMMIT;")
    for make in (lambda: path.write_bytes(b""),
                 lambda: sqlite3.connect(path).executescript(schema_only).close()):
        path.unlink()
        make()
        before = snapshot(tmp_path)
        capsys.readouterr()
        # without --resume
        assert reproduce.main([*TINY, "--method", "none", "--out", str(tmp_path)]) == 2
        assert_one_line(capsys.readouterr().err, str(path), "never completely created", "--resume")
        assert snapshot(tmp_path) == before
        assert resume_tiny(tmp_path) == 0
        assert dump(path) == tiny_runs[1]["none"]


### database.py: a hot journal in a folder with healthy runs

HOT_JOURNAL = """
import os, signal, sqlite3, sys
db = sqlite3.connect(sys.argv[1], isolation_level=None)  # SQLite's default rollback journal
db.execute("PRAGMA cache_size = 1")  # pages spill into the file before the commit: killed mid-write
db.execute("BEGIN IMMEDIATE")
db.executemany("INSERT INTO timings VALUES (99, NULL, ?, 0)", [(float(i),) for i in range(20000)])
db.execute("DELETE FROM evaluations")
os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.mark.slow
def test_a_hot_journal_is_listed_by_readers_and_rolled_back_by_resume(tiny_runs, tmp_path, capsys):
    folder = tmp_path / "runs"
    healthy = stopped_copy(tiny_runs, folder, "inherit", generation=2)  # complete
    hot = stopped_copy(tiny_runs, folder, "none", generation=1)
    committed = dump(hot)
    assert subprocess.run([sys.executable, "-c", HOT_JOURNAL,
                           str(hot)]).returncode == -signal.SIGKILL
    assert os.path.exists(f"{hot}-journal")
    with pytest.raises(database.InterruptedCommit):
        ResultsStore.open(str(hot))
    before = snapshot(folder)
    # analysis: the run is listed, the rest analysed; nothing in the folder changes (readers only
    # read)
    assert analysis.main([str(folder), "--out", str(tmp_path / "stats")]) == 0
    printed = capsys.readouterr().out
    assert f"interrupted during a commit: {hot}: run --resume" in printed
    _, rows = read_csv(tmp_path / "stats" / "runs.csv")
    assert [r["path"] for r in rows] == [str(healthy)]
    # a study skips it and studies the others
    assert reproduce.main(["--study", "longer-budget", "--robots", "1", "--iterations", "1",
                           "--controller", "all",
                           "--from", str(folder), "--workers", "1", "--quiet"]) == 0
    assert f"skipped: {hot} was interrupted during a commit" in capsys.readouterr().out
    assert (os.path.exists(database.study_path(str(healthy)))
            and not os.path.exists(database.study_path(str(hot))))
    # --show cannot replay it
    assert reproduce.main(["--show", str(hot), "--out", str(tmp_path / "show")]) == 2
    assert_one_line(capsys.readouterr().err, str(hot), "interrupted during a commit")
    after = snapshot(folder)
    assert {name: after[name] for name in before} == before
    # its --resume rolls the commit back and finishes the run as if nothing had happened
    assert resume_tiny(folder) == 0
    assert not os.path.exists(f"{hot}-journal") and dump(hot) == tiny_runs[1]["none"] != committed


### database.py: a damaged file is one line naming it in --resume, analysis.py, --study and --show

def damage_page(path, table="individuals"):
    """Overwrite `table`'s root page with garbage."""
    db = sqlite3.connect(path)
    (root,) = db.execute("SELECT rootpage FROM sqlite_master WHERE name = ?", (table,)).fetchone()
    (size,) = db.execute("PRAGMA page_size").fetchone()
    db.close()
    with open(path, "r+b") as file:
        file.seek((root - 1) * size)
        file.write(bytes(range(256)) * (size // 256))


def set_meta(path, key, value):
    db = sqlite3.connect(path)
    if value is None:
        db.execute("DELETE FROM meta WHERE key = ?", (key,))
    else:
        db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, value))
    db.commit()
    db.close()


def sql(path, statement, *parameters):
    db = sqlite3.connect(path)
    db.execute(statement, parameters)
    db.commit()
    db.close()


def config_with(path, **fields) -> str:
    db = sqlite3.connect(path)
    (config,) = db.execute("SELECT value FROM meta WHERE key = 'config'").fetchone()
    db.close()
    return json.dumps({**json.loads(config), **fields})


BAD_GENOTYPE = json.dumps({"alternating": False, "next_gene": 1, "body": {
    "type": "core", "rotation": 0.0, "children": {
        "front": {"type": "hinge", "rotation": 0.3, "gene": 0, "params": [0.5, 0.5, 0.5]}}}})
DAMAGES = {  # name: (what it does to a stopped copy, what the message says)
    "damaged page": (damage_page, "damaged"),
    "our application_id, no tables": (
        lambda p: (p.unlink(), sqlite3.connect(p).executescript(
            f"PRAGMA application_id = {database.APPLICATION_ID}; PRAGMA user_version = "
            f"{database.SCHEMA_VERSION};"
        ).close()), "without its table(s)"),
    "no config row": (lambda p: set_meta(p, "config", None), "no configuration"),
    "config not a JSON object": (lambda p: set_meta(p, "config", "[1, 2]"), "not a JSON object"),
    "config not JSON": (lambda p: set_meta(p, "config", '{"seed": NaN}'), "not valid JSON"),
    "config field of the wrong type": (
            lambda p: set_meta(p, "config", config_with(p, population="4")), "population"),
    "config field out of range": (lambda p: set_meta(p, "config", config_with(p, seed=-1)), "seed"),
    "invalid stored genotype": (lambda p: sql(p, "UPDATE individuals SET genotype = ?",
                                              BAD_GENOTYPE), "rotation"),
    "stored params not JSON": (lambda p: sql(p, "UPDATE evaluations SET params = '[0.1,'"),
                               "params"),
}
# analysis reads neither genotypes nor parameters, and compares settings; a study no parameters
NOT_READ_BY = {
    "analysis": ("invalid stored genotype", "stored params not JSON", "config field out of range"),
    "study": ("stored params not JSON",),
}


@pytest.mark.slow
@pytest.mark.parametrize("damage", DAMAGES)
def test_damaged_files_are_one_line_naming_the_file_everywhere(damage, tiny_runs, tmp_path, capsys):
    folder = tmp_path / "runs"
    path = stopped_copy(tiny_runs, folder)
    make, words = DAMAGES[damage]
    make(path)
    out = str(tmp_path / "out")
    commands = {
        "resume": lambda: resume_tiny(folder),
        "analysis": lambda: analysis.main([str(folder), "--out", out]),
        "study": lambda: reproduce.main(["--study", "learning-delta", "--random", "1",
                                         "--from", str(folder), "--workers", "1", "--quiet"]),
        "show": lambda: reproduce.main(["--show", str(path), "--individual", "0", "--out", out]),
    }
    before = snapshot(folder)
    for name, command in commands.items():
        if damage in NOT_READ_BY.get(name, ()):
            continue
        capsys.readouterr()
        assert command() == 2, (damage, name)
        assert_one_line(capsys.readouterr().err, path.name, words)
        after = snapshot(folder)
        assert {f: after[f] for f in before} == before, (damage, name)
        assert (set(after) - set(before)
                <= {os.path.basename(database.study_path(str(path)))}), (damage, name)
    assert not os.path.exists(out)


def test_half_created_files_are_refused_by_readers(tmp_path, capsys):
    path = tmp_path / RUN_NAME.format("none")
    path.write_bytes(b"")
    for command in (lambda: reproduce.main(["--study", "learning-delta", "--from",
                                            str(tmp_path), "--quiet"]),
                    lambda: reproduce.main(["--show", str(path), "--out", str(tmp_path / "out")])):
        assert command() == 2
        assert_one_line(capsys.readouterr().err, str(path), "never completely created",
                        "rerunning its command with --resume starts it afresh")
    # left out, and nothing else
    assert analysis.main([str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    assert f"holds no run: {path}" in capsys.readouterr().out
    assert os.listdir(tmp_path) == [path.name] and path.read_bytes() == b""


### database.py: everything checked before the first write; a failed write leaves the file as it was

def test_existing_and_foreign_results_are_refused_and_kept(tmp_path):
    foreign = tmp_path / "sine-flat-none-run00.sqlite"
    foreign.write_bytes(b"not a database, but somebody's data")
    for flags in ([], ["--resume"]):
        result = subprocess.run([sys.executable, os.path.join(HERE, "reproduce.py"),
                                 *TINY, "--method", "none", "--out", str(tmp_path), *flags],
                                capture_output=True, text=True, cwd=HERE)
        assert (result.returncode == 2 and len(result.stderr.strip().splitlines())
                == 1), result.stderr
        assert foreign.read_bytes() == b"not a database, but somebody's data"


def test_a_refused_resume_writes_nothing(tiny_runs, tmp_path, capsys):
    path = stopped_copy(tiny_runs, tmp_path)
    before = snapshot(tmp_path)
    assert resume_tiny(tmp_path, "none", "--budget", "7") == 2  # other flags: refused after reading
    assert_one_line(capsys.readouterr().err, "--budget 6 (asked 7)")
    assert snapshot(tmp_path) == before
    set_meta(path, "rules", "1")
    before = snapshot(tmp_path)
    assert resume_tiny(tmp_path) == 2
    assert_one_line(capsys.readouterr().err, "rules version 1")
    assert snapshot(tmp_path) == before
    set_meta(path, "rules", str(evolution.RULES_VERSION))
    before = snapshot(tmp_path)
    reader = ResultsStore.open(str(path))
    config = evolution.stored_config(reader.config())
    reader.close()
    # opened for resuming, nothing stored yet
    store = reproduce.open_store(str(path), config, True, "test")
    store.close()
    assert snapshot(tmp_path) == before  # its meta 'resumed' waits for the first robot


@pytest.mark.slow
def test_a_write_that_fails_leaves_the_file_as_it_was(tiny_runs, tmp_path, capsys, monkeypatch):
    path = stopped_copy(tiny_runs, tmp_path)
    before = snapshot(tmp_path)
    # a full disk: no byte may be written to any file (RLIMIT_FSIZE; Python ignores SIGXFSZ)
    resource = pytest.importorskip("resource")
    command = [*REPRODUCE, *TINY, "--method", "none", "--workers", "1", "--out",
               str(tmp_path), "--resume"]
    result = subprocess.run(command, cwd=HERE, capture_output=True, text=True,
                            preexec_fn=lambda: resource.setrlimit(
                                    resource.RLIMIT_FSIZE, (100, 100)))
    assert result.returncode == 2
    assert_one_line(result.stderr, str(path), "cannot read or write")
    assert snapshot(tmp_path) == before
    # a file that turns read-only under the run (SQLite refuses to write)
    monkeypatch.setattr(database, "_uri",
                        lambda p, mode, uri=database._uri: uri(p, "ro" if mode == "rw" else mode))
    assert resume_tiny(tmp_path) == 2
    assert_one_line(capsys.readouterr().err, str(path), "readonly")
    assert snapshot(tmp_path) == before
    monkeypatch.undo()
    # a read-only file or folder is refused before anything is opened for writing
    monkeypatch.setattr(os, "access",
                        lambda p, mode, access=os.access: mode != os.W_OK and access(p, mode))
    assert resume_tiny(tmp_path) == 2
    assert_one_line(capsys.readouterr().err, str(path), "read-only")
    monkeypatch.undo()
    if os.geteuid() != 0:  # root writes to read-only files anyway
        os.chmod(path, 0o444)
        assert resume_tiny(tmp_path) == 2
        assert_one_line(capsys.readouterr().err, "read-only")
        os.chmod(path, 0o644)
    assert snapshot(tmp_path) == before
    assert resume_tiny(tmp_path) == 0 and dump(path) == tiny_runs[1]["none"]


@pytest.mark.slow
def test_the_summary_says_best_so_far_in_metres_the_evaluations_and_one_run_is_no_comparison(
        tiny_runs):
    folder, _ = tiny_runs
    configs = []
    for method in ("none", "inherit"):
        with ResultsStore.open(str(folder / RUN_NAME.format(method))) as store:
            configs.append(evolution.stored_config(store.config()))
    table = reproduce.summary([(c, str(folder / RUN_NAME.format(c.method)))
                               for c in configs]).splitlines()
    assert "best so far" in table[0] and "pop. mean" in table[0]
    rows = table[1:3]
    made = [int(line.split()[5]) for line in rows]  # "E of P": evaluations made of those planned
    assert [line.split()[6:8] for line in rows] == [["of", str(c.evaluations)] for c in configs]
    assert all(line.count(" m ") == 2 for line in rows)  # both fitness columns in metres
    short = ("fewer evaluations than planned: a body without hinges scores 0 and spends none "
             "(SPEC §3)")
    assert (short in table) == any(e < c.evaluations for e, c in zip(made, configs))
    assert table[-1].startswith("one run per method: this table compares nothing")
    single = reproduce.summary([(configs[0], str(folder / RUN_NAME.format("none")))])
    assert "compares nothing" not in single  # a single run is no table of methods


def test_a_complete_run_resumes_from_a_read_only_place_with_exit_0(
        tiny_runs, tmp_path, capsys, monkeypatch):
    # e.g. a job array resubmitted after its finished runs were archived
    path = tmp_path / RUN_NAME.format("none")
    shutil.copy(tiny_runs[0] / RUN_NAME.format("none"), path)
    before = snapshot(tmp_path)
    monkeypatch.setattr(os, "access",
                        lambda p, mode, access=os.access: mode != os.W_OK and access(p, mode))
    monkeypatch.setattr(database, "_lock",
                        lambda p: (_ for _ in ()).throw(PermissionError(13, "read-only", p)))
    assert resume_tiny(tmp_path) == 0
    out = capsys.readouterr().out
    assert (f"{path}: complete already" in out
            and "the grid is complete already: 1 run, nothing left to learn" in out)
    assert "runs done" not in out  # no grid progress line for a grid with nothing to do
    assert snapshot(tmp_path) == before


def test_resume_of_an_empty_file_says_it_starts_it_afresh(tmp_path, capsys):
    path = tmp_path / RUN_NAME.format("none")
    path.write_bytes(b"")
    flags = [*TINY, "--method", "none", "--generations", "0", "--workers", "1"]
    assert reproduce.main([*flags, "--out", str(tmp_path), "--resume"]) == 0
    assert (f"{path} was never completely created: --resume starts it afresh"
            in capsys.readouterr().out)
    assert reproduce.main([*flags, "--out", str(tmp_path / "fresh")]) == 0
    assert dump(path) == dump(tmp_path / "fresh" / RUN_NAME.format("none"))


@pytest.mark.slow
def test_analysis_of_an_empty_results_file_says_it_holds_no_run(tiny_runs, tmp_path, capsys):
    folder = tmp_path / "runs"
    os.makedirs(folder)
    (folder / "RUN.sqlite").write_bytes(b"")
    before = snapshot(folder)
    # the only input
    assert analysis.main([str(folder / "RUN.sqlite"), "--out", str(tmp_path / "stats")]) == 2
    captured = capsys.readouterr()
    assert f"holds no run: {folder / 'RUN.sqlite'} is empty" in captured.out
    assert_one_line(captured.err, "nothing to analyse")
    assert not os.path.exists(tmp_path / "stats") and snapshot(folder) == before
    shutil.copy(tiny_runs[0] / RUN_NAME.format("none"), folder)  # beside a run: the run is analysed
    before = snapshot(folder)
    assert analysis.main([str(folder), "--out", str(tmp_path / "stats")]) == 0
    assert "holds no run" in capsys.readouterr().out
    assert snapshot(folder) == before and os.path.exists(tmp_path / "stats" / "runs.csv")


### database.py: one writer per run

HOLD = ("import sys, time, database\nstore = database.ResultsStore.open(sys.argv[1], "
        "writable=True)\nprint('holding', flush=True)\ntime.sleep(120)")


@pytest.mark.slow
def test_a_second_writer_is_refused_while_the_first_holds_the_run(tiny_runs, tmp_path, capsys):
    path = stopped_copy(tiny_runs, tmp_path)
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(path)], cwd=HERE,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "holding\n"
        before = snapshot(tmp_path)
        assert resume_tiny(tmp_path) == 2  # another process
        assert_one_line(capsys.readouterr().err, f"{path} is being written by another process")
        second = subprocess.run([*REPRODUCE, *TINY, "--method", "none", "--workers", "1",
                                 "--out", str(tmp_path),
                                 "--resume"], cwd=HERE, capture_output=True, text=True)
        assert second.returncode == 2
        assert_one_line(second.stderr, "is being written by another process")
        assert snapshot(tmp_path) == before
    finally:
        # SIGKILL: the kernel releases its lock; the lock file it leaves blocks nobody
        holder.kill()
        holder.wait()
    assert os.path.exists(str(path) + database.LOCK_SUFFIX)
    assert resume_tiny(tmp_path) == 0 and dump(path) == tiny_runs[1]["none"]
    assert not os.path.exists(str(path) + database.LOCK_SUFFIX)  # released and removed at the end


### database.py: folder names with #, ? and %; study files named after their run file

@pytest.mark.slow
def test_a_folder_named_with_uri_characters_works_end_to_end(tmp_path, capsys):
    folder = tmp_path / "runs #1?a=b%20c&d"
    assert reproduce.main([*TINY, "--method", "none", "--workers", "1", "--out", str(folder)]) == 0
    path = str(folder / RUN_NAME.format("none"))
    complete = dump(path)
    truncate(path, 1)
    assert resume_tiny(folder) == 0 and dump(path) == complete
    assert database.results_files([str(folder)]) == [path]
    assert reproduce.main(["--study", "longer-budget", "--robots", "1", "--iterations", "1",
                           "--from", str(folder), "--workers", "1", "--quiet"]) == 0
    assert database.study_path(path) == str(folder / "sine-flat-none-run00.study.sqlite")
    assert os.path.exists(database.study_path(path))
    assert analysis.main([str(folder), "--out", str(folder / "stats")]) == 0
    _, rows = read_csv(folder / "stats" / "runs.csv")
    assert [r["path"] for r in rows] == [path]
    assert "no longer-budget study" not in capsys.readouterr().out  # analysis found the study file
    study = database.StudyStore.open(database.study_path(path))
    assert study.longer_done() == {(0, studies.BO), (0, studies.RANDOM)}
    study.close()
    subject = render.stored_subject(path, None, None)  # what --show loads (filming needs OpenGL)
    assert render.evaluate(subject).fitness == subject.stored_fitness


def test_study_files_are_named_after_the_run_file_with_its_extension():
    for run, study in [("a#b?c%d/x.sqlite", "a#b?c%d/x.study.sqlite"),
                       ("v1.2/x.sqlite", "v1.2/x.study.sqlite"), ("x.db", "x.db.study.sqlite"),
                       ("x.sqlite.bak", "x.sqlite.bak.study.sqlite")]:
        assert database.study_path(run) == study
    assert database._uri("/a#b?c%d/x.sqlite", "ro") == "file:///a%23b%3Fc%25d/x.sqlite?mode=ro"


### database.py: --resume under other package versions

@pytest.mark.slow
def test_resume_under_other_package_versions_needs_allowing_and_is_recorded(
        tiny_runs, tmp_path, capsys):
    path = stopped_copy(tiny_runs, tmp_path)
    made = {**reproduce.versions(), "numpy": "0.0.1"}
    set_meta(path, "versions", json.dumps(made))
    before = snapshot(tmp_path)
    assert resume_tiny(tmp_path) == 2
    assert_one_line(capsys.readouterr().err, str(path), "numpy 0.0.1 (now",
                    "--allow-version-change")
    assert snapshot(tmp_path) == before
    assert resume_tiny(tmp_path, "none", "--allow-version-change") == 0
    store = ResultsStore.open(str(path))
    changes = json.loads(store.meta()["version_changes"])
    assert store.made_with() == reproduce.versions()  # the next resume needs no flag
    store.close()
    assert [(c["from"], c["to"]) for c in changes] == [(made, reproduce.versions())]
    without_versions = {**dump(path), "meta": [r for r in dump(path)["meta"] if r[0] != "versions"]}
    assert without_versions == {**tiny_runs[1]["none"],
                                "meta": [r for r in tiny_runs[1]["none"]["meta"]
                                         if r[0] != "versions"]}


### database.py: study and one-generation files continue under other versions only when allowed

@pytest.mark.slow
def test_study_files_record_versions_and_continue_under_others_only_when_allowed(
        experiment, tmp_path, capsys):
    runs, _ = experiment
    copy = copy_runs(runs, tmp_path / "runs",
                     keep=lambda name: name == os.path.basename(run_files(runs)[0]))
    (path,) = run_files(copy)
    shutil.copy(database.study_path(run_files(runs)[0]), database.study_path(path))
    with database.StudyStore.open(database.study_path(path)) as store:
        assert store.made_with() == reproduce.versions()  # recorded when the study file was made
    for made, named in [({**reproduce.versions(), "numpy": "0.0.1"}, "numpy 0.0.1 (now"),
                        (None, "versions it did not record")]:
        set_meta(database.study_path(path), "versions", None if made is None else json.dumps(made))
        before = snapshot(tmp_path)
        assert reproduce.main([*LEARNING_DELTA, "--from", path]) == 2  # refused before any work
        assert_one_line(capsys.readouterr().err, database.study_path(path), named,
                        "--allow-version-change")
        assert snapshot(tmp_path) == before
    assert reproduce.main([*LEARNING_DELTA, "--from", path, "--allow-version-change"]) == 0
    with database.StudyStore.open(database.study_path(path)) as store:
        (change,) = json.loads(store.meta()["version_changes"])
        assert (change["from"], change["to"]) == ({}, reproduce.versions())
        assert store.made_with() == reproduce.versions()  # the next study needs no flag
    assert reproduce.main([*LONGER_BUDGET, "--from", path]) == 0


@pytest.mark.slow
def test_one_generation_file_continues_under_other_versions_only_when_allowed(one_generation_study,
                                                                               tmp_path, capsys):
    folder, _ = one_generation_study
    path = one_generation_file(tmp_path)
    shutil.copy(one_generation_file(folder / "grown"), path)
    made = {**reproduce.versions(), "scipy_blas": "SkylakeX"}
    set_meta(str(path), "versions", json.dumps(made))
    before = snapshot(tmp_path)
    again = [*ONE_GENERATION, "--offspring", "5", "--out", str(tmp_path)]
    assert reproduce.main(again) == 2
    assert_one_line(capsys.readouterr().err, str(path), "scipy_blas SkylakeX (now",
                    "--allow-version-change")
    assert snapshot(tmp_path) == before
    assert reproduce.main([*again, "--resume", "--allow-version-change"]) == 0
    with database.OneGenerationStore.open(str(path)) as store:
        (change,) = json.loads(store.meta()["version_changes"])
        assert ((change["from"], change["to"]) == (made, reproduce.versions())
                and store.made_with() == change["to"])
    # rows unchanged
    assert one_generation_dump(path) == one_generation_dump(one_generation_file(folder / "grown"))


### database.py: the studies' files keep each sample's reason

def test_study_files_keep_each_samples_reason(tmp_path):
    reasons = list(vocabulary.REASONS)
    meta = evolution.new_meta(Config(), "test")
    with database.OneGenerationStore.create(str(tmp_path / "x.onegen.sqlite"), meta) as store:
        row = {"body": 0, "learner": "parent", "parent": None, "genotype": "{}",
               "fitness": 1.0, "hinges": 1,
               "parent_distance": None, "parent_distance_authors": None}
        store.add_robot(row, [{"idx": k, "kind": "own", "params": [0.5] * 3,
                               "fitness": float(k == 0),
                               "reason": reason} for k, reason in enumerate(reasons)])
        assert [s["reason"] for s in store.samples(0, "parent")] == reasons
    run = tmp_path / "run.sqlite"
    database.ResultsStore.create(str(run), meta).close()
    with database.StudyStore.open_for(str(run), Config().__dict__, reproduce.versions()) as study:
        study.add_random(7, [(float(k == 0), reason) for k, reason in enumerate(reasons)])
        study.add_longer(0, "bo", [(np.full(3, 0.5), float(k == 0),
                                    reason) for k, reason in enumerate(reasons)])
        dumped = study.dump()
    assert ([r[-1] for r in dumped["random_samples"]] == [r[-1] for r in dumped["longer_samples"]]
            == reasons)


@pytest.mark.slow
def test_one_generation_study_stores_the_reasons_its_episodes_gave(one_generation_study):
    folder, _ = one_generation_study
    with database.OneGenerationStore.open(str(one_generation_file(folder / "grown"))) as store:
        config = Config(**store.config())
        for j in range(5):
            baseline = store.robot(j, "random")
            evaluate = body_evaluator(from_json(baseline["genotype"]), config)
            for s in store.samples(j, "random")[:2]:  # replayed: the same fitness and reason
                episode = evaluate(np.array(s["params"]))
                assert (s["fitness"], s["reason"]) == (episode.fitness, episode.reason)
            parent = store.samples(baseline["parent"], "parent")
            inherited = [s for s in store.samples(j, "inherit") if s["kind"] == INHERITED]
            # the parent's
            assert sorted(s["reason"] for s in inherited) == sorted(s["reason"] for s in parent)
            assert all(s["reason"] in vocabulary.REASONS
                       for learner in ("none", "reevaluate", "inherit", "random")
                       for s in store.samples(j, learner))


### studies.py: a tiny real experiment, its studies and its analysis (once per module)

ANALYSIS_TINY = ["--population", "4", "--offspring", "2", "--generations", "2", "--budget", "4",
        "--reevaluated", "2",
        "--duration", "0.4", "--runs", "2", "--method", "all", "--workers", "1", "--quiet"]
RANDOM, ROBOTS, ITERATIONS = 3, 2, 5
LEARNING_DELTA = ["--study", "learning-delta", "--random", str(RANDOM), "--quiet"]
LONGER_BUDGET = ["--study", "longer-budget", "--robots", str(ROBOTS), "--iterations",
                 str(ITERATIONS), "--quiet"]


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    root = tmp_path_factory.mktemp("analysis")
    runs = root / "runs"
    assert reproduce.main([*ANALYSIS_TINY, "--out", str(runs)]) == 0
    assert reproduce.main([*LEARNING_DELTA, "--from", str(runs), "--workers", "1"]) == 0
    assert reproduce.main([*LONGER_BUDGET, "--from", str(runs), "--workers", "1"]) == 0
    out = root / "tables"
    assert analysis.main([str(runs), "--out", str(out)]) == 0
    return runs, out


def run_files(runs):
    return sorted(str(runs / f) for f in os.listdir(runs) if f.endswith(".sqlite")
                  and not f.endswith(database.STUDY_SUFFIX))


def cell(row):
    return row["controller"], row["terrain"], row["method"]


def copy_runs(runs, target, keep=lambda name: True):
    os.makedirs(target)
    for path in run_files(runs):
        if keep(os.path.basename(path)):
            shutil.copy(path, target / os.path.basename(path))
    return target


### studies.py: learning delta and longer budget against the stored samples (SPEC §11)

@pytest.mark.slow
def test_learning_delta_matches_the_stored_samples(experiment):
    runs, out = experiment
    _, per_run = read_csv(out / "learning_delta_runs.csv")
    assert len(per_run) == 6 * 3  # every run, generations 0..2
    path = run_files(runs)[0]
    store = ResultsStore.open(path)
    config = store.config()
    study = sqlite3.connect(database.study_path(path))
    for g in range(3):
        deltas = []
        for i in store.population(g):
            samples = [f for (f,) in study.execute("SELECT fitness FROM random_samples WHERE "
                                                   "individual = ?", (i,))]
            assert len(samples) in (0, RANDOM)  # nothing for a body without hinges
            deltas.append(store.individual(i)["fitness"] - max(samples, default=0.0))
        row, = [r for r in per_run if (r["method"], r["run"], r["generation"]) ==
                (config["method"], str(config["run"]), str(g))]
        assert float(row["delta"]) == pytest.approx(np.mean(deltas)) and int(row["robots"]) == 4
    # the stored random controllers are the documented stream's draws, evaluated on the run's own
    # body
    generations = []
    # the first sample of the first robot, the last of the last
    for order in ("1, 2", "1 DESC, 2 DESC"):
        query = f"SELECT individual, idx, fitness FROM random_samples ORDER BY {order}"
        i, idx, fitness = study.execute(query).fetchone()
        row = store.individual(i)
        genotype, cfg = from_json(row["genotype"]), Config(**config)
        X = stream(cfg, row["generation"], i,
                   evolution.RANDOM_CONTROLLERS).random((RANDOM, 3 * row["hinges"]))
        assert body_evaluator(genotype, cfg)(X[idx]).fitness == fitness
        generations.append(row["generation"])
    # the stream keys on the birth generation
    assert generations[0] == 0 < generations[1] and idx == RANDOM - 1
    store.close()
    study.close()
    _, aggregated = read_csv(out / "learning_delta.csv")
    for row in aggregated:
        values = [float(r["delta"]) for r in per_run if cell(r) == cell(row)
                  and r["generation"] == row["generation"]]
        assert int(row["runs"]) == len(values) == 2
        assert float(row["mean"]) == pytest.approx(np.mean(values))
        assert float(row["std"]) == pytest.approx(np.std(values, ddof=1))


@pytest.mark.slow
def test_longer_budget_matches_the_stored_samples(experiment):
    runs, out = experiment
    curves = {}
    for path in run_files(runs):
        method = json.loads(ResultsStore.open(path).meta()["config"])["method"]
        study = sqlite3.connect(database.study_path(path))
        robots = study.execute("SELECT robot FROM longer_robots").fetchall()
        assert len(robots) == ROBOTS
        for (robot,) in robots:
            random = [f for (f,) in study.execute(
                "SELECT fitness FROM longer_samples WHERE robot = ? AND search = 'random' ORDER "
                "BY idx", (robot,))]
            bo = [f for (f,) in study.execute(
                "SELECT fitness FROM longer_samples WHERE robot = ? AND search = 'bo' ORDER BY idx",
                (robot,))]
            assert len(random) == len(bo) == ITERATIONS
            best = max(random + bo)
            if best != 0:  # divided whatever the sign of the best (SPEC §11)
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
    study = sqlite3.connect(database.study_path(path))
    robot, i = study.execute("SELECT robot, individual FROM longer_robots ORDER "
                             "BY robot").fetchone()
    stored = study.execute("SELECT params, fitness FROM longer_samples WHERE robot = ? AND search "
                           "= 'bo' ORDER BY idx", (robot,)).fetchall()
    genotype = from_json(store.individual(i)["genotype"])
    learned = learn(studies.bo_search(config, robot, genotype, ITERATIONS))
    assert ([(s.x.tolist(), s.fitness) for s in learned.individual.samples]
            == [(json.loads(p), f) for p, f in stored])
    # from scratch, by hand: no prior, no first evaluation of the genotype's own controller, the
    # study's own stream, ITERATIONS asks
    learning = stream(studies.search_config(config, ITERATIONS), evolution.STUDY_GENERATION, robot,
                      evolution.LEARNING)
    bo = gp.BayesianOptimizer(3 * len(gene_ids(genotype)), learning, config.acquisition)
    evaluate, by_hand = evolution.body_evaluator(genotype, config), []
    for _ in range(ITERATIONS):
        x = bo.ask()
        by_hand.append((x.tolist(), evaluate(x).fitness))
        bo.tell(x, by_hand[-1][1])
    assert (by_hand == [(json.loads(p), f) for p, f in stored]
            and by_hand[0][0] != params_vector(genotype).tolist())
    chosen = [individual for _, individual in study.execute("SELECT robot, individual FROM "
                                                            "longer_robots ORDER BY robot")]
    last, learned = store.last_generation(), store.learned_individuals()
    genotypes = {j: store.individual(j)["genotype"] for j in store.individual_ids()}
    first_of_each = {}
    # every individual born in the run that learned, one per distinct genotype
    for j in sorted(genotypes):
        if store.individual(j)["generation"] <= last and j in learned:
            first_of_each.setdefault(genotypes[j], j)
    rng = stream(config, evolution.STUDY_GENERATION, 0, evolution.CHOICE)
    expected = rng.choice(sorted(first_of_each.values()), size=min(ROBOTS, len(first_of_each)),
                          replace=False)
    assert chosen == expected.tolist() and len({genotypes[j] for j in chosen}) == len(chosen)
    store.close()
    study.close()


### studies.py: resuming and restarting the studies

def study_rows(path):
    db = sqlite3.connect(database.study_path(path))
    tables = ("meta", "random_robots", "random_samples", "longer_robots", "longer_samples")
    rows = {table: db.execute(f"SELECT * FROM {table} ORDER BY 1, 2").fetchall()
            for table in tables}
    db.close()
    return rows


@pytest.mark.slow
def test_studies_resume_after_interruption_with_the_same_results(experiment, tmp_path):
    runs, _ = experiment
    path = run_files(runs)[0]
    copy = tmp_path / os.path.basename(path)
    shutil.copy(path, copy)
    shutil.copy(database.study_path(path), database.study_path(str(copy)))
    complete = study_rows(path)
    # what an interrupted study leaves: whole robots committed, the rest not (one transaction per
    # robot)
    db = sqlite3.connect(database.study_path(str(copy)))
    later = [i
             for (i,) in db.execute("SELECT individual FROM random_robots ORDER BY individual")][3:]
    db.executemany("DELETE FROM random_samples WHERE individual = ?", [(i,) for i in later])
    db.executemany("DELETE FROM random_robots WHERE individual = ?", [(i,) for i in later])
    db.execute("DELETE FROM longer_samples WHERE robot = 1 OR (robot = 0 AND search = 'bo')")
    db.commit()
    db.close()
    assert study_rows(str(copy)) != complete
    # resumed with a different worker count: the results do not depend on it
    assert reproduce.main([*LEARNING_DELTA, "--from", str(copy), "--workers", "2"]) == 0
    assert reproduce.main([*LONGER_BUDGET, "--from", str(copy), "--workers", "2"]) == 0
    assert study_rows(str(copy)) == complete
    # resuming with other parameters would mix two studies in one file
    assert reproduce.main(["--study", "learning-delta", "--random", "4", "--from",
                           str(copy), "--quiet"]) == 2


@pytest.mark.slow
def test_killed_study_resumes_to_the_same_results(experiment, tmp_path):
    runs, _ = experiment
    copy = copy_runs(runs, tmp_path / "runs")
    command = [sys.executable, "reproduce.py", *LEARNING_DELTA, "--from",
               str(copy), "--workers", "1"]
    process = subprocess.Popen(command, cwd=HERE)
    first = database.study_path(run_files(copy)[0])
    deadline = time.time() + 60
    while time.time() < deadline and stored_robots(first) < 1:
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)  # the hardest interruption: no clean-up at all
    assert process.wait() == -signal.SIGKILL
    assert stored_robots(first) >= 1
    # killed early: later runs not started
    assert not os.path.exists(database.study_path(run_files(copy)[-1]))
    assert reproduce.main([*LEARNING_DELTA, "--from", str(copy), "--workers", "1"]) == 0
    for original, resumed in zip(run_files(runs), run_files(copy)):
        a, b = study_rows(original), study_rows(resumed)
        assert (a["random_samples"] == b["random_samples"]
                and a["random_robots"] == b["random_robots"])


def stored_robots(path, table="random_robots"):
    """Rows in `table` of a study file being written (0 before it exists)."""
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            return db.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0]
        finally:
            db.close()
    except sqlite3.Error:  # not created yet
        return 0


@pytest.mark.slow
def test_restart_clears_one_study_and_keeps_the_other(experiment, tmp_path, capsys):
    runs, _ = experiment
    copy = copy_runs(runs, tmp_path / "runs")
    for path in run_files(runs):
        shutil.copy(database.study_path(path), copy)
    before = {path: study_rows(path) for path in run_files(copy)}
    other = ["--study", "longer-budget", "--robots", str(ROBOTS), "--iterations",
             str(ITERATIONS - 1), "--from", str(copy), "--workers", "1", "--quiet"]
    # other parameters: refused, naming --restart, touching nothing
    assert reproduce.main(other) == 2
    err = capsys.readouterr().err
    assert (err.count("\n") == 1 and "add --restart" in err
            and "learning-delta rows in the file are kept" in err)
    assert "delete" not in err and {path: study_rows(path) for path in before} == before
    assert reproduce.main([*other, "--restart"]) == 0
    (line,) = [line for line in capsys.readouterr().out.splitlines()
               if line.startswith("--restart")]
    # the study's runs by default
    sine = [path for path in before if os.path.basename(path).startswith("sine-")]
    assert line == (f"--restart: removed the longer-budget rows of {len(sine)} study files "
                    f"({len(sine) * ROBOTS} robots, {len(sine) * ROBOTS * 2 * ITERATIONS} "
                    f"evaluations; started with --iterations {ITERATIONS} --robots {ROBOTS}); "
                    f"their learning-delta rows are kept")
    for path, old in before.items():
        new = study_rows(path)
        assert (new["random_robots"] == old["random_robots"]
                and new["random_samples"] == old["random_samples"])
        assert [r for r in new["meta"]
                if r[0] != "longer-budget"] == [r for r in old["meta"] if r[0] != "longer-budget"]
        assert len(new["longer_samples"]) == ROBOTS * 2 * (ITERATIONS - 1)
    # the restarted study is resumed by the same command without --restart
    assert reproduce.main(other) == 0
    assert reproduce.main(["--study", "one-generation", "--restart", "--out",
                           str(tmp_path / "onegen")]) == 2
    assert "--restart is for the studies of stored runs" in capsys.readouterr().err


### studies.py: which runs, how many samples, bad input

def test_study_command_line_errors(tmp_path, capsys):
    assert reproduce.main(["--study", "learning-delta", "--from", str(tmp_path)]) == 2
    assert "no results files" in capsys.readouterr().err
    assert reproduce.main(["--study", "longer-budget", "--random", "3", "--from",
                           str(tmp_path)]) == 2
    assert "does not apply" in capsys.readouterr().err
    assert reproduce.main(["--study", "physics", "--from", str(tmp_path)]) == 2
    assert reproduce.main(["--study", "nonsense", "--from", str(tmp_path)]) == 2


@pytest.mark.slow
def test_learning_delta_defaults_to_the_budget_and_different_counts_are_not_pooled(
        experiment, tmp_path, capsys):
    runs, _ = experiment
    default = copy_runs(runs, tmp_path / "default",
                        keep=lambda name: name.startswith("sine-flat-none"))
    assert not os.path.exists(database.study_path(run_files(default)[0]))
    # a study killed while creating its file
    open(database.study_path(run_files(default)[0]), "wb").close()
    assert reproduce.main(["--study", "learning-delta", "--from", str(default), "--workers",
                           "1", "--quiet"]) == 0
    for path in run_files(default):
        study = database.StudyStore.open(database.study_path(path))
        assert json.loads(study.meta()["learning-delta"]) == {"random": 4}  # ANALYSIS_TINY's budget
        counts = {len(study.random_fitness(i)) for i in study.random_done()}
        assert counts <= {0, 4} and 4 in counts  # 0: a body without hinges
        study.close()
    mixed = copy_runs(runs, tmp_path / "mixed",
                      keep=lambda name: not name.startswith("sine-flat-none"))
    for path in run_files(runs):  # the other runs' studies were made with --random 3
        if not os.path.basename(path).startswith("sine-flat-none"):
            shutil.copy(database.study_path(path),
                        mixed / os.path.basename(database.study_path(path)))
    for path in run_files(default):
        shutil.copy(path, mixed)
        shutil.copy(database.study_path(path), mixed)
    assert analysis.main([str(mixed), "--out", str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err
    assert "random controllers" in error and len(error.strip().splitlines()) == 1


def test_longer_budget_takes_sine_runs_unless_told(tmp_path, capsys):
    runs = tmp_path / "runs"
    tiny = ["--population", "2", "--offspring", "1", "--generations", "0", "--budget", "2",
            "--duration", "0.2",
            "--method", "none", "--workers", "1", "--quiet", "--out", str(runs)]
    assert reproduce.main([*tiny, "--controller", "sine,cpg"]) == 0
    flags = ["--study", "longer-budget", "--robots", "1", "--iterations", "1", "--from",
             str(runs), "--workers", "1"]
    assert reproduce.main(flags) == 0
    assert "1 of 2 runs are not sine runs: skipped" in capsys.readouterr().out
    assert (sorted(os.path.basename(p) for p in runs.glob("*.study.sqlite"))
            == ["sine-flat-none-run00.study.sqlite"])
    assert reproduce.main([*flags, "--controller", "cpg", "--quiet"]) == 0
    assert len(list(runs.glob("*.study.sqlite"))) == 2


@pytest.mark.slow
def test_longer_budget_below_the_reevaluations_studies_reevaluate_runs_too(
        experiment, tmp_path, capsys):
    """A search from scratch reevaluates nothing: --iterations below a reevaluate run's
    --reevaluated is fine."""
    runs, _ = experiment
    copy = copy_runs(runs, tmp_path / "runs",
                     keep=lambda name: name.startswith("sine-flat-reevaluate-run00"))
    assert reproduce.main(["--study", "longer-budget", "--robots", "1", "--iterations", "1",
                           "--from", str(copy),
                           "--workers", "1", "--quiet"]) == 0  # ANALYSIS_TINY's --reevaluated is 2
    assert len(study_rows(run_files(copy)[0])["longer_samples"]) == 2


### studies.py: the one-generation study (the EA's first offspring, each learned four ways)

# offspring 1 has another parent under exact (tried seeds 1-12 under rules version 3;
ONE_GENERATION_SEED = "4"
# none of them breeds a hinge-less offspring among 5:
# test_one_generation_hingeless_offspring_is_kept_counted_and_ scores_zero makes one)
ONE_GENERATION = ["--study", "one-generation", "--duration", "0.4", "--budget", "6", "--pool", "4",
                  "--seed", ONE_GENERATION_SEED, "--workers", "1", "--quiet"]


def one_generation_dump(path):
    store = database.OneGenerationStore.open(str(path))
    try:
        return store.dump()
    finally:
        store.close()


def one_generation_file(folder, acquisition="authors"):
    name = f"sine-flat-{acquisition}-0.4s-budget6-pool4-seed{ONE_GENERATION_SEED}.onegen.sqlite"
    return folder / name


def rows_of_offspring(dump, below):
    """The robots and samples rows of the offspring j < below (the pool's too)."""
    return {table: [row for row in rows if row[1] == "parent"
                    or row[0] < below] for table, rows in dump.items()
            if table in ("robots", "samples")}


@pytest.fixture(scope="module")
def one_generation_study(tmp_path_factory):
    """Tiny studies: `grown` made with 3 offspring and extended to 5 (authors, then exact beside it,
    which copies the baselines it shares), `direct` made with 5 at once (authors)."""
    folder = tmp_path_factory.mktemp("one-generation")
    grown, direct = folder / "grown", folder / "direct"
    assert reproduce.main([*ONE_GENERATION, "--offspring", "3", "--out", str(grown)]) == 0
    first = one_generation_dump(one_generation_file(grown))
    # extends
    assert reproduce.main([*ONE_GENERATION, "--offspring", "5", "--out", str(grown)]) == 0
    assert reproduce.main([*ONE_GENERATION, "--offspring", "5", "--out", str(direct)]) == 0
    assert reproduce.main([*ONE_GENERATION, "--offspring", "5", "--acquisition", "exact",
                           "--out", str(grown)]) == 0
    return folder, first


@pytest.mark.slow
def test_one_generation_study_is_the_eas_first_offspring_generation(one_generation_study, tmp_path):
    folder, first = one_generation_study
    path = one_generation_file(folder / "grown")
    grown = one_generation_dump(path)
    # extended = made at once
    assert grown == one_generation_dump(one_generation_file(folder / "direct"))
    # extending left the first offspring alone
    assert rows_of_offspring(grown, 3) == rows_of_offspring(first, 3)
    # the pool is generation 0 and the none arm generation 1 of a run with population 4, made by
    # execution.evolve
    assert reproduce.main(["--preset", "paper", "--population", "4", "--offspring", "3",
                           "--generations", "1", "--budget", "6", "--duration", "0.4", "--seed",
                           ONE_GENERATION_SEED, "--method", "none",
                           "--workers", "1", "--quiet", "--out", str(tmp_path)]) == 0
    run = ResultsStore.open(str(tmp_path / "sine-flat-none-run00.sqlite"))
    store = database.OneGenerationStore.open(str(path))
    try:
        assert store.design == database.TOURNAMENT and store.config()["population"] == 4
        for body in range(4):
            parent, stored = store.robot(body, "parent"), run.individual(body)
            assert ((parent["genotype"], parent["fitness"])
                    == (stored["genotype"], stored["fitness"]))
            assert ([s["params"] for s in store.samples(body, "parent")]
                    == [e["params"] for e in run.evaluations(body)])
        for j in range(3):
            child, born = store.robot(j, "none"), run.individual(4 + j)
            assert (child["parent"], child["genotype"], child["fitness"]) == (born["parent"],
                                                                            born["genotype"],
                                                                            born["fitness"])
            assert ([s["params"] for s in store.samples(j, "none")]
                    == [e["params"] for e in run.evaluations(4 + j)])
        hingeless = 0
        for j in range(5):
            learners = {learner: store.robot(j, learner)
                        for learner in ("none", "inherit", "reevaluate", "random")}
            # one offspring, four searches
            assert len({(r["genotype"], r["parent"]) for r in learners.values()}) == 1
            parent = store.robot(learners["none"]["parent"], "parent")
            child = from_json(learners["none"]["genotype"])
            assert learners["none"]["parent_distance_authors"] == top_down_distance(
                    from_json(parent["genotype"]), child)
            kinds = {learner: [s["kind"] for s in store.samples(j, learner)]
                     for learner in learners}
            if not gene_ids(child):  # kept: every arm scores 0 without evaluations
                hingeless += 1
                assert all(r["fitness"] == 0 and not kinds[k] for k, r in learners.items())
                continue
            assert (kinds["inherit"][:6] == ["inherited"] * 6
                    and kinds["reevaluate"][:5] == ["reevaluated"] * 5)
            assert set(kinds["random"]) == {"random"} and set(kinds["none"]) == {"own"}
            # one learning stream, (generation 1, j), for all three
            for method in ("none", "inherit", "reevaluate"):
                samples = store.samples(j, method)
                replay_search(Config(**store.config()), 1, j,
                              [s for s in samples if s["kind"] == "inherited"],
                              [s for s in samples if s["kind"] != "inherited"])
            assert learners["random"]["fitness"] == max(s["fitness"]
                                                        for s in store.samples(j, "random"))
        assert hingeless == sum(store.robot(j, "none")["hinges"] == 0 for j in range(5))
    finally:
        store.close()
        run.close()


@pytest.mark.slow
def test_one_generation_exact_learner_shares_draws_and_baselines(
        one_generation_study, tmp_path, capsys):
    folder, _ = one_generation_study
    stores = {a: database.OneGenerationStore.open(str(one_generation_file(folder / "grown", a)))
              for a in ("authors", "exact")}
    try:
        pools = {a: [s.robot(k, "parent") for k in range(4)] for a, s in stores.items()}
        assert [r["genotype"] for r in pools["authors"]] == [r["genotype"] for r in pools["exact"]]
        config = studies.one_generation_config("sine", "flat", "exact", 0.4,
                                               int(ONE_GENERATION_SEED), 4, 6)
        same = 0
        for j in range(5):
            children = {a: s.robot(j, "none") for a, s in stores.items()}
            # every exact baseline is of the exact offspring (copied or made) and is what its own
            # search makes
            baseline = stores["exact"].robot(j, "random")
            assert (baseline["parent"], baseline["genotype"]) == (children["exact"]["parent"],
                                                                  children["exact"]["genotype"])
            genotype = from_json(children["exact"]["genotype"])
            made = studies.random_search(studies.RandomSearch(config, 1, j, genotype, 6))
            assert [(s["params"], s["fitness"]) for s in stores["exact"].samples(j, "random")] == [
                (s.x.tolist(), s.fitness) for s in made]
            if children["authors"]["parent"] != children["exact"]["parent"]:
                # another body's baseline is not copied
                assert baseline != stores["authors"].robot(j, "random")
                continue
            same += 1
            # the same mutation draws
            assert children["authors"]["genotype"] == children["exact"]["genotype"]
            # the exact study, made beside the authors', copied this baseline
            assert stores["authors"].robot(j, "random") == baseline
        # some parents differ: the pool's fitness ranks differently under the two learners (so both
        # branches above are checked; under another MuJoCo than the authors' this tiny study's
        # numbers differ, and all may coincide)
        assert 0 < same < 5 or (same == 5 and mujoco.__version__ != numeric_platform.AUTHORS_MUJOCO)
    finally:
        for store in stores.values():
            store.close()
    capsys.readouterr()
    assert analysis.main([str(folder / "grown"), "--out", str(tmp_path)]) == 0
    assert f"{same} of 5 offspring coincide" in capsys.readouterr().out
    _, rows = read_csv(tmp_path / "one_generation.csv")
    assert sum(int(r["coincides"]) for r in rows) == 2 * same and len(rows) == 10


@pytest.mark.slow
def test_one_generation_study_killed_resumes_to_the_same_rows(one_generation_study, tmp_path):
    folder, _ = one_generation_study
    command = [sys.executable, "reproduce.py", *ONE_GENERATION, "--offspring", "5",
               "--out", str(tmp_path)]
    process = subprocess.Popen(command, cwd=HERE)
    path = one_generation_file(tmp_path)
    deadline = time.time() + 120
    while time.time() < deadline and process.poll() is None and stored_robots(path, "robots") < 7:
        time.sleep(0.01)
    # mid-way through the offspring's searches: no clean-up at all
    process.send_signal(signal.SIGKILL)
    assert process.wait() == -signal.SIGKILL
    assert 7 <= stored_robots(path, "robots") < 4 + 4 * 5, "the kill did not land mid-study"
    assert subprocess.run(command, cwd=HERE).returncode == 0
    assert one_generation_dump(path) == one_generation_dump(one_generation_file(folder / "direct"))


def test_one_generation_flags_are_checked(tmp_path, capsys):
    assert reproduce.main(["--study", "one-generation", "--from", str(tmp_path)]) == 2
    assert reproduce.main(["--study", "one-generation", "--controller", "all"]) == 2
    assert reproduce.main(["--study", "learning-delta", "--from", str(tmp_path),
                           "--pool", "3"]) == 2
    assert reproduce.main(["--study", "one-generation", "--pool", "0"]) == 2
    assert reproduce.main(["--study", "one-generation", "--offspring", "0"]) == 2
    # fewer than the 5 reevaluations
    assert reproduce.main(["--study", "one-generation", "--budget", "4"]) == 2
    # the pilot's flag is gone
    assert reproduce.main(["--study", "one-generation", "--bodies", "20"]) == 2
    assert analysis.main([str(tmp_path), "--out", str(tmp_path / "stats"), "--power", "1"]) == 2
    assert analysis.main([str(tmp_path), "--out", str(tmp_path / "stats"), "--power", "100"]) == 2
    errors = capsys.readouterr().err.strip().splitlines()
    assert len(errors) == 9 and all(e.startswith(("reproduce.py --study: error: ",
                                                  "analysis.py: error: "))
                                    for e in errors)
    words = ["--from does not apply", "takes one --controller",
             "--pool is for --study one-generation",
             "--pool must be in 1..100000, not 0", "--offspring must be in 1..100000, not 0",
             "smaller than the 5 parent samples", "unrecognized arguments: --bodies 20",
             "--power must be in 2..2000, not 1", "no *.onegen.sqlite in"]
    assert all(word in error for word, error in zip(words, errors, strict=True)), errors
    assert not os.listdir(tmp_path)


@pytest.mark.slow
def test_one_generation_study_of_another_pool_is_another_file(
        one_generation_study, tmp_path, capsys):
    folder, _ = one_generation_study
    source = one_generation_file(folder / "direct")
    renamed = tmp_path / source.name.replace("pool4", "pool3")
    shutil.copy(source, renamed)  # a study file under another pool's name: refused, not mixed
    before = one_generation_dump(renamed)
    capsys.readouterr()
    assert reproduce.main([*ONE_GENERATION, "--pool", "3", "--offspring", "1", "--out",
                           str(tmp_path)]) == 2
    assert "other settings" in capsys.readouterr().err and one_generation_dump(renamed) == before


@pytest.mark.slow
def test_one_generation_study_asked_for_fewer_offspring_counts_those_and_keeps_the_rest(
        one_generation_study, tmp_path, capsys):
    folder, _ = one_generation_study
    path = tmp_path / one_generation_file(folder / "direct").name
    shutil.copy(one_generation_file(folder / "direct"), path)  # 4 pool bodies and offspring 0..4
    before = one_generation_dump(path)
    capsys.readouterr()
    flags = [flag for flag in ONE_GENERATION if flag != "--quiet"]
    assert reproduce.main([*flags, "--offspring", "3", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert ("16 of the 16 searches stored (pool, then 4 per offspring): learning the others "
            "(8 of offspring 3.. kept)" in printed)
    assert "16 of 16 searches stored before (8 of offspring 3.. kept)" in printed
    assert one_generation_dump(path) == before


@pytest.mark.slow
def test_the_same_one_generation_study_twice_or_a_runs_flag_is_refused(
        one_generation_study, tmp_path, capsys):
    folder, _ = one_generation_study
    source = one_generation_file(folder / "direct")
    # the same study under another name: it would count twice
    shutil.copy(source, tmp_path / "copy.onegen.sqlite")
    capsys.readouterr()
    assert analysis.main([str(source), str(tmp_path), "--out", str(tmp_path / "stats")]) == 2
    assert ("hold the same one-generation study" in capsys.readouterr().err
            and not (tmp_path / "stats").exists())
    for flag in (["--generation", "1"], ["--locomotion"]):  # not silently ignored
        assert analysis.main([str(source), *flag, "--out", str(tmp_path / "stats")]) == 2
        assert (f"{flag[0]} is for runs" in capsys.readouterr().err
                and not (tmp_path / "stats").exists())
    # the two learners' studies of one folder differ only in the learner: both are analysed
    assert analysis.main([str(folder / "grown"), "--out", str(tmp_path / "stats")]) == 0


@pytest.mark.slow
def test_one_generation_hingeless_offspring_is_kept_counted_and_scores_zero(
        tmp_path, monkeypatch, capsys):
    """No seed of the tiny study breeds a hinge-less offspring (one or two edits rarely strip 15-19
    modules of every hinge), so offspring 1's mutation is made to give a bare core: kept, learned
    four ways with no evaluation, fitness 0 in every arm, counted by the study's line and by
    analysis.py."""
    mutate_as_drawn, drawn = studies.mutate, []

    def second_is_bare(parent, rng, controller):
        child, kind = mutate_as_drawn(parent, rng, controller)
        drawn.append(child)
        return ((Genotype(Node("core"), child.alternating, child.next_gene), kind)
                if len(drawn) == 2 else (child, kind))
    monkeypatch.setattr(studies, "mutate", second_is_bare)
    loud = [flag for flag in ONE_GENERATION if flag != "--quiet"]
    assert reproduce.main([*loud, "--offspring", "3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "3 offspring (1 without hinges: fitness 0 in every arm)" in out
    assert out.startswith("  0 of the 16 searches stored (pool, then 4 per offspring): learning "
                          "the others\n")
    with database.OneGenerationStore.open(str(one_generation_file(tmp_path))) as store:
        for learner in ("none", "inherit", "reevaluate", "random"):
            bare, other = store.robot(1, learner), store.robot(0, learner)
            assert (bare["hinges"], bare["fitness"], store.samples(1, learner)) == (0, 0.0, [])
            assert other["hinges"] > 0 and store.samples(0, learner)  # the others learn as before
    assert analysis.main([str(tmp_path), "--out", str(tmp_path / "stats")]) == 0
    _, rows = read_csv(tmp_path / "stats" / "one_generation.csv")
    assert [int(r["offspring_hinges"]) == 0 for r in rows] == [False, True, False]
    assert all(float(rows[1][arm]) == 0 for arm in ("none", "inherit", "reevaluate", "random"))
    _, arms = read_csv(tmp_path / "stats" / "one_generation_arms.csv")
    assert {r["arm"]: int(r["hingeless"]) for r in arms if r["arm"] not in ("pool", "parent")} == {
        "none": 1, "inherit": 1, "reevaluate": 1, "random": 1}


### analysis.py: statistics against known values

def test_mann_whitney_known_values():
    # no overlap, 5 + 5: U = 0 and the exact two-sided p = 2 / C(10, 5)
    assert mann_whitney([1, 2, 3, 4, 5], [6, 7, 8, 9, 10]) == (0.0, 2 / 252)
    # with ties: U of a counts a > b once and a = b half (1·½ + 1 + ½ + 2 = 4)
    U, p = mann_whitney([1, 2, 3, 4, 5], [3, 4, 6, 7, 8])
    assert U == 4.0
    assert p == pytest.approx(mannwhitneyu([3, 4, 6, 7, 8], [1, 2, 3, 4, 5],
                                           alternative="two-sided").pvalue)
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
    assert holm([0.6, 0.7]) == pytest.approx([1.0, 1.0])  # 1.2 and 0.7 without the cap
    assert holm([0.02]) == pytest.approx([0.02])


def test_performance_tables_of_two_separated_panels(monkeypatch):
    """Two panels of 5 runs per method whose best fitnesses do not overlap: every exact two-sided
    Mann-Whitney p is 2/252, Holm adjusts within a panel (3 comparisons: 6/252), never across
    panels."""
    best = {"none": [0.0, 0.1, 0.2, 0.3, 0.4], "inherit": [1.0, 1.1, 1.2, 1.3, 1.4],
            "reevaluate": [2.0, 2.1, 2.2, 2.3, 2.5]}
    runs = {(c, "flat", m): [{"controller": c, "terrain": "flat", "method": m, "best_fitness": f}
                             for f in best[m]]
            for c in ("sine", "cpg") for m in best}
    monkeypatch.setattr(analysis, "by_cell", lambda _: runs)
    monkeypatch.setattr(analysis, "performance_row", lambda row: row)
    rows, summary, comparisons = analysis.performance_tables([])
    assert len(rows) == 30 and len(summary) == 6 and len(comparisons) == 6
    for row in comparisons:
        assert (row["p"], row["stars"]) == (pytest.approx(2 / 252), "**")
        assert (row["p_holm"], row["stars_holm"]) == (pytest.approx(6 / 252), "*")
        assert row["A12"] == 0.0 and row["magnitude"] == "large"  # a below b in every pair
    cell = next(r for r in summary if (r["controller"], r["method"]) == ("cpg", "reevaluate"))
    values = best["reevaluate"]
    assert (cell["n"], cell["min"], cell["max"], cell["median"]) == (5, 2.0, 2.5, 2.2)
    assert (cell["q1"], cell["q3"], cell["mean"]) == pytest.approx((2.1, 2.3, np.mean(values)))
    assert cell["std"] == pytest.approx(np.std(values, ddof=1))


def test_paper_stars():
    assert [stars(p) for p in (0.0009, 0.001, 0.0099, 0.01, 0.049, 0.05, 0.9)] == \
        ["***", "**", "**", "*", "*", "ns", "ns"]


def test_scaled_improvement_divides_by_the_best_whatever_its_sign():
    bo, random = np.array([0.2, 0.5, 0.4]), np.array([0.1, 0.3, 1.0])
    # best 1.0
    np.testing.assert_allclose(analysis.scaled_improvement(bo, random), [0.1, 0.2, -0.5])
    negative = analysis.scaled_improvement(np.array([-2.0, -0.5]), np.array([-1.0, -1.0]))
    # best −0.5: BO behind by 1 gives +2, ahead by 0.5 gives −1
    np.testing.assert_allclose(negative, [2.0, -1.0])
    # best exactly 0
    assert analysis.scaled_improvement(np.array([0.0, -1.0]), np.array([-3.0, 0.0])) is None


def test_generations_alive_counts_each_generation_whose_window_holds_the_parent():
    """Offspring 5 (parent 0) lives in generations 1..14, its parent only in 0..1: the authors'
    window of 11 generations (g − 10 … g) finds the parent for g = 1..11, not after. Offspring 6's
    parent 5 is alive beside it (the window includes generation g itself). The initial robots have
    no parent: not counted."""
    populations = {0: [0, 1, 2], 1: [0, 1, 5]}
    populations.update({g: [1, 2, 5] for g in range(2, 13)})
    populations.update({g: [5, 6] for g in (13, 14)})
    counted = analysis.generations_alive({5: 0, 6: 5}, populations)
    assert counted == {5: 11, 6: 2}
    assert analysis.AUTHORS_WINDOW == 11


### analysis.py: the tables of the tiny experiment against its stored runs

@pytest.mark.slow
def test_every_table_has_its_documented_columns(experiment):
    _, out = experiment
    for name, columns in analysis.TABLES.items():
        header, rows = read_csv(out / f"{name}.csv")
        assert tuple(header) == columns
        assert rows, f"{name}.csv is empty"
        block = documented_block(name)
        for column in columns:
            assert re.search(rf"(?<![\w.-]){re.escape(column)}(?![\w-])", block), (
                f"{name}.csv column {column} is not documented in its entry of docs/analysis.md's "
                f"Every column")


def documented_block(table: str) -> str:
    """The entry of `table`.csv in docs/analysis.md's "Every column": from `TABLE.csv:` to the next
    entry."""
    doc = (pathlib.Path(HERE) / "docs" / "analysis.md").read_text()
    doc = doc[doc.index("\n## Every column"):]
    start = doc.index(f"\n{table}.csv:")
    following = re.search(r"\n(\S+\.csv:|Figures|```)", doc[start + 1:])
    return doc[start: start + 1 + following.start()] if following else doc[start:]


@pytest.mark.slow
def test_performance_tables_match_the_stored_runs(experiment):
    runs, out = experiment
    _, rows = read_csv(out / "runs.csv")
    assert len(rows) == 6
    best = {}
    for row in rows:
        store = ResultsStore.open(row["path"])
        individuals = [store.individual(i) for i in store.individual_ids()]
        own = sum(len([e for e in store.evaluations(i["id"]) if e["kind"] != INHERITED])
                  for i in individuals)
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
        a, b = best[row["controller"], row["terrain"], row["method_a"]], best[row["controller"],
                                                                              row["terrain"],
                                                                              row["method_b"]]
        expected = mannwhitneyu(a, b, alternative="two-sided")
        assert (float(row["U"]) == expected.statistic
                and float(row["p"]) == pytest.approx(expected.pvalue))
        assert float(row["A12"]) == pytest.approx(float(row["U"]) / (len(a) * len(b)))
        assert (row["stars"] == stars(float(row["p"]))
                and row["magnitude"] == magnitude(float(row["A12"])))
        ps.append(float(row["p"]))
    assert [float(r["p_holm"]) for r in comparisons] == pytest.approx(holm(ps))


@pytest.mark.slow
def test_fitness_tables_recompute_from_the_stored_populations(experiment):
    runs, out = experiment
    _, run_rows = read_csv(out / "runs.csv")
    _, per_run = read_csv(out / "fitness_runs.csv")
    assert len(per_run) == 6 * 3  # 6 runs, generations 0..2
    by_run = {}
    for row in run_rows:
        store = ResultsStore.open(row["path"])
        for g in range(3):
            members = store.population(g)
            fitness = np.array([store.individual(i)["fitness"] for i in members])
            stored = store.generation_summary(g)  # written by the EA as the generation ended
            (mine,) = [r for r in per_run if (cell(r), r["run"], r["generation"])
                       == (cell(row), row["run"], str(g))]
            assert int(mine["robots"]) == len(members) == 4
            assert float(mine["best"]) == fitness.max() == stored["best"]
            assert (float(mine["mean"]) == pytest.approx(fitness.mean())
                    == pytest.approx(stored["mean"]))
            assert float(mine["median"]) == np.median(fitness)
            born = [store.individual(i) for i in store.individual_ids()]
            # every robot born up to g
            so_far = max(b["fitness"] for b in born if b["generation"] <= g)
            assert float(mine["best_so_far"]) == so_far >= fitness.max()
            by_run.setdefault((cell(row), g), []).append([fitness.max(), fitness.mean(),
                                                          np.median(fitness), so_far])
        store.close()
    _, per_cell = read_csv(out / "fitness.csv")
    assert len(per_cell) == 3 * 3
    for row in per_cell:
        values = np.array(by_run[cell(row), int(row["generation"])])  # (runs, 3)
        assert int(row["runs"]) == len(values) == 2
        for k, statistic in enumerate(("best", "mean", "median", "best_so_far")):
            assert float(row[f"{statistic}_mean"]) == pytest.approx(values[:, k].mean())
            assert float(row[f"{statistic}_q1"]) == pytest.approx(np.percentile(values[:, k], 25))
            assert float(row[f"{statistic}_q3"]) == pytest.approx(np.percentile(values[:, k], 75))
        assert float(row["best_q1"]) <= float(row["best_mean"]) <= float(row["best_q3"])
    for (c, run), rows in itertools.groupby(
            sorted(per_run, key=lambda r: (cell(r), r["run"], int(r["generation"]))),
            key=lambda r: (cell(r), r["run"])):
        so_far = [float(r["best_so_far"]) for r in rows]
        assert so_far == sorted(so_far), (c, run)  # the best so far never falls


@pytest.mark.slow
def test_summary_mean_and_std_and_the_small_sample_note(experiment):
    _, out = experiment
    _, run_rows = read_csv(out / "runs.csv")
    _, summary = read_csv(out / "summary.csv")
    for row in summary:
        best = [float(r["best_fitness"]) for r in run_rows if cell(r) == cell(row)]
        assert float(row["mean"]) == pytest.approx(np.mean(best))
        assert float(row["std"]) == pytest.approx(np.std(best, ddof=1))  # 2 runs: |a - b| / sqrt(2)
        assert float(row["std"]) == pytest.approx(abs(best[0] - best[1]) / math.sqrt(2))
    _, comparisons = read_csv(out / "comparisons.csv")
    # 2 runs each
    assert len(comparisons) == 3 and all(row["note"] == analysis.FEW_RUNS for row in comparisons)


def test_small_sample_note_from_five_runs_on():
    assert analysis.small_sample_note(5, 5) == "" and analysis.small_sample_note(20, 5) == ""
    assert (analysis.small_sample_note(4, 20) == analysis.small_sample_note(5, 1)
            == analysis.FEW_RUNS)
    assert "fewer than 5 runs" in analysis.FEW_RUNS


@pytest.mark.slow
def test_parent_distance_counts_match_the_stored_individuals(experiment):
    runs, out = experiment
    _, rows = read_csv(out / "parent_distance.csv")
    expected = {}
    for path in run_files(runs):
        store = ResultsStore.open(path)
        method = store.config()["method"]
        individuals = {i["id"]: i for i in (store.individual(i) for i in store.individual_ids())}
        store.close()
        # the authors' rows: (generation, member) of the population table
        with sqlite3.connect(path) as db:
            members = db.execute("SELECT generation, individual FROM populations").fetchall()
        counts = expected.setdefault(method, {d: [0] * 8 for d in analysis.DISTANCES})
        for child in individuals.values():
            if child["parent"] is not None:
                parent = individuals[child["parent"]]
                genotypes = from_json(parent["genotype"]), from_json(child["genotype"])
                assert child["parent_distance"] == tree_edit_distance(*genotypes)
                assert child["parent_distance_authors"] == top_down_distance(*genotypes)
                # parent among rows g − 10 … g
                alive = sum(1 for g, i in members if i == child["id"] and any(
                    h == child["parent"] and g - 10 <= gh <= g for gh, h in members))
                # born into the population, its parent alive the generation before
                assert alive >= 1
                for k, d in enumerate((child["parent_distance"], child["parent_distance_authors"])):
                    for block, weight in ((0, 1), (4, alive)):
                        counts[analysis.DISTANCES[min(d, 5)]][block + 2 * k] += weight
                        counts[analysis.DISTANCES[min(d, 5)]][block + 2 * k + 1] += \
                            weight * (child["fitness"] > parent["fitness"])
    for row in rows:
        assert ([int(row[c]) for c in analysis.DISTANCE_COLUMNS[4:]]
                == expected[row["method"]][row["distance"]])
    assert sum(int(r["offspring"]) for r in rows) == sum(int(r["offspring_authors"])
                                                         for r in rows) == 6 * 2 * 2
    # some live on
    assert sum(int(r["offspring_alive"]) for r in rows) > sum(int(r["offspring"]) for r in rows)


@pytest.mark.slow
def test_reasons_match_the_stored_evaluations(experiment):
    runs, out = experiment
    _, rows = read_csv(out / "reasons.csv")
    expected = {}
    for path in run_files(runs):
        store = ResultsStore.open(path)
        method = store.config()["method"]
        for i in store.individual_ids():
            for e in store.evaluations(i):
                if e["kind"] != evolution.INHERITED:
                    expected.setdefault(method, Counter())[e["reason"]] += 1
        store.close()
    assert {r["method"] for r in rows} == set(expected)
    for row in rows:
        counts = expected[row["method"]]
        assert int(row["evaluations"]) == sum(counts.values())
        for reason in vocabulary.REASONS:
            assert float(row[reason]) == pytest.approx(counts[reason] / sum(counts.values()))
        assert sum(float(row[r]) for r in vocabulary.REASONS) == pytest.approx(1.0)


@pytest.mark.slow
def test_locomotion_table_replays_each_runs_best_robot(experiment, tmp_path, capsys):
    # 0.4 s episodes: too short for a gait label, refused before anything is written
    short, _ = experiment
    assert analysis.main([str(short), "--out", str(tmp_path / "short"), "--locomotion"]) == 2
    err = capsys.readouterr().err
    assert (err.count("\n") == 1 and "too short for a gait label" in err
            and "leave out --locomotion" in err)
    assert f"--duration {locomotion.MIN_EPISODE_S:g}" in err and not (tmp_path / "short").exists()
    runs = tmp_path / "runs"  # the shortest episodes that get a label
    assert reproduce.main(["--population", "2", "--offspring", "1", "--generations", "1",
                           "--budget", "1", "--duration", str(locomotion.MIN_EPISODE_S), "--method",
                           "none,inherit", "--workers", "1", "--quiet", "--out", str(runs)]) == 0
    assert analysis.main([str(runs), "--out", str(tmp_path), "--locomotion"]) == 0
    header, rows = read_csv(tmp_path / "locomotion.csv")
    assert tuple(header) == analysis.locomotion_columns() and len(rows) == len(run_files(runs))
    for row in rows:
        path = next(p for p in run_files(runs) if os.path.basename(p).startswith(
            f"{row['controller']}-{row['terrain']}-{row['method']}-run{int(row['run']):02d}"))
        with ResultsStore.open(path) as store:
            fitness, config = store.fitness_by_id(), Config(**store.config())
            best = max(fitness.values())
            individual = load_individual(store, min(i for i, f in fitness.items() if f == best))
        assert int(row["individual"]) == individual.id
        assert float(row["fitness"]) == best  # the replay is the stored evaluation
        # the same episode, built here from the stored individual
        body = develop(individual.genotype)
        targets = evolution.controller_targets(individual.genotype, body,
                                               evolution.best_controller(individual), config)
        features = locomotion.gait_features(compile_robot(body.tree, config.terrain,
                                                          config.physics), targets,
                                            config.duration)
        assert {k: float(row[k])
                for k in locomotion.FEATURES} == pytest.approx(features, rel=1e-6, abs=1e-9)
        assert row["label"] == locomotion.classify(features)


### analysis.py: the one-generation study's tables, endpoints and power

@pytest.mark.slow
def test_one_generation_figure_is_drawn(one_generation_study, tmp_path):
    pytest.importorskip("matplotlib", reason="--plots needs the optional extra matplotlib "
                        "(requirements-extras.txt)")
    folder, _ = one_generation_study
    assert analysis.main([str(folder / "direct"), "--out", str(tmp_path), "--plots"]) == 0
    with open(tmp_path / "one_generation.png", "rb") as file:
        assert file.read(8) == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("module", ["render", "genotype", "controllers", "gp", "evolution",
                                    "terrains", "simulation",
                                    "database", "execution", "studies", "vocabulary"])
def test_a_module_run_by_mistake_says_what_to_run_instead(module):
    done = subprocess.run([sys.executable, f"{module}.py"], cwd=HERE, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 2 and done.stdout == ""
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith(f"{module}.py is a module of the package, not a command: run python "
                           f"reproduce.py")
    assert (("--show FILE" in line) == (module == "render")
            and ("--study NAME" in line) == (module == "studies"))


@pytest.mark.parametrize("study", ["learning-delta", "longer-budget", "one-generation"])
def test_each_study_has_its_own_help_with_its_flags_and_defaults(study, capsys):
    assert reproduce.main(["--study", study, "--help"]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"usage: python reproduce.py --study {study} [flags]")
    flags = set(re.findall(r"^  (--[a-z-]+)", text, re.M))
    own = {"learning-delta": {"--from", "--restart", "--random"}, "longer-budget": {"--from",
           "--restart", "--robots",
           "--iterations"}, "one-generation": {"--pool", "--offspring", "--budget",
           "--terrain", "--acquisition", "--duration", "--seed", "--out"}}
    assert flags == own[study] | {"--controller", "--resume", "--allow-version-change",
                                  "--workers", "--scheduler", "--quiet"}
    assert not re.search(
            r"\b(database|studies|evolution|genotype|execution)\.\w|run_study|STUDY_SCHEMA", text)
    assert len(text.splitlines()) < 50
    if study == "one-generation":
        assert f"(default {studies.OFFSPRING};" in text and f"(default {studies.POOL};" in text


def test_show_help_and_a_glob_without_grid_are_answered(capsys):
    assert reproduce.main(["--show", "--help"]) == 0
    assert capsys.readouterr().out.startswith("usage: python reproduce.py")
    assert reproduce.main(["--show", "runs/nowhere/*.sqlite"]) == 2
    assert capsys.readouterr().err.strip() == (
        "reproduce.py --show: error: runs/nowhere/*.sqlite: a pattern of several results files is "
        "for --grid (each run's best body, one tile each): add --grid, or name one file")


@pytest.mark.slow
def test_every_command_says_in_one_line_when_its_mujoco_is_not_the_authors(
        tmp_path, capsys, monkeypatch):
    """Under another MuJoCo (here pretended: 9.9.9) reproduce.py, analysis.py and bench.py print the
    notice once; under the authors' they print none."""
    import importlib.metadata
    real = importlib.metadata.version

    def outputs():
        assert reproduce.main([*TINY, "--method", "none", "--workers", "1", "--out",
                               str(tmp_path / "run")]) == 0
        assert analysis.main([str(DATA / "one-generation"), "--out", str(tmp_path / "stats")]) == 0
        assert bench.main(["bodies", "--bodies", "5", "--pool", "3", "--generations", "1"]) == 0
        printed = capsys.readouterr()
        return printed.out + printed.err

    monkeypatch.setattr(numeric_platform, "simulator_notice", REAL_SIMULATOR_NOTICE)
    monkeypatch.setattr(importlib.metadata, "version",
                        lambda name: "2.3.7" if name == "mujoco" else real(name))
    assert "simulator: MuJoCo" not in outputs()
    shutil.rmtree(tmp_path / "run")
    monkeypatch.setattr(importlib.metadata, "version",
                        lambda name: "9.9.9" if name == "mujoco" else real(name))
    notice = numeric_platform.simulator_notice()
    assert notice.startswith("simulator: MuJoCo 9.9.9, not the authors' 2.3.7: ")
    assert outputs().splitlines().count(notice) == 3


def test_long_work_says_first_what_it_will_do_and_how_long():
    pace = reproduce.EPISODE_PACE
    assert reproduce.cost_line(100, 6.0, 2) is None  # 66 s of CPU: no line
    episodes = 19_500  # the one-generation study at M = 150: (50 + 4 · 150) · 30
    line = reproduce.cost_line(episodes, 30.0, 2)
    cpu = episodes * 30.0 * pace / 3600
    assert line == (f"this will simulate up to 19500 episodes of 30 s: about {cpu:.1f} CPU-hours, "
                    f"about {cpu / 2:.1f} h of wall time on 2 workers (at {pace} s of CPU per "
                    f"simulated second, measured on the flat field; other terrains about 1.1x)")
    assert reproduce.cost_line(episodes, 30.0, None).endswith(
        f"about {cpu:.1f} CPU-hours (on the cluster's workers) (at {pace} s of CPU per simulated "
        f"second, measured on the flat field; other terrains about 1.1x)")
    # episodes whose wall time on 2 workers is LONG_WORK
    threshold = reproduce.LONG_WORK / (30.0 * pace) * 2
    assert (reproduce.cost_line(int(threshold) - 1, 30.0, 2) is None
            and reproduce.cost_line(int(threshold) + 1, 30.0, 2))


def test_the_runs_next_step_asks_for_plots_only_where_matplotlib_is(monkeypatch):
    find_spec = importlib.util.find_spec
    assert "--plots" in reproduce.next_steps("runs/quick") or find_spec("matplotlib") is None
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "matplotlib" else find_spec(name, *a))
    line = reproduce.next_steps("runs/quick")
    assert line.startswith("next: python analysis.py runs/quick --out runs/quick/stats   "
                           "(statistics as CSV)")
    assert "--plots" not in line and line.endswith("pip install -r requirements-extras.txt")


@pytest.mark.slow
def test_plots_without_matplotlib_is_refused_before_any_work(
        one_generation_study, tmp_path, capsys, monkeypatch):
    folder, _ = one_generation_study
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "matplotlib" else find_spec(name, *a))
    assert analysis.main([str(folder / "direct"), "--out", str(tmp_path / "stats"), "--plots"]) == 2
    assert capsys.readouterr().err.strip() == f"analysis.py: error: {analysis.PLOTS_EXTRA}"
    assert not (tmp_path / "stats").exists()  # refused before the tables: nothing written


@pytest.mark.slow
def test_one_generation_tables_against_scipy(one_generation_study, tmp_path):
    folder, _ = one_generation_study
    assert analysis.main([str(folder / "direct"), "--out", str(tmp_path)]) == 0
    header, rows = read_csv(tmp_path / "one_generation.csv")
    assert tuple(header) == analysis.ONE_GENERATION_COLUMNS and len(rows) == 5
    assert ([int(r["offspring"]) for r in rows] == list(range(5))
            and {r["design"] for r in rows} == {"tournament"})
    _, summary = read_csv(tmp_path / "one_generation_summary.csv")
    groups = [("all", "all", rows)] + [
        ("distance_authors", s, [r for r in rows
                                 if analysis.distance_split(int(r["distance_authors"])) == s])
        for s in analysis.DISTANCE_SPLITS] + [
        ("parent_fitness", s, [r for r in rows
                               if (float(r["parent_fitness"]) == 0) == (s == "zero")])
        for s in ("zero", "non-zero")]
    expected = {("paired difference", "none", "inherit"), ("paired difference",
                                                           "none", "reevaluate"),
                ("paired difference", "inherit", "reevaluate"),
                ("learning delta", "random", "none"),
                ("learning delta", "random", "inherit"), ("learning delta", "random", "reevaluate")}
    # every row of every split: b - a recomputed from one_generation.csv
    for split_by, split, chosen in groups:
        mine = [r for r in summary if (r["split_by"], r["split"]) == (split_by, split)]
        assert {(r["comparison"], r["a"], r["b"])
                for r in mine} == (expected if chosen else set()), (split_by, split)
        assert len(mine) == len(expected if chosen else ())
        for pair in mine:
            d = np.array([float(r[pair["b"]]) - float(r[pair["a"]]) for r in chosen])
            assert (int(pair["n"]), int(pair["nonzero"]),
                    float(pair["median"])) == (len(d), np.count_nonzero(d),
                                               np.median(d))
            assert (float(pair["ci_low"]),
                    float(pair["ci_high"])) == analysis.median_interval(d)[1:]
            if np.count_nonzero(d) and len(d) > 1:
                tied = np.count_nonzero(d) < len(d) or len(np.unique(np.abs(d))) < len(d)
                assert float(pair["p"]) == pytest.approx(
                    wilcoxon(d, zero_method="zsplit",
                             method="asymptotic" if tied else "exact").pvalue)
    _, arms = read_csv(tmp_path / "one_generation_arms.csv")
    # each arm's fitness, from the offspring rows
    for arm in ("parent", "none", "inherit", "reevaluate", "random"):
        row = next(r for r in arms if r["arm"] == arm)
        f = np.array([float(r["parent_fitness" if arm == "parent" else arm]) for r in rows])
        hinges = [int(r["parent_hinges" if arm == "parent" else "offspring_hinges"]) for r in rows]
        assert (int(row["n"]), int(row["zero"]),
                int(row["hingeless"])) == (len(f), np.sum(f == 0), hinges.count(0))
        assert (float(row["median"]),
                float(row["mean"])) == pytest.approx((np.median(f), np.mean(f)))
        assert float(row["share_zero"]) == pytest.approx(np.mean(f == 0))
    assert int(next(r for r in arms if r["arm"] == "pool")["n"]) == 4
    # the study's fields are documented once
    for name, columns in analysis.ONE_GENERATION_TABLES.items():
        assert tuple(read_csv(tmp_path / f"{name}.csv")[0]) == columns
        for column in columns if name == "one_generation" else columns[len(analysis.STUDY_FIELDS):]:
            assert re.search(rf"(?<![\w.-]){re.escape(column)}(?![\w-])",
                             documented_block(name)), (name, column)


def synthetic_offspring(n=80, seed=3):
    """one_generation.csv rows (one study) with zeros, ties and both signs, at distances 0..5."""
    rng = np.random.default_rng(seed)
    rows = []
    for j in range(n):
        none = 0.0 if j % 7 == 0 else float(np.round(rng.gamma(2, 0.1), 3))
        rows.append({**dict.fromkeys(analysis.STUDY_FIELDS, "s"), "offspring": j,
                     "distance_authors": j % 6,
                     "parent_fitness": 0.0 if j % 11 == 0 else 1.0, "none": none,
                     "inherit": none if j % 7 == 0
                     else float(np.round(none + rng.normal(0.01, 0.05), 3)), "reevaluate": none
                     if j % 5 == 0 else float(np.round(none + rng.normal(0.03, 0.05), 3)),
                     "random": float(np.round(rng.gamma(2, 0.09), 3))})
    return rows


def naive_zsplit_p(d, alternative):
    """The signed-rank test with zsplit by its textbook formula (normal approximation,
    tie-corrected)."""
    d = np.asarray(d, dtype=float)
    n, ranks = len(d), scipy_rankdata(np.abs(d))
    t_plus = ranks[d > 0].sum() + ranks[d == 0].sum() / 2
    _, ties = np.unique(np.abs(d), return_counts=True)
    sigma = math.sqrt(n * (n + 1) * (2 * n + 1) / 24 - np.sum(ties**3 - ties) / 48)
    z = (t_plus - n * (n + 1) / 4) / sigma
    upper = 0.5 * math.erfc(z / math.sqrt(2))
    return upper if alternative == "greater" else 2 * min(upper, 1 - upper)


@pytest.mark.slow
def test_one_generation_arms_report_a_pool_whose_offspring_are_not_in_yet(
        one_generation_study, tmp_path):
    folder, _ = one_generation_study
    path = tmp_path / "study" / one_generation_file(folder / "direct").name
    os.makedirs(path.parent)
    shutil.copy(one_generation_file(folder / "direct"), path)
    # as a study stopped before any offspring had all four searches
    with sqlite3.connect(path) as db:
        db.execute("DELETE FROM samples WHERE learner != 'parent'")
        db.execute("DELETE FROM robots WHERE learner != 'parent'")
    db.close()
    assert analysis.main([str(path.parent), "--out", str(tmp_path / "stats")]) == 0
    _, arms = read_csv(tmp_path / "stats" / "one_generation_arms.csv")
    with database.OneGenerationStore.open(str(path)) as store:
        pool = [r["fitness"] for r in store.robots()]
    assert [(r["arm"], int(r["n"]), int(r["zero"])) for r in arms] == [("pool", 4, pool.count(0.0))]
    assert float(arms[0]["median"]) == np.median(pool)


def stopped_study_copy(full, tmp_path):
    """A copy of the tiny study (planned M = 5) as it stood with offspring 0..2 complete and
    offspring 3 half done."""
    path = tmp_path / "stopped" / full.name
    os.makedirs(path.parent)
    shutil.copy(full, path)
    with sqlite3.connect(path) as db:
        for table in ("samples", "robots"):
            db.execute(f"DELETE FROM {table} WHERE learner != 'parent' AND (body > 3 OR body = 3 "
                       f"AND learner IN ('inherit', 'random'))")
    db.close()
    return path


@pytest.mark.slow
def test_a_study_stopped_part_way_says_interim_and_holds_nothing(
        one_generation_study, tmp_path, capsys, monkeypatch):
    """Offspring 0..2 of the planned 5: every output says "interim, 3 of 5" and no verdict holds,
    even at a level that the numbers would pass (ALPHA made lax), until the plan is complete or
    --interim asks for the look."""
    folder, _ = one_generation_study
    path = stopped_study_copy(one_generation_file(folder / "direct"), tmp_path)
    assert database.OneGenerationStore.open(str(path)).meta()[studies.PLANNED_OFFSPRING] == "5"
    monkeypatch.setattr(analysis, "ALPHA", 0.99)
    assert analysis.main([str(path), "--out", str(tmp_path / "stats")]) == 0
    printed = capsys.readouterr().out
    assert ("3 of the planned 5 offspring complete (`authors`): its verdicts are not final"
            in printed)
    _, endpoints = read_csv(tmp_path / "stats" / "one_generation_endpoints.csv")
    assert {row["look"] for row in endpoints} == {"interim, 3 of 5"}
    assert not [row for row in endpoints if row["verdict"].startswith(("holds", "not shown"))]
    assert {row["verdict"] for row in endpoints
            if row["endpoint"] != "E3"} <= {analysis.NOT_FINAL, "too few offspring"}
    findings = (tmp_path / "stats" / analysis.FINDINGS).read_text()
    assert "`authors` (interim, 3 of 5 offspring)" in findings and ": holds" not in findings
    plt = pytest.importorskip("matplotlib.pyplot",
                              reason="the figure's title needs the optional extra matplotlib")
    rows = analysis.one_generation_rows(analysis.read_one_generation([str(path)])[0])[0]
    figure = analysis.plot_one_generation(plt, rows, analysis.one_generation_summary(rows),
                                          endpoints_of(endpoints))
    assert "interim, 3 of 5 offspring" in figure.axes[0].get_title(loc="left")
    plt.close(figure)


def endpoints_of(csv_rows):
    """Endpoint rows read back from CSV, with the study fields' types as analysis.py makes them."""
    return [{**row, "duration": float(row["duration"]), "budget": int(row["budget"]),
             "pool": int(row["pool"])}
            for row in csv_rows]


def test_one_generation_analysis_of_the_first_offspring_equals_the_study_stopped_there(
        one_generation_study, tmp_path, capsys, monkeypatch):
    """--offspring M analyses offspring 0..M-1 exactly as a file holding only them (an interim look
    does not move while the study goes on); asking for more than are complete says so; misuse is one
    line."""
    folder, _ = one_generation_study
    full = one_generation_file(folder / "direct")
    path = stopped_study_copy(full, tmp_path)
    assert analysis.main([str(path.parent), "--out", str(tmp_path / "stopped-stats"),
                          "--power", "10"]) == 0
    assert "one-generation study unfinished" in capsys.readouterr().out
    assert analysis.main([str(full), "--offspring", "3", "--out", str(tmp_path / "first"),
                          "--power", "10"]) == 0
    assert "unfinished" not in capsys.readouterr().out  # offspring 3 and 4 are not asked for
    tables = sorted(name for name in os.listdir(tmp_path / "first") if name.endswith(".csv"))
    assert "one_generation_endpoints.csv" in tables and "one_generation_power.csv" in tables
    for name in tables:
        first, stopped = (read_csv(tmp_path / "first" / name),
                          read_csv(tmp_path / "stopped-stats" / name))
        assert first == stopped, name
    _, rows = read_csv(tmp_path / "first" / "one_generation.csv")
    assert [int(r["offspring"]) for r in rows] == [0, 1, 2]
    assert analysis.main([str(full), "--offspring", "3", "--interim", "--out",
                          str(tmp_path / "interim")]) == 0
    header, interim = read_csv(tmp_path / "interim" / "one_generation_endpoints.csv")
    _, first = read_csv(tmp_path / "first" / "one_generation_endpoints.csv")
    assert ("holds: p_holm < 0.001 (the interim boundary)**"
            in (tmp_path / "interim" / analysis.FINDINGS).read_text())
    assert ("holds: p_holm < 0.05 at the planned M"
            in (tmp_path / "first" / analysis.FINDINGS).read_text())
    # the same numbers; verdicts at the interim level, or none yet
    for look, row in zip(interim, first):
        assert {k: look[k] for k in header
                if k != "verdict"} == {k: row[k] for k in header if k != "verdict"}
        assert look["look"] == row["look"] == "interim, 3 of 5"
        if row["endpoint"] != "E3" and row["p_holm"] != "nan":
            assert look["verdict"] == ("holds" if float(row["p_holm"]) < analysis.INTERIM_ALPHA
                                       else "not shown")
            # 3 of the planned 5: no verdict without --interim
            assert row["verdict"] == analysis.NOT_FINAL
    # 3 offspring show nothing at 0.001 or 0.05: a lax level
    monkeypatch.setattr(analysis, "INTERIM_ALPHA", 0.99)
    monkeypatch.setattr(analysis, "ALPHA", 0.99)
    assert analysis.main([str(full), "--offspring", "3", "--interim", "--out",
                          str(tmp_path / "lax")]) == 0
    # offspring 0..4 of 5: final
    assert analysis.main([str(full), "--out", str(tmp_path / "whole")]) == 0
    _, lax = read_csv(tmp_path / "lax" / "one_generation_endpoints.csv")
    _, whole = read_csv(tmp_path / "whole" / "one_generation_endpoints.csv")
    tested = [row for row in lax if row["endpoint"] != "E3" and row["p_holm"] != "nan"]
    assert any(float(row["p_holm"]) < 0.99 for row in tested)
    for row in tested:  # --interim judges at INTERIM_ALPHA
        assert row["verdict"] == ("holds" if float(row["p_holm"]) < 0.99 else "not shown")
    assert all(row["look"] == "final, 5 of 5" for row in whole)
    # the final look at ALPHA
    for row in (r for r in whole if r["endpoint"] != "E3" and r["p_holm"] != "nan"):
        assert row["verdict"] == ("holds" if float(row["p_holm"]) < 0.99 else "not shown")
    assert analysis.main([str(full), "--offspring", "9", "--out", str(tmp_path / "all")]) == 0
    assert (f"one-generation study short: {full}: asked for offspring 0..8, 5 of them complete"
            in capsys.readouterr().out)
    _, rows = read_csv(tmp_path / "all" / "one_generation.csv")
    assert [int(r["offspring"]) for r in rows] == [0, 1, 2, 3, 4]
    for argv, message in (([str(full), "--offspring", "0"],
                           "--offspring must be at least 1, not 0"),
                          ([str(tmp_path / "first"), "--offspring", "3"],
                           "--offspring is for one-generation studies"),
                          ([str(full), "--interim"],
                           "--interim is a look at the first offspring: add --offspring M")):
        assert analysis.main([*argv, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1


def test_one_generation_endpoints_against_independent_computations():
    rows = synthetic_offspring()
    endpoints = {r["endpoint"]: r for r in analysis.one_generation_endpoints(rows)}
    assert set(endpoints) == {"E1", "E2", "E3", "E4a", "E4b"}
    p = {}
    for name, a, b in (("E1", "none", "reevaluate"), ("E2", "none", "inherit")):
        d = np.array([r[b] - r[a] for r in rows])
        row = endpoints[name]
        assert (row["estimate"] == np.median(d) and row["nonzero"] == np.count_nonzero(d)
                < len(d) == row["n"])
        # 80 pairs: normal approximation
        assert row["p"] == pytest.approx(naive_zsplit_p(d, "greater"), rel=1e-9)
        assert row["ci_low"] <= row["estimate"] <= row["ci_high"]
        p[name] = row["p"]
    low, high = sorted(p.values())
    holm_by_hand = {name: min(1.0, 2 * low) if value == low else min(1.0, max(2 * low, high))
                    for name, value in p.items()}
    assert {name: endpoints[name]["p_holm"] for name in p} == pytest.approx(holm_by_hand)
    d3 = np.array([r["none"] - r["random"] for r in rows])
    assert endpoints["E3"]["p"] == pytest.approx(naive_zsplit_p(d3, "two-sided"), rel=1e-9)
    assert endpoints["E3"]["estimate"] == np.median(d3)
    for name, method in (("E4a", "reevaluate"), ("E4b", "inherit")):
        near = [r[method] - r["none"] for r in rows if r["distance_authors"] == 1]
        far = [r[method] - r["none"] for r in rows if r["distance_authors"] >= 3]
        row = endpoints[name]
        assert (row["n_near"], row["n_far"]) == (len(near), len(far))
        assert row["p"] == pytest.approx(mannwhitneyu(near, far, alternative="greater").pvalue)
        assert row["estimate"] == pytest.approx(np.median(near) - np.median(far))
    # a verdict is p_holm against the level asked
    for alpha in (analysis.ALPHA, analysis.INTERIM_ALPHA, 1e-7, 0.08):
        for row in analysis.one_generation_endpoints(rows, alpha):
            if row["endpoint"] != "E3":
                assert row["verdict"] == ("holds" if row["p_holm"] < alpha else "not shown")
    assert ([r["verdict"] for r in analysis.one_generation_endpoints(rows, 1e-7)][:2]
            == ["not shown"] * 2)
    assert ([r["verdict"] for r in analysis.one_generation_endpoints(rows, 0.08)][:2]
            == ["holds"] * 2)
    e3 = endpoints["E3"]
    assert (e3["estimate"], e3["ci_low"], e3["ci_high"]) == analysis.median_interval(d3)
    assert e3["verdict"] == ("interval includes 0" if e3["ci_low"] <= 0 <= e3["ci_high"]
                             else "interval excludes 0")
    for shift, verdict in ((10.0, "interval excludes 0"), (-np.median(d3), "interval includes 0")):
        moved = [{**r, "none": r["none"] + shift} for r in rows]
        assert next(r for r in analysis.one_generation_endpoints(moved, analysis.ALPHA)
                    if r["endpoint"] == "E3")["verdict"] == verdict
    summary = analysis.one_generation_summary(rows)
    zero_parents = next(r for r in summary if (r["split_by"], r["split"], r["b"])
                        == ("parent_fitness", "zero",
                          "reevaluate"))
    assert zero_parents["n"] == sum(1 for r in rows if r["parent_fitness"] == 0)


def exact_bootstrap_median_quantile(n: int, q: float) -> float:
    """The q-quantile of the bootstrap median of 1, 2, ..., n (n odd): P(median <= k) = P(Bin(n,
    k/n) > n/2)."""
    from scipy.stats import binom
    return float(next(k for k in range(1, n + 1) if binom.sf(n // 2, n, k / n) >= q))


def test_median_interval_and_signed_rank():
    values = np.array([0.1, 0.3, 0.2, 0.5, 0.4])
    median, low, high = analysis.median_interval(values)
    assert median == 0.3 and 0.1 <= low <= median <= high <= 0.5
    assert analysis.median_interval(values) == (median, low, high)  # seeded
    # 1..17: the exact bootstrap distribution of the median puts 0.8 % at or below 4, 3.6 % at or
    # below 5 and 10.4 % at or below 6 (and symmetrically above), far enough from 2.5 % and 5 % for
    # 10 000 resamples: the 95 % percentile interval is (5, 13), a 90 % one would be (6, 12)
    n = np.arange(1.0, 18.0)
    interval = (exact_bootstrap_median_quantile(17, 0.025),
                exact_bootstrap_median_quantile(17, 0.975))
    assert interval == (5.0, 13.0) and exact_bootstrap_median_quantile(17, 0.05) == 6.0
    assert analysis.median_interval(n) == (9.0, *interval)
    # median(a) - median(b)
    assert analysis.median_difference_interval(n, np.full(17, 3.0)) == (6.0, 2.0, 10.0)
    assert analysis.median_difference_interval(np.full(17, 3.0), n) == (-6.0, -10.0, -2.0)
    assert (math.isnan(analysis.signed_rank(np.zeros(4))[0])
            and math.isnan(analysis.signed_rank(np.ones(1))[0]))
    # all 8 positive: exact test
    assert analysis.signed_rank(np.arange(1.0, 9.0)) == (pytest.approx(2 / 2**8), 8)
    with_zeros = np.array([0.0, 0.0, 0.3, -0.1, 0.2, 0.4, 0.5, -0.05, 0.6, 0.7, 0.8,
                           0.9, 1.0, 1.1, 1.2])
    assert (analysis.signed_rank(with_zeros, "greater")
            == (pytest.approx(naive_zsplit_p(with_zeros, "greater")), 13))
    assert [analysis.distance_split(d) for d in (0, 1, 2, 3, 9)] == ["0", "1", "2", "3+", "3+"]


def test_power_simulation():
    d = np.array([r["reevaluate"] - r["none"] for r in synthetic_offspring(40)])
    # the model's null (shift 0) is rejected at the test's level, and more often the larger the
    # shift
    assert abs(analysis.signed_rank_power(analysis.shifted_population(d, 0.0),
                                          60) - analysis.POWER_ALPHA) < 0.012
    # zeros stay: the median lies between 0 and the shift
    population = analysis.shifted_population(d, 0.01)
    assert 0 <= np.median(population) <= 0.01 and np.sum(population == 0) == 2 * np.sum(d == 0) > 0
    assert np.median(analysis.shifted_population(d[d != 0], 0.01)) == pytest.approx(0.01)
    # the vectorised test equals scipy's test of each simulated study (60 pairs: its default method)
    draws = np.random.default_rng(analysis.POWER_SEED).integers(
        len(population), size=(analysis.POWER_RESAMPLES, analysis.MAX_POWER_OFFSPRING))[:, :60]
    by_hand = np.mean([wilcoxon(population[row], zero_method="zsplit", alternative="greater").pvalue
                       < analysis.POWER_ALPHA for row in draws])
    assert analysis.signed_rank_power(population, 60) == by_hand
    shift = analysis.detectable_shift(d, 60)
    assert analysis.signed_rank_power(analysis.shifted_population(d, shift), 60) >= analysis.POWER
    assert analysis.signed_rank_power(analysis.shifted_population(d, 0.9 * shift),
                                      60) < analysis.POWER
    needed = analysis.offspring_needed(d, shift / 2)
    assert needed > 60
    assert analysis.signed_rank_power(analysis.shifted_population(d, shift / 2),
                                      int(needed)) >= analysis.POWER
    assert analysis.signed_rank_power(analysis.shifted_population(d, shift / 2),
                                      int(0.8 * needed)) < analysis.POWER
    assert math.isnan(analysis.detectable_shift(np.zeros(10), 60))
    # most pairs tie: median 0
    assert math.isnan(analysis.shift_for_median(np.array([0.0, 0.0, 0.1]), 0.05))


def test_tournament_median_is_the_median_winner():
    # P(winner < 4) = (3/4)^5 < 1/2
    assert analysis.tournament_median([4.0, 1.0, 3.0, 2.0], 5) == 4.0
    assert analysis.tournament_median([4.0, 1.0, 3.0, 2.0], 1) == 2.0
    rng = np.random.default_rng(5)
    fitness = np.round(rng.gamma(1.5, 0.2, size=50), 2)
    # genotypes unused
    pool = [evolution.Individual(k, 0, None, None, f, ()) for k, f in enumerate(fitness)]
    winners = [evolution.tournament(pool, rng, 5).fitness for _ in range(20001)]
    assert analysis.tournament_median(fitness, 5) == np.median(winners)


@pytest.mark.slow
def test_one_generation_power_of_the_stored_rows(one_generation_study, tmp_path):
    folder, _ = one_generation_study
    assert analysis.main([str(folder / "direct"), "--out", str(tmp_path), "--power", "100"]) == 0
    header, rows = read_csv(tmp_path / "one_generation_power.csv")
    assert tuple(header) == analysis.POWER_COLUMNS and [r["endpoint"] for r in rows] == ["E1", "E2"]
    for column in analysis.POWER_COLUMNS[len(analysis.STUDY_FIELDS):]:
        assert re.search(rf"(?<![\w.-]){re.escape(column)}(?![\w-])",
                         documented_block("one_generation_power"))
    _, offspring = read_csv(tmp_path / "one_generation.csv")
    # zero-fitness parents left out
    used = [r for r in offspring if float(r["parent_fitness"]) != 0]
    for row, (_, a, b) in zip(rows, analysis.PRIMARY_ENDPOINTS):
        assert int(row["offspring"]) == 100 and float(row["alpha"]) == analysis.ALPHA / 2
        # recomputed from the offspring's table
        d = np.array([float(r[b]) - float(r[a]) for r in used])
        assert (int(row["rows"]) == len(d) > 0
                and float(row["zero_share"]) == pytest.approx(np.mean(d == 0)))
        shift, at_target, needed = (float(row[k]) for k in ("shift", "shift_target",
                                                            "offspring_needed"))
        if math.isfinite(shift):  # the smallest shift 100 offspring detect with POWER
            assert analysis.signed_rank_power(analysis.shifted_population(d, shift),
                                              100) >= analysis.POWER
            assert analysis.signed_rank_power(analysis.shifted_population(d, 0.99 * shift),
                                              100) < analysis.POWER
            assert (float(row["median_detected"])
                    == pytest.approx(np.median(analysis.shifted_population(d, shift))))
        # the shift whose median is the target, and the power 100 have there
        if math.isfinite(at_target):
            assert (np.median(analysis.shifted_population(d, at_target))
                    == pytest.approx(float(row["target"])))
            assert float(row["power_at_target"]) == pytest.approx(
                analysis.signed_rank_power(analysis.shifted_population(d, at_target), 100))
        # power reached at the target with `needed`, and so beyond it at 100
        if math.isfinite(needed):
            assert (float(row["power_at_target"]) >= analysis.POWER) == (needed <= 100)
        else:  # nan: more than MAX_POWER_OFFSPRING needed, or no shift reaches the target
            assert not float(row["power_at_target"]) >= analysis.POWER
    assert all(math.isfinite(float(r["shift"])) and math.isfinite(float(r["shift_target"]))
               for r in rows)


def test_pilot_files_are_read_and_refused_when_mixed(tmp_path, capsys):
    pilot = [os.path.join(HERE, "data", "one-generation", f"sine-flat-{a}-10s-seed0.onegen.sqlite")
             for a in ("authors", "exact")]
    copy = tmp_path / os.path.basename(pilot[0])
    shutil.copy(pilot[0], copy)
    store = database.OneGenerationStore.open(str(copy))
    try:
        assert store.design == database.PILOT
        rules = store.rules()
        assert all(r["parent"] == (None if r["learner"] == "parent" else r["body"])
                   for r in store.robots())
    finally:
        store.close()
    with pytest.raises(database.StoreError, match="pilot's design"):
        database.OneGenerationStore.open(str(copy), writable=True)
    assert analysis.main([*pilot, "--out", str(tmp_path / "pilot")]) == 0
    _, rows = read_csv(tmp_path / "pilot" / "one_generation.csv")
    assert (len(rows) == 40 and {r["design"] for r in rows} == {"pilot"}
            and {r["coincides"] for r in rows} == {"1"})
    set_meta(str(copy), "rules", str(rules + 1))  # as if made under other rules
    capsys.readouterr()
    assert analysis.main([pilot[1], str(copy), "--out", str(tmp_path / "mixed")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert (len(error) == 1 and "different rules" in error[0]
            and not os.path.exists(tmp_path / "mixed"))


def documents() -> list[pathlib.Path]:
    """README.md, then docs/*.md in name order: the documents whose commands and quoted tables the
    tests check."""
    return [pathlib.Path(HERE, "README.md"), *sorted(pathlib.Path(HERE, "docs").glob("*.md"))]


def test_readme_findings_tables_are_what_analysis_writes_from_the_committed_rows(
        tmp_path, monkeypatch):
    """Each `<!-- findings: python analysis.py ... -->` of README.md and docs/*.md is followed by
    the one_generation_findings.md that command writes (into a temporary --out) from the rows
    committed in data/."""
    marked = [(document, command) for document in documents()
              for command in re.findall(r"<!-- findings: python analysis\.py (.+?) -->\n",
                                        document.read_text())]
    assert any(document.name == "README.md"
               for document, _ in marked), "README.md quotes no findings table"
    monkeypatch.chdir(HERE)
    for k, (document, command) in enumerate(marked):
        argv = shlex.split(command)
        argv[argv.index("--out") + 1] = str(tmp_path / str(k))
        assert analysis.main(argv) == 0
        written = (tmp_path / str(k) / analysis.FINDINGS).read_text()
        quoted = document.read_text().split(f"<!-- findings: python analysis.py {command} -->\n",
                                            1)[1]
        assert quoted.startswith(written), (f"{document.name}'s findings of `{command}` are not "
                                            f"what it writes")
    rows = [{"endpoint": "E4a", "estimate": -0.0004, "ci_low": -0.25, "ci_high": math.nan,
             "n_near": 5, "n_far": 8, "p": 0.0123, "p_holm": 4.5e-7, "verdict": "holds"}]
    assert (analysis.finding(rows[0])
            == "0.000 m [−0.250, –]; 5 at 1, 8 at 3+; p = 0.012, p_holm = 4.5e−07: holds")


### analysis.py: figures

@pytest.mark.slow
def test_plots_are_non_empty_pngs(experiment, tmp_path):
    pytest.importorskip("matplotlib", reason="the optional extra 'matplotlib' is not installed")
    runs, _ = experiment
    out = tmp_path / "figures"
    assert analysis.main([str(runs), "--out", str(out), "--plots"]) == 0
    # the figures of every table this analysis writes (locomotion needs --locomotion, one_generation
    # its study)
    for name in (n for n in analysis.FIGURES if n not in ("one_generation.png", "locomotion.png")):
        with open(out / name, "rb") as file:
            data = file.read()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


def png_size(path) -> tuple[int, int]:
    """(width, height) px from a PNG's IHDR chunk."""
    with open(path, "rb") as file:
        header = file.read(24)
    assert header[:8] == b"\x89PNG\r\n\x1a\n", path
    return int.from_bytes(header[16:20], "big"), int.from_bytes(header[20:24], "big")


@pytest.mark.slow
def test_figures_are_at_least_1000_px_wide_and_dpi_scales_them(experiment, tmp_path, capsys):
    pytest.importorskip("matplotlib", reason="the optional extra 'matplotlib' is not installed")
    runs, _ = experiment
    sizes = {}
    for dpi in (None, 100):
        out = tmp_path / str(dpi)
        assert analysis.main([str(runs), "--out", str(out), "--plots",
                              *(["--dpi", str(dpi)] if dpi else [])]) == 0
        sizes[dpi] = {p.name: png_size(p) for p in out.iterdir() if p.suffix == ".png"}
    assert (len(sizes[None]) == 5
            and all(width >= 1000 for width, _ in sizes[None].values())), sizes[None]
    for name, (width, height) in sizes[None].items():  # inches fixed: pixels follow the dpi
        assert abs(sizes[100][name][0] * analysis.FIGURE_DPI / 100 - width) <= 2, name
    for flags in (["--dpi", "100"], ["--plots", "--dpi", "20"]):
        assert analysis.main([str(runs), "--out", str(tmp_path / "bad"), *flags]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--dpi" in err and not (tmp_path / "bad").exists()


def synthetic_tables(controllers=evolution.CONTROLLERS, terrains=TERRAINS,
                     methods=evolution.METHODS) -> dict:
    """Rows of every table a figure of analysis.py draws (one-generation aside), for every panel:
    made up, so that every layout can be looked at without runs."""
    rng = np.random.default_rng(0)
    tables = {"runs": [], "comparisons": [], "fitness": [], "learning_delta": [],
              "parent_distance": [], "locomotion": [], "longer_budget": []}
    for c, t, m in itertools.product(controllers, terrains, methods):
        key = {"controller": c, "terrain": t, "method": m}
        tables["runs"] += [{**key, "best_fitness": float(f)} for f in rng.random(5)]
        for g in range(30):
            row = {**key, "generation": g}
            for statistic in analysis.FITNESS_STATISTICS:
                low, high = sorted(rng.random(2))
                row.update({f"{statistic}_q1": low, f"{statistic}_mean": (low + high) / 2,
                            f"{statistic}_q3": high})
            tables["fitness"].append(row)
            tables["learning_delta"].append({**key, "generation": g, "mean": rng.normal(),
                                             "std": rng.random()})
        for d in analysis.DISTANCES:
            n = int(rng.integers(5, 50))
            tables["parent_distance"].append({**key, "distance": d, "offspring_authors": n,
                                              "fitter_authors": int(rng.integers(0, n))})
        tables["locomotion"] += ([{**key, "label": str(rng.choice(locomotion.LABELS))}
                                  for _ in range(20)])
    for m in methods[:-1]:  # the last method has no longer-budget rows: the figure must say so
        tables["longer_budget"] += [{"controller": "all", "terrain": "all", "method": m,
                                     "iteration": i, "robots": 20, "mean": rng.normal(),
                                     "q25": -1.0, "q75": 1.0} for i in range(1, 501)]
        tables["longer_budget"] += [{"controller": "sine", "terrain": t, "method": m,
                                     "iteration": 1, "robots": 5,
                                     "mean": 0.0, "q25": 0.0, "q75": 0.0} for t in terrains]
    for c, t in itertools.product(controllers, terrains):
        tables["comparisons"].append({"controller": c, "terrain": t, "method_a": methods[0],
                                      "method_b": methods[1], "stars": "**"})
    return tables


def shown_tick_labels(ax) -> list:
    """The tick labels matplotlib draws: inside the axis limits (the others are computed but not
    drawn)."""
    (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
    return [t for t in ax.get_xticklabels() if t.get_text() and x0 <= t.get_position()[0] <= x1] + \
        [t for t in ax.get_yticklabels() if t.get_text() and y0 <= t.get_position()[1] <= y1]


@pytest.mark.parametrize("panels", [(("sine",), ("flat",)),
                                    pytest.param((evolution.CONTROLLERS, TERRAINS),
                                                 marks=pytest.mark.slow)])
def test_figure_legends_and_labels_cover_no_data_and_nothing_is_clipped(panels):
    """Every figure of one panel and of the paper's 2 x 4 panels: legends and notes outside every
    axes, every text inside the figure; fitness.png shows both measures and its notes;
    longer_budget.png names the method it lacks."""
    matplotlib = pytest.importorskip("matplotlib",
                                     reason="the optional extra 'matplotlib' is not installed")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    tables = synthetic_tables(*panels)
    for name, (table, draw) in analysis.FIGURES.items():
        if name == "one_generation.png":
            continue
        figure = draw(plt, tables)
        figure.canvas.draw()
        renderer = figure.canvas.get_renderer()
        axes = [ax.get_window_extent(renderer) for ax in figure.axes]
        assert figure.get_figwidth() * analysis.FIGURE_DPI >= 1000, name
        notes = [t for t in (figure._supxlabel,) if t is not None and t.get_text()]
        for covering in [*figure.legends, *(ax.get_legend() for ax in figure.axes
                                            if ax.get_legend()), *notes]:
            box = covering.get_window_extent(renderer)
            assert not any(box.overlaps(a)
                           for a in axes), f"{name}: a legend or note covers an axes"
        texts = [*notes, *(t for ax in figure.axes
                           for t in (ax.title, ax.xaxis.label, ax.yaxis.label) if t.get_text()),
                 *(t for ax in figure.axes for t in shown_tick_labels(ax)),
                 *(t for legend in figure.legends for t in legend.get_texts())]
        whole = figure.bbox
        for text in texts:
            box = text.get_window_extent(renderer)
            inside = (whole.x0 - 1 <= box.x0 and box.x1 <= whole.x1 + 1 and whole.y0 - 1 <= box.y0
                      and box.y1 <= whole.y1 + 1)
            assert inside, f"{name}: {text.get_text()!r} is clipped"
        words = " ".join(t.get_text() for t in figure.findobj(matplotlib.text.Text))
        if name == "fitness.png":
            assert ("best so far" in words and "population's current best" in words
                    and "initial population" in words)
            assert len(figure.axes) == 2 * len(panels[0]) * len(panels[1])
        if name == "longer_budget.png":
            assert f"not shown: {evolution.METHODS[-1]}" in words and "longer budget" in words
        if name == "locomotion.png":
            assert "count" in words and all(float(t.get_position()[1]).is_integer()
                                            for ax in figure.axes for t in shown_tick_labels(ax))
        plt.close(figure)


@pytest.mark.slow
@pytest.mark.parametrize("format, magic", [("pdf", b"%PDF"), ("svg", b"<?xml")])
def test_figures_in_pdf_and_svg(experiment, tmp_path, format, magic):
    pytest.importorskip("matplotlib", reason="the optional extra 'matplotlib' is not installed")
    runs, _ = experiment
    assert analysis.main([str(runs), "--out", str(tmp_path), "--plots", "--format", format]) == 0
    written = sorted(p.name for p in tmp_path.iterdir() if not p.name.endswith(".csv"))
    drawn = [name for name in analysis.FIGURES  # no one-generation study here, no --locomotion
             if name not in ("one_generation.png", "locomotion.png")]
    assert written == sorted(f"{os.path.splitext(name)[0]}.{format}" for name in drawn)
    for name in written:
        assert (tmp_path / name).read_bytes().startswith(magic), name


def test_analysis_format_without_plots_is_a_one_line_error(tmp_path, capsys):
    assert analysis.main([str(tmp_path), "--out", str(tmp_path / "out"), "--format", "pdf"]) == 2
    err = capsys.readouterr().err
    assert err == "analysis.py: error: --format is for the figures: add --plots\n"
    assert analysis.main([str(tmp_path), "--out", str(tmp_path / "out"), "--plots",
                          "--format", "gif"]) == 2
    assert "gif" in capsys.readouterr().err and not (tmp_path / "out").exists()


### analysis.py: bad, incomplete and missing input

def test_empty_and_foreign_input_is_a_one_line_error(tmp_path, capsys):
    assert analysis.main([str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    assert "no results files" in capsys.readouterr().err
    (tmp_path / "notes.sqlite").write_text("not a database")
    assert analysis.main([str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "notes.sqlite" in err


@pytest.mark.slow
def test_different_physics_or_the_same_run_twice_is_refused(experiment, tmp_path, capsys):
    runs, _ = experiment
    mixed = copy_runs(runs, tmp_path / "mixed")
    db = sqlite3.connect(run_files(mixed)[0])
    config = json.loads(db.execute("SELECT value FROM meta WHERE key = 'config'").fetchone()[0])
    db.execute("UPDATE meta SET value = ? WHERE key = 'config'",
               (json.dumps({**config, "physics": "fast"}),))
    db.commit()
    db.close()
    assert analysis.main([str(mixed), "--out", str(tmp_path / "out")]) == 2
    assert "physics" in capsys.readouterr().err
    assert analysis.main([str(runs), run_files(mixed)[1], "--out", str(tmp_path / "out")]) == 2
    assert "same run" in capsys.readouterr().err


@pytest.mark.slow
def test_incomplete_and_missing_runs_are_reported_and_analysed_as_far_as_they_go(
        experiment, tmp_path, capsys):
    runs, _ = experiment
    partial = copy_runs(runs, tmp_path / "partial",
                        keep=lambda name: name != "sine-flat-inherit-run01.sqlite")
    interrupted = str(partial / "sine-flat-none-run01.sqlite")
    # as if killed during generation 2: its robots stored, the generation not
    db = sqlite3.connect(interrupted)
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
    born = store.db.execute("SELECT MAX(fitness), COUNT(*) FROM individuals WHERE "
                            "generation <= 1").fetchone()
    store.close()
    assert (row["complete"], row["generation"]) == ("0", "1")
    assert (float(row["best_fitness"]), int(row["individuals"])) == born
    _, summary = read_csv(out / "summary.csv")
    assert {cell(r): int(r["n"]) for r in summary}[("sine", "flat", "inherit")] == 1
    # --generation analyses every run up to the generation asked
    assert analysis.main([str(runs), "--out", str(out), "--generation", "0"]) == 0
    _, rows = read_csv(out / "runs.csv")
    assert {r["generation"] for r in rows} == {"0"} and {r["individuals"] for r in rows} == {"4"}


@pytest.mark.slow
def test_analysis_names_the_folder_that_lacks_a_study(experiment, tmp_path, capsys):
    runs, _ = experiment
    bare = copy_runs(runs, tmp_path / "some folder")
    assert analysis.main([str(bare), "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    for study in studies.STUDIES:
        assert f"python reproduce.py --study {study} --from '{bare}'" in out, out


### locomotion.py: gait features and rules on hand-made cases, regression on the labelled robots

# the first validation set (labels made under rules version 3): the rules' regression, format tests
LOCOMOTION = DATA / "locomotion-rules3"


def one_module_record(R, xyz, core_on_ground=True):
    """A GaitRecord of a bare core with orientations R (n, 3, 3) and positions xyz (n, 3), one per
    period."""
    n = len(R)
    return locomotion.GaitRecord(n * CONTROL_PERIOD, ("core",), R, xyz, xyz[:, None, :],
                                 np.full((n, 1), core_on_ground), np.zeros((n, 7)))


PERIODS_10S = np.arange(201) * CONTROL_PERIOD  # s; 10 s of control periods
TURN = 2 * np.pi * 0.5  # rad/s: half a revolution per second


def test_a_cube_rolling_along_x_is_rolling():
    angle = TURN * PERIODS_10S  # about +y: rolls towards +x without slipping
    R = Rotation.from_rotvec(np.outer(angle, [0, 1, 0])).as_matrix()
    xyz = np.column_stack([CORE_SIZE / 2 * angle, 0 * angle, 0 * angle + CORE_SIZE / 2])
    f = locomotion.features(one_module_record(R, xyz))
    assert f["core_rev"] == pytest.approx(0.5 * f["analysed_s"], abs=0.02)  # 4.5 rev after settling
    assert f["speed_m_s"] == pytest.approx(CORE_SIZE / 2 * TURN, rel=1e-6)
    assert locomotion.classify(f) == "rolling"


def test_rocking_and_yaw_wobble_are_not_rolling():
    """Rocking ±57° while sliding forward, and a yaw wobble with an out-of-phase roll (its naively
    integrated horizontal angular velocity reaches a whole revolution in 9 s), do not turn the core
    over."""
    slide = np.column_stack([0.05 * PERIODS_10S, 0 * PERIODS_10S, 0 * PERIODS_10S + 0.05])
    rocking = Rotation.from_rotvec(np.outer(np.sin(TURN * PERIODS_10S), [0, 1, 0])).as_matrix()
    wobble = (Rotation.from_rotvec(np.outer(1.0 * np.sin(TURN * PERIODS_10S), [0, 0, 1]))
              * Rotation.from_rotvec(np.outer(0.5 * np.cos(TURN * PERIODS_10S),
                                              [1, 0, 0]))).as_matrix()
    for R in (rocking, wobble):
        f = locomotion.features(one_module_record(R, slide))
        assert f["core_rev"] < 0.2  # at most the net tilt between the first and last period
        assert locomotion.classify(f) == "swimming"  # moving, core on the ground, not elongated


def test_a_body_holding_still_is_other():
    tree = {"type": "core", "rotation": 0.0, "children": {"front": {"type": "hinge",
            "rotation": 0.0, "children": {"attachment": {"type": "brick", "rotation": 0.0}}}}}
    robot = compile_robot(tree, "plane")  # no drop: the classifier's case, not the terrain's
    f = locomotion.gait_features(robot, np.zeros((n_control_calls(2.0), 1)), 2.0)
    assert f["speed_m_s"] < 1e-3 and f["core_rev"] < 0.01 and f["core_ground"] == 1.0
    assert locomotion.classify(f) == "other"


def test_rules_take_the_first_match():
    walker = {"analysed_s": 9.0, "speed_m_s": 0.1, "core_rev": 0.0,
              "core_ground": 0.0, "elongation": 3.0, "fell_off": 0}
    assert locomotion.classify(walker) == "walking"  # before worm
    assert locomotion.classify({**walker, "core_ground": 1.0}) == "worm"
    # ≥ 1 rev per 10 s of 9 s analysed
    assert locomotion.classify({**walker, "core_rev": 0.9}) == "rolling"
    assert locomotion.classify({**walker, "core_rev": 0.9, "speed_m_s": 0.005}) == "other"
    assert locomotion.classify({**walker, "fell_off": 1}) == "other"


def committed_features():
    with open(LOCOMOTION / "features.csv", newline="") as file:
        return {row["name"]: row for row in csv.DictReader(file)}


def check_against_committed(names):
    committed = committed_features()
    robots = [r for r in locomotion.read_robots(str(LOCOMOTION / "robots.jsonl"))
              if r["name"] in names]
    assert len(robots) == len(names)
    # the machine's two cores
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        rows = [row for half in pool.map(locomotion.feature_rows, (robots[0::2], robots[1::2]))
                for row in half]
    assert sorted(row["name"] for row in rows) == sorted(names)
    for row in rows:
        stored = committed[row["name"]]
        assert row["rule"] == stored["rule"], row["name"]
        for key in (*locomotion.FEATURES, "fitness"):
            assert row[key] == pytest.approx(float(stored[key]), abs=2e-6), (row["name"], key)


EVERY_LABEL = ["sine-run00-best-id17", "cpg-run00-best-id32", "sine-run01-best-id31",
               "cpg-run01-best-id31",
               "hand-snake-pitch10-sine", "hand-flippers-cpg"]  # one robot of every rule label


needs_authors_mujoco = pytest.mark.skipif(
    mujoco.__version__ != numeric_platform.AUTHORS_MUJOCO,
    reason=(f"data/locomotion-rules3/features.csv was measured under the authors' MuJoCo "
            f"{numeric_platform.AUTHORS_MUJOCO}, not {mujoco.__version__}"))


@needs_authors_mujoco
def test_labelled_robots_keep_their_features_and_rule_labels():
    """One robot of every rule label, the runs' best among them:
    recomputed = data/locomotion-rules3/features.csv."""
    check_against_committed(EVERY_LABEL)


@pytest.mark.slow
@needs_authors_mujoco
def test_every_labelled_robot_keeps_its_rule_label():
    # (the rest above)
    check_against_committed([name for name in committed_features() if name not in EVERY_LABEL])


def test_top_quarter_keeps_the_movers_at_or_above_the_sources_75th_percentile():
    # 75th percentile: 2.25
    candidates = [(float(f), {"name": f"r{f}"}) for f in (-1, 0, 0, 0, 1, 2, 3, 4)]
    assert [row["name"] for row in locomotion.top_quarter(candidates)] == ["r3", "r4"]
    # a robot that does not move is no mover
    assert locomotion.top_quarter([(0.0, {"name": "still"})] * 4) == []
    assert locomotion.top_quarter([]) == []


@pytest.mark.slow
def test_gathered_movers_replay_their_stored_fitness(one_generation_study,
                                                     experiment, tmp_path, capsys):
    """--gather takes each source's top quarter (a run's individuals; a study's bodies, each by its
    best learned search) and writes rows whose episode is the stored one: the fitness replays
    exactly."""
    folder, _ = one_generation_study
    runs, _ = experiment
    out = tmp_path / "robots.jsonl"
    assert locomotion.main(["--gather", str(runs), str(folder / "direct"), "--out",
                            str(out), "--quiet"]) == 0
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    study = [row for row in rows if row["name"].startswith("onegen-")]
    assert study and len(study) < len(rows)
    for row in rows:
        stored = float(re.search(r"\(fitness (-?[0-9.]+)\)", row["source"]).group(1))
        tree, targets, config = locomotion.robot_inputs(row)
        episode = run_episode(compile_robot(tree, config.terrain, config.physics),
                              targets, config.duration)
        assert round(episode.fitness, 3) == stored and episode.fitness > 0, row["name"]
    for path in run_files(runs):
        store = ResultsStore.open(path)
        fitness = sorted(store.individual(i)["fitness"] for i in store.individual_ids())
        store.close()
        gathered = [row for row in rows
                    if row["name"].startswith(os.path.basename(path)[:-len(".sqlite")])]
        assert 0 < len(gathered) <= sum(f > 0 and f >= np.quantile(fitness, 0.75) for f in fitness)
    episodes = [locomotion.robot_inputs(row)[1].tobytes() for row in rows]
    assert len(set(episodes)) == len(episodes)  # each episode once (a repeated parent's left out)
    # not overwritten
    assert locomotion.main(["--gather", str(runs), "--out", str(runs / os.listdir(runs)[0])]) == 2


def test_orientation_trace_draws_the_cores_top_at_the_edge_it_points_to():
    """Row 4 of a strip: an upright core's top (yellow) runs along the band's top edge; a core
    rolling about its x axis swings it from edge to edge, its magenta (-y) face a quarter turn
    behind."""
    angles = np.linspace(0, 4 * np.pi, 200)  # two turns about the core's x axis
    rolling = np.array([[[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]
                        for a in angles])
    height, yellow, magenta = 21, [230, 200, 40], [230, 30, 230]
    for R, top_rows in ((np.repeat(np.eye(3)[None], 200, axis=0), {0}), (rolling, {0, height - 1})):
        record = locomotion.GaitRecord(10.0, ("core",), R, np.zeros((200, 3)),
                                       np.zeros((200, 1, 3)),
                                       np.zeros((200, 1), dtype=bool), np.zeros((200, 1)))
        band = locomotion.orientation_trace(record, 100, height)
        drawn = {row for row in range(height) if (band[row] == yellow).all(axis=1).any()}
        assert top_rows <= drawn and (len(drawn) == 1) == (len(top_rows) == 1)
        # an upright core's -y face is level: row 10
        assert (band[height // 2] == magenta).all(axis=1).any()


def test_confusion_table_counts_pairs():
    table = locomotion.confusion([("rolling", "rolling"), ("worm", "swimming"), ("worm", "worm")])
    assert "| worm | 0 | 1 | 0 | 1 | 0 | 2 |" in table and "agreement 2/3 = 67%" in table


def test_locomotion_command_line_errors_are_one_line(tmp_path, capsys):
    assert locomotion.main(["--validate", str(tmp_path)]) == 2  # no robots.jsonl
    (tmp_path / "robots.jsonl").write_text((LOCOMOTION / "robots.jsonl").read_text().splitlines()[0]
                                           + "\n")
    (tmp_path / "labels.csv").write_text(
            "name,label,split,notes\nhand-snake-pitch-sine,slithering,tune,\n")
    # a label that is not one of the five
    assert locomotion.main(["--validate", str(tmp_path)]) == 2
    assert locomotion.main(["--features"]) == 2
    short = json.loads((LOCOMOTION / "robots.jsonl").read_text().splitlines()[0])
    (tmp_path / "short.jsonl").write_text(json.dumps({**short, "duration": locomotion.MIN_EPISODE_S
                                                      - 0.2}) + "\n")
    # no label below 5 s
    assert locomotion.main(["--features", str(tmp_path / "short.jsonl"), "--quiet"]) == 2
    errors = capsys.readouterr().err.splitlines()
    assert len(errors) == 4 and all(e.startswith("locomotion.py: error: ") for e in errors)
    assert "slithering" in errors[1]
    assert ("hand-snake-pitch-sine: episodes of 4.8 s are too short" in errors[3]
            and "--duration 5" in errors[3])
    with pytest.raises(SystemExit) as done:
        locomotion.main(["--help"])
    assert done.value.code == 0


def robot_line(kind="tree", **changes) -> str:
    """A robots.jsonl line of data/locomotion-rules3 (the first robot: a body tree; the last: a
    genotype), 5 s long, with `changes`."""
    lines = (LOCOMOTION / "robots.jsonl").read_text().splitlines()
    row = json.loads(lines[0] if kind == "tree" else lines[-1])
    return json.dumps({**row, "duration": locomotion.MIN_EPISODE_S, **changes})


def one_locomotion_error(capsys) -> str:
    """The one line main reported (nothing on stdout), without its `locomotion.py:
    error: ` prefix."""
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and err.startswith("locomotion.py: error: "), err
    return err.removeprefix("locomotion.py: error: ").strip()


BAD_ROBOT_LINES = [  # (line 2 of a robots.jsonl whose line 1 is good, words of the error)
    ("[1, 2]", "not a JSON object"), ("5", "not a JSON object"), ("null", "not a JSON object"),
    ('"s"', "not a JSON object"), ("{", "not valid JSON"), ("NaN", "NaN"),
    (b"\xff\xfe{}", "not UTF-8 text"),
    (robot_line(name="b", tree=[1]), "body tree: body is not a JSON object"),
    (robot_line(name="b", params=[[2, 2, 2]] * 8),
     "params: expected 8 hinges × 3 numbers in [0, 1]"),
    (robot_line(name="b", params=[[None] * 3] * 8), "hinge 0 has [null, null, null]"),
    (robot_line(name="b", params=[0.5, 0.5, 0.5]),
     "params: expected 8 hinges × 3 numbers in [0, 1] (a list of 3 "
                                                 "per hinge), got a list of 3"),
    (robot_line("genotype", name="b", x=[0.5]), "x: expected 6 hinges × 3 numbers in [0, 1]"),
    (robot_line("genotype", name="b", x=[1.5] * 18), "x: expected 6 hinges × 3 numbers in [0, 1]"),
    (robot_line("genotype", name="b", genotype=[1]), "genotype: not a JSON object"),
    (robot_line(name="b", alternating="yes"), "alternating 'yes' is not true or false"),
    (robot_line(name="b", duration="x"), "duration 'x' is not a number"),
    (robot_line(name="b", duration=5.1), "duration must be a positive multiple of 0.2 s"),
    (robot_line(name="b", controller="pid"), "controller 'pid': choose from"),
    (robot_line(name=None), "name None is not a file name"),
    (robot_line(name=""), "name '' is not a file name"),
    (robot_line(name=".."), "name '..' is not a file name"),
    (robot_line(name="../../../escape"), "name '../../../escape' is not a file name"),
    (robot_line(), "name 'hand-snake-pitch-sine' is already on line 1"),
    (json.dumps({"name": "b"}), "no field controller, terrain, duration, tree, params"),
]


@pytest.mark.parametrize("line, words", BAD_ROBOT_LINES,
                         ids=[words for _, words in BAD_ROBOT_LINES])
def test_locomotion_features_refuse_a_bad_robot_line_naming_it(
        tmp_path, capsys, monkeypatch, line, words):
    """Each robots.jsonl row is checked before any robot is simulated: one line naming file, line
    and field."""
    monkeypatch.setattr(locomotion, "record_gait",
                        lambda *args: pytest.fail("simulated before checking"))
    path = tmp_path / "robots.jsonl"
    path.write_bytes(robot_line().encode() + b"\n" + (line if isinstance(line, bytes)
                                                      else line.encode()) + b"\n")
    assert locomotion.main(["--features", str(path), "--quiet"]) == 2
    error = one_locomotion_error(capsys)
    assert (error.startswith(f"{path} line 2: ") and words in error
            and "--duration" not in error), error


def test_locomotion_out_never_overwrites_an_input_or_another_kind_of_file(
        tmp_path, capsys, monkeypatch):
    """--features --out refuses, before any work, the input itself and an existing file that is not
    an earlier --features CSV (a results file, another CSV); a missing folder too. An earlier output
    is replaced."""
    robots = tmp_path / "robots.jsonl"
    robots.write_text(robot_line() + "\n")
    run = tmp_path / "run.sqlite"
    run.write_bytes(b"SQLite format 3\x00" + bytes(range(256)) * 4)  # a results file's first bytes
    other = tmp_path / "other.csv"
    other.write_text("name,label\nx,worm\n")
    with monkeypatch.context() as patched:
        patched.setattr(locomotion, "record_gait",
                        lambda *args: pytest.fail("simulated before refusing"))
        for out, words in ((robots, "is an input of this command"),
                           (run, "is not a CSV of --features"),
                           (other, "is not a CSV of --features"), (tmp_path, "is not a file"),
                           (tmp_path / "no" / "gaits.csv", "no such folder")):
            before = out.read_bytes() if out.is_file() else None
            assert locomotion.main(["--features", str(robots), "--out", str(out), "--quiet"]) == 2
            assert (words in one_locomotion_error(capsys)
                    and (out.read_bytes() if out.is_file() else None) == before)
    gaits = tmp_path / "gaits.csv"
    assert locomotion.main(["--features", str(robots), "--out", str(gaits), "--quiet"]) == 0
    first = gaits.read_text()
    assert first.splitlines()[0] == ",".join(locomotion.FEATURE_COLUMNS)
    # a rerun replaces it
    assert locomotion.main(["--features", str(robots), "--out", str(gaits), "--quiet"]) == 0
    assert gaits.read_text() == first


def test_locomotion_validate_and_strips_refuse_out_and_keep_other_files(
        tmp_path, capsys, monkeypatch):
    """--validate and --strips write fixed paths: --out is refused, and so is an existing
    DIR/features.csv that --validate did not write or a DIR/strips/NAME.png that is not a PNG
    (before any work)."""
    monkeypatch.setattr(locomotion, "record_gait",
                        lambda *args: pytest.fail("simulated before refusing"))
    monkeypatch.setattr(render, "choose_gl_backend",
                        lambda: pytest.fail("rendering before refusing"))
    (tmp_path / "robots.jsonl").write_text(robot_line() + "\n")
    (tmp_path / "labels.csv").write_text(
            "name,label,split,notes\nhand-snake-pitch-sine,worm,tune,\n")
    for mode in ("--validate", "--strips"):
        assert locomotion.main([mode, str(tmp_path), "--out", str(tmp_path / "x.csv")]) == 2
        assert ("--out is for --features" in one_locomotion_error(capsys)
                and not (tmp_path / "x.csv").exists())
    (tmp_path / "features.csv").write_text("my own notes\n")
    assert locomotion.main(["--validate", str(tmp_path), "--quiet"]) == 2
    assert ("features.csv exists and is not a features.csv of --validate"
            in one_locomotion_error(capsys))
    (tmp_path / "strips").mkdir()
    (tmp_path / "strips" / "hand-snake-pitch-sine.png").write_text("my own notes\n")
    assert locomotion.main(["--strips", str(tmp_path), "--quiet"]) == 2
    assert "hand-snake-pitch-sine.png exists and is not a PNG" in one_locomotion_error(capsys)
    assert {p.read_text() for p in (tmp_path / "features.csv",
                                    tmp_path / "strips" / "hand-snake-pitch-sine.png")} \
        == {"my own notes\n"}


def test_strips_refuse_a_name_that_leaves_the_strips_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(render, "choose_gl_backend",
                        lambda: pytest.fail("rendering before refusing"))
    folder = tmp_path / "a" / "b"
    folder.mkdir(parents=True)
    (folder / "robots.jsonl").write_text(robot_line(name="../../../escape") + "\n")
    assert locomotion.main(["--strips", str(folder), "--quiet"]) == 2
    assert "line 1: name '../../../escape' is not a file name" in one_locomotion_error(capsys)
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a", "b", "robots.jsonl"]


@pytest.mark.parametrize("rows, words", [
    ("hand-snake-pitch-sine,worm,banana,\n",
     "line 2: hand-snake-pitch-sine: split 'banana' is not one of tune, "
                                              "held-out"),
    ("hand-snake-pitch-sine,worm,tune,\nhand-snake-pitch-sine,other,held-out,\n",
     "line 3: hand-snake-pitch-sine is labelled already on line 2"),
], ids=["unknown split", "a name twice"])
def test_locomotion_labels_refuse_an_unknown_split_or_a_name_twice(
        tmp_path, capsys, monkeypatch, rows, words):
    monkeypatch.setattr(locomotion, "record_gait",
                        lambda *args: pytest.fail("simulated before checking"))
    (tmp_path / "robots.jsonl").write_text(robot_line() + "\n")
    (tmp_path / "labels.csv").write_text("name,label,split,notes\n" + rows)
    assert locomotion.main(["--validate", str(tmp_path), "--quiet"]) == 2
    assert one_locomotion_error(capsys) == f"{tmp_path / 'labels.csv'} {words}"
    assert not (tmp_path / "features.csv").exists()


def test_strips_without_opengl_is_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch):
    def no_gl():
        raise render.ShowError(render.NO_GL)
    monkeypatch.setattr(render, "choose_gl_backend", no_gl)
    (tmp_path / "robots.jsonl").write_text((LOCOMOTION / "robots.jsonl").read_text().splitlines()[0]
                                           + "\n")
    assert locomotion.main(["--strips", str(tmp_path)]) == 2
    (error,) = capsys.readouterr().err.strip().splitlines()
    assert error == f"locomotion.py: error: {render.NO_GL}" and not (tmp_path / "strips").exists()


def test_strips_render_from_the_command_line_with_mujoco_gl_unset(gl_backend, tmp_path):
    """`python locomotion.py --strips DIR` in a fresh process picks the OpenGL backend itself (as
    --show does), and makes one strip per robot of DIR/robots.jsonl (it used to fail there with a
    traceback)."""
    (tmp_path / "robots.jsonl").write_text((LOCOMOTION / "robots.jsonl").read_text().splitlines()[0]
                                           + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        # with a display MuJoCo's default would do: keep the one that works here
        env["MUJOCO_GL"] = gl_backend
    done = subprocess.run([sys.executable, os.path.join(HERE, "locomotion.py"),
                           "--strips", str(tmp_path)],
                          env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    with open(tmp_path / "strips" / "hand-snake-pitch-sine.png", "rb") as file:
        assert file.read(8) == b"\x89PNG\r\n\x1a\n"


### render.py: stored robots (helpers)

RENDER_SIZE = ["--width", "160", "--height", "120"]


@pytest.fixture(scope="module")
def render_run(tmp_path_factory):
    """A real run small enough for a test: 4 + 2 robots, 4 evaluations of 1 s each."""
    out = tmp_path_factory.mktemp("run")
    assert reproduce.main(["--population", "4", "--offspring", "2", "--generations",
                           "1", "--budget", "4",
                           "--duration", "1.0", "--method", "inherit", "--quiet", "--workers", "1",
                           "--out", str(out)]) == 0
    (path,) = out.glob("*.sqlite")
    return str(path)


@pytest.fixture(scope="module")
def gl_backend():
    """The OpenGL backend render.py picks; skips (saying why) only where none can start."""
    try:
        backend = render.choose_gl_backend()
        with render.open_renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 8, 8):
            pass
    except Exception as error:  # noqa: BLE001 (any failure to make a context means no GL here)
        pytest.skip(f"no OpenGL backend can start (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): "
                    f"{error}. {render.NO_GL}")
    return backend


def show_args(*argv):
    return render.ShowRequest(
            **vars(reproduce.show_parser().parse_args(["--show", *map(str, argv)])))


def stored_fitness_rows(path):
    store = ResultsStore.open(path)
    rows = store.db.execute("SELECT id, fitness FROM individuals ORDER BY id").fetchall()
    individuals = {i: load_individual(store, i) for i, _ in rows}
    store.close()
    return rows, individuals


### render.py: replay = the stored evaluation

@pytest.mark.slow
def test_replay_gives_every_stored_fitness_exactly(render_run):
    rows, individuals = stored_fitness_rows(render_run)
    assert len(rows) == 6 and any(f != 0 for _, f in rows)
    for individual, stored in rows:
        subject = render.stored_subject(render_run, individual, None)
        assert render.evaluate(subject).fitness == stored == subject.stored_fitness, individual
        samples = individuals[individual].samples
        assert samples[evolution.best_own_sample(samples)].kind != "inherited"
    best = render.stored_subject(render_run, None, None)
    assert best.stored_fitness == max(f for _, f in rows)


@pytest.mark.slow
def test_genotype_json_with_its_own_controller_is_the_first_evaluation(render_run, tmp_path):
    """Initial robots spend evaluation 1 on their genotype's own controller: --show GENOTYPE.json
    gives it."""
    _, individuals = stored_fitness_rows(render_run)
    for individual in (i for i in individuals.values() if i.generation == 0):
        path = tmp_path / f"genotype{individual.id}.json"
        path.write_text(to_json(individual.genotype))
        subject = render.load_subject(show_args(path, "--duration", 1.0))
        assert render.evaluate(subject).fitness == individual.samples[0].fitness


@pytest.mark.parametrize("controller, fps", [("sine", 20), ("cpg", 5), ("cpg", 2)])
def test_filmed_poses_are_the_episode_at_its_frame_times(controller, fps):
    subject = (render.load_subject(show_args(DATA / "penguin.json", "--controller", controller,
                                             "--duration", 2.0)))
    every = render.periods_per_frame(fps)
    episode, poses = render.record(subject, every)
    assert len(poses) == 2.0 * fps + 1
    robot = compile_robot(subject.tree, subject.config.terrain, subject.config.physics)
    at_samples = np.array([q[robot.root_qpos] for i, q in enumerate(poses) if (i * every) % 4 == 0])
    step = np.lcm(every, 4) // 4  # trajectory rows (5 Hz) between sample-aligned poses
    # frames are qpos; the trajectory is data.xpos of the core as Revolve2 samples it (after an RK4
    # step, its last stage's kinematics): measured up to 7e-6 m apart; a frame one control period
    # off is ~1e-3 m
    np.testing.assert_allclose(at_samples, episode.trajectory[::step], rtol=0, atol=2e-5)


def test_body_tree_params_random_is_seeded_and_zero_is_still():
    first, again, other = (render.load_subject(show_args(DATA / "penguin.json",
                                                         "--duration", 1.0, "--seed", s))
                           for s in (3, 3, 4))
    assert (np.array_equal(first.targets, again.targets)
            and not np.array_equal(first.targets, other.targets))
    zero = render.load_subject(show_args(DATA / "penguin.json", "--duration", 1.0,
                                         "--params", "zero"))
    # constant targets
    assert zero.targets.shape == (19, 12) and np.ptp(zero.targets, axis=0).max() == 0


### render.py: pictures and files

def test_frame_shows_the_robot_in_the_middle(gl_backend):
    subject = render.load_subject(show_args(DATA / "penguin.json", "--duration", 1.0))
    spawn = compile_robot(subject.tree, subject.config.terrain, subject.config.physics).model.qpos0
    empty_option = mujoco.MjvOption()
    render.struct_array(empty_option.geomgroup)[render.ROBOT_GEOM_GROUP] = 0
    (with_robot,) = render.film(subject, iter([spawn]), 160, 120)
    (empty,) = render.film(subject, iter([spawn]), 160, 120, empty_option)
    assert with_robot.shape == (120, 160, 3) and with_robot.dtype == np.uint8
    differ = np.abs(with_robot.astype(int) - empty.astype(int)).sum(axis=2) > 30  # (120, 160)
    assert differ.mean() > 0.03, f"only {differ.mean():.1%} of the pixels show the robot"
    rows, cols = np.nonzero(differ)
    assert 30 < rows.mean() < 90 and 40 < cols.mean() < 120, "the camera does not follow the robot"


@pytest.mark.slow
def test_show_stored_robot_writes_png_and_video(render_run, gl_backend, tmp_path, capsys):
    assert (reproduce.main(["--show", render_run, "--best", "--out", str(tmp_path),
                            *RENDER_SIZE]) == 0)
    captured = capsys.readouterr()
    out = captured.out
    assert ("differs" not in captured.err and "(identical)" in out
            and f"MUJOCO_GL={gl_backend}" in out)
    (png,) = tmp_path.glob("*.png")
    assert png.read_bytes().startswith(b"\x89PNG") and png.stat().st_size > 1000
    videos = [p for p in tmp_path.iterdir() if p.suffix in (".mp4", ".gif") or p.is_dir()]
    assert len(videos) == 1 and (videos[0].is_dir() or videos[0].stat().st_size > 1000)
    imageio = pytest.importorskip("imageio.v2", reason="the optional extra imageio "
                                  "(requirements-extras.txt) is not installed")
    assert imageio.imread(png).shape == (120, 160, 3)
    if videos[0].suffix == ".mp4":
        assert imageio.get_reader(videos[0]).count_frames() == 21  # 1 s at 20 fps, t = 0 included


def test_png_writer_round_trips_through_an_independent_decoder(tmp_path):
    imageio = pytest.importorskip("imageio.v2", reason="the optional extra imageio "
                                  "(requirements-extras.txt) is not installed")
    image = np.random.default_rng(0).integers(0, 256, size=(7, 5, 3), dtype=np.uint8)
    render.write_png(str(tmp_path / "a.png"), image)
    assert np.array_equal(imageio.imread(tmp_path / "a.png"), image)


@pytest.mark.parametrize("missing, written", [("imageio_ffmpeg", ".gif"), ("imageio", "-frames")])
def test_video_falls_back_visibly_without_an_encoder(missing, written, tmp_path, monkeypatch):
    if missing == "imageio_ffmpeg":
        pytest.importorskip("imageio", reason="the optional extra imageio "
                            "(requirements-extras.txt) is not installed")
    monkeypatch.setitem(sys.modules, missing, None)  # import raises ImportError
    if missing == "imageio":
        monkeypatch.setitem(sys.modules, "imageio.v2", None)
    messages = []
    path, video = render.open_video(str(tmp_path / "v"), 10, messages.append)
    for shade in (0, 128, 255):
        video.append_data(np.full((16, 16, 3), shade, dtype=np.uint8))
    video.close()
    assert (path == str(tmp_path / "v") + written and len(messages) == 1
            and "pip install" in messages[0])
    assert len(os.listdir(path)) == 3 if written == "-frames" else os.path.getsize(path) > 0


### render.py: pictures of bodies at spawn (--pose, --montage, --grid) and their formats

PICTURE_SIZE = (80, 60)  # px per tile: small, fast
TERRAIN_GEOM_GROUP = 0  # MuJoCo's default group: the terrain's geoms


def picture_args(*argv):
    width, height = PICTURE_SIZE
    return show_args(*argv, "--width", width, "--height", height)


def decoded(path):
    """(height, width, 3) uint8 of a PNG, through an independent decoder."""
    imageio = pytest.importorskip("imageio.v2", reason="the optional extra imageio "
                                  "(requirements-extras.txt) is not installed")
    return imageio.imread(path)[:, :, :3]


def chain_tree(bricks: int) -> dict:
    """A core with a straight chain of `bricks` bricks in front: longer than the video camera
    frames."""
    node = {"type": "brick", "rotation": 0.0}
    for _ in range(bricks - 1):
        node = {"type": "brick", "rotation": 0.0, "children": {"front": node}}
    return {"type": "core", "rotation": 0.0, "children": {"front": node}}


def compiled_spawn(subject):
    """The spawn pose: compile_robot's qpos0, where every episode starts."""
    return compile_robot(subject.tree, subject.config.terrain, subject.config.physics).model.qpos0


def robot_pixels(subject, framing: float | None = render.FRAME_MARGIN):
    """(height, width) bool: the robot's pixels in the picture of its spawn pose by the framing
    camera (None: the video's tracking camera), the terrain hidden so that no shadow counts."""
    no_terrain, empty = mujoco.MjvOption(), mujoco.MjvOption()
    render.struct_array(no_terrain.geomgroup)[TERRAIN_GEOM_GROUP] = 0
    render.struct_array(empty.geomgroup)[TERRAIN_GEOM_GROUP] = 0
    render.struct_array(empty.geomgroup)[render.ROBOT_GEOM_GROUP] = 0
    spawn = compiled_spawn(subject)
    (with_robot,) = render.film(subject, iter([spawn]), *PICTURE_SIZE, no_terrain, framing)
    (without,) = render.film(subject, iter([spawn]), *PICTURE_SIZE, empty, framing)
    return np.abs(with_robot.astype(int) - without.astype(int)).sum(axis=2) > 30


def touches_the_edge(pixels) -> bool:
    return bool(pixels[0].any() or pixels[-1].any() or pixels[:, 0].any() or pixels[:, -1].any())


def test_pose_is_the_spawn_pose_framed_whole_and_repeatable(gl_backend, tmp_path, capsys):
    width, height = PICTURE_SIZE
    argv = ["--show", str(DATA / "penguin.json"), "--pose", "--width", str(width),
            "--height", str(height)]
    for out in ("a", "b"):
        assert reproduce.main([*argv, "--out", str(tmp_path / out)]) == 0
    assert "penguin-flat-sine-pose.png" in capsys.readouterr().out
    first, second = (tmp_path / out / "penguin-flat-sine-pose.png" for out in ("a", "b"))
    assert first.read_bytes() == second.read_bytes()
    subject = render.load_subject(picture_args(DATA / "penguin.json"))
    (expected,) = render.film(subject, iter([compiled_spawn(subject)]), width, height,
                              framing=render.FRAME_MARGIN)
    assert np.array_equal(decoded(first), expected)  # the spawn pose, not a frame of the episode
    _, poses = render.record(
            render.load_subject(picture_args(DATA / "penguin.json", "--duration", 1.0)), 20)
    (moved,) = render.film(subject, iter([poses[-1]]), width, height, framing=render.FRAME_MARGIN)
    assert not np.array_equal(moved, expected)  # after 1 s the penguin has moved
    robot = robot_pixels(subject)
    assert robot.mean() > 0.05, f"the robot covers only {robot.mean():.0%} of the picture"


@pytest.mark.parametrize("bricks", [1, 18])
def test_pose_frames_small_and_long_bodies_whole(gl_backend, tmp_path, bricks):
    path = tmp_path / "chain.json"
    path.write_text(json.dumps(chain_tree(bricks)))
    subject = render.load_subject(picture_args(path))
    robot = robot_pixels(subject)
    assert not touches_the_edge(robot), "the picture cuts the body"
    assert extent(robot) > 0.5, "framed, not just inside"
    if bricks == 1:  # the video's camera, at a fixed distance, shows a small body small
        assert extent(robot) > 2 * extent(robot_pixels(subject, framing=None))


def extent(pixels) -> float:
    """The larger of the height and the width of the pixels' bounding box, as a fraction of the
    picture's."""
    rows, cols = np.nonzero(pixels)
    return max(np.ptp(rows) / pixels.shape[0], np.ptp(cols) / pixels.shape[1])


def tile_of(image, corner, band):
    """The image part and the label band of the tile whose top-left corner (x, y) px is `corner`."""
    (x, y), (width, height) = corner, PICTURE_SIZE
    return image[y + band:y + band + height, x:x + width], image[y:y + band, x:x + width]


def check_labelled_tile(image, corner, band, alone, what):
    """The tile is exactly its picture alone (no label covers it) under a band holding dark label
    text."""
    tile, label = tile_of(image, corner, band)
    assert np.abs(tile.astype(int)
                  - alone.astype(int)).max() <= 2, f"the {what} tile is not its picture alone"
    assert (label.min(axis=2) < 100).mean() > 0.02, f"no label above the {what} tile"


def tile_band():
    return render.label_band(["two\nlines"], max(render.LABEL_MIN,
                                                 render.LABEL_HEIGHT * PICTURE_SIZE[1]))


def test_tiles_leave_no_empty_tile_and_centre_a_short_row():
    assert ([render.grid_columns(n) for n in (1, 2, 3, 4, 6, 9, 12, 24, 480)]
            == [1, 2, 3, 2, 3, 3, 4, 6, 24])
    assert render.grid_columns(7) == 3  # no divisor from 3 to 6: a short last row
    images = [np.full((10, 20, 3), k, dtype=np.uint8) for k in range(7)]
    canvas, corners = render.tiles(images, 3, band=5)
    gap = render.TILE_GAP
    assert canvas.shape == (3 * (5 + 10) + 2 * gap, 3 * 20 + 2 * gap, 3)
    assert (corners[:3] == [(0, 0), (20 + gap, 0), (40 + 2 * gap, 0)]
            and corners[6] == (20 + gap, 2 * (15 + gap)))
    for k, (x, y) in enumerate(corners):
        assert ((canvas[y + 5:y + 15, x:x + 20] == k).all()
                and (canvas[y:y + 5, x:x + 20] == 255).all())
    for n in (3, 4, 6, 12):  # the default grid of these counts fills every row
        _, corners = render.tiles(images[:1] * n, render.grid_columns(n))
        assert len({x for x, _ in corners}) * len({y for _, y in corners}) == n


def test_montage_is_the_pose_on_each_terrain_in_four_labelled_tiles(gl_backend, tmp_path):
    pytest.importorskip("matplotlib", reason="the labels need the optional extra 'matplotlib'")
    width, height = PICTURE_SIZE
    gap, band = render.TILE_GAP, render.label_band(
            list(TERRAINS), max(render.LABEL_MIN, render.LABEL_HEIGHT * height))
    subject = render.load_subject(picture_args(DATA / "penguin.json"))
    for columns, shape in ((None, (band + height, 4 * width + 3 * gap)),
                           (2, (2 * (band + height) + gap, 2 * width + gap))):
        flags = ["--columns", columns] if columns else []
        shown = render.picture(picture_args(DATA / "penguin.json", "--montage", "--out",
                                            tmp_path, *flags), log=print)
        image = decoded(shown.path)
        assert image.shape == (*shape, 3) and shown.size == (shape[1], shape[0])
        _, corners = render.tiles([np.zeros((height, width, 3))] * 4, columns or 4, band)
        for k, terrain in enumerate(TERRAINS):
            on_terrain = dataclasses.replace(
                    subject, config=dataclasses.replace(subject.config, terrain=terrain))
            alone = render.pose_image(on_terrain, width, height, render.MONTAGE_MARGIN)
            check_labelled_tile(image, corners[k], band, alone, terrain)
        tiles = [tile_of(image, corner, band)[0] for corner in corners]
        # four terrains
        assert all(not np.array_equal(a, b) for a, b in itertools.combinations(tiles, 2))
    assert extent(robot_pixels(subject, render.MONTAGE_MARGIN)) > 0.5  # the body fills its tile


# docs/analysis.md's --montage example
EXAMPLE_MONTAGE = DATA / "figures" / "penguin-flat-sine-montage.png"
# the MuJoCo and OpenGL backend data/figures/ was rendered with
EXAMPLES_RENDERED_WITH = ("2.3.7", "osmesa")


def png_software(path) -> str | None:
    """The PNG's tEXt "Software" value (matplotlib writes its version there), or None."""
    data, at = pathlib.Path(path).read_bytes(), 8
    while at < len(data):
        (length,), tag = struct.unpack(">I", data[at:at + 4]), data[at + 4:at + 8]
        key, _, value = data[at + 8:at + 8 + length].partition(b"\0")
        if tag == b"tEXt" and key == b"Software":
            return value.decode()
        at += 12 + length
    return None


def test_the_committed_example_montage_is_what_its_documented_command_renders(gl_backend, tmp_path):
    """data/figures/penguin-flat-sine-montage.png, byte for byte, is what docs/analysis.md's
    --montage command renders now (into another folder): it fails when the examples go stale (the
    body rules, the terrains, the camera or the labels changed). Other renderers draw other pixels,
    so it compares only under the MuJoCo, OpenGL backend and matplotlib the example was made with,
    and says so otherwise."""
    matplotlib = pytest.importorskip("matplotlib",
                                     reason="the labels need the optional extra 'matplotlib'")
    made_with = (mujoco.__version__, gl_backend,
                 f"Matplotlib version{matplotlib.__version__}, https://matplotlib.org/")
    if made_with != (*EXAMPLES_RENDERED_WITH, png_software(EXAMPLE_MONTAGE)):
        pytest.skip(f"the examples were rendered with MuJoCo {EXAMPLES_RENDERED_WITH[0]}, "
                    f"MUJOCO_GL={EXAMPLES_RENDERED_WITH[1]} and {png_software(EXAMPLE_MONTAGE)}; "
                    f"here: {made_with}")
    docs = (pathlib.Path(HERE) / "docs" / "analysis.md").read_text()
    spans = re.findall(r"`python (reproduce\.py [^`]+)`", docs)
    (command,) = [span for span in spans if "--montage" in span]
    argv = shlex.split(command)[1:]
    assert argv[:2] == ["--show", "data/penguin.json"], command
    argv[argv.index("--out") + 1] = str(tmp_path)
    shown = render.picture(show_args(DATA / "penguin.json", *argv[2:]), log=print)
    assert pathlib.Path(shown.path).name == EXAMPLE_MONTAGE.name
    assert pathlib.Path(shown.path).read_bytes() == EXAMPLE_MONTAGE.read_bytes(), (
        "data/figures/ is stale: remake its pictures by docs/analysis.md's commands (--out "
        "outside the repository)")


def test_the_committed_examples_were_made_under_the_pinned_rules():
    """data/figures/made-from.json names the tiny run's digest the examples were made under:
    re-pinning the digest (the rules changed) without remaking the examples from a fresh quick run
    fails here."""
    made_from = json.loads((DATA / "figures" / "made-from.json").read_text())
    assert made_from["tiny_run_digest"] == PINNED_DIGESTS[made_from["mujoco"]], (
        "data/figures/ is stale: remake it by docs/analysis.md's commands, then update "
        "made-from.json")
    assert (made_from["mujoco"], made_from["MUJOCO_GL"]) == EXAMPLES_RENDERED_WITH


@pytest.mark.slow
def test_grid_has_one_labelled_tile_per_run_best_in_the_papers_order(
        experiment, gl_backend, tmp_path, capsys):
    pytest.importorskip("matplotlib", reason="the labels need the optional extra 'matplotlib'")
    runs, _ = experiment
    folder = tmp_path / "some"
    folder.mkdir()
    for path in run_files(runs)[:4]:
        shutil.copy(path, folder)
    ResultsStore.create(str(folder / "cpg-flat-none-run00.sqlite"),
                        {"config": config_json(Config())}).close()
    width, height = PICTURE_SIZE
    assert reproduce.main(["--show", str(folder / "*.sqlite"), "--grid", "--width",
                           str(width), "--height",
                           str(height), "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "skipped" in out and "cpg-flat-none-run00" in out and "4 tiles" in out
    image = decoded(tmp_path / "out" / "some-grid.png")
    band = tile_band()
    # 4 runs: 2 x 2
    assert image.shape == (2 * (band + height) + render.TILE_GAP, 2 * width + render.TILE_GAP, 3)
    configs = []
    for path in run_files(runs)[:4]:
        store = ResultsStore.open(path)
        configs.append((Config(**store.config()), path))
        store.close()
    configs.sort(key=lambda c: render.paper_order(c[0]))
    _, corners = render.tiles([np.zeros((height, width, 3))] * 4, 2, band)
    for k, (_, path) in enumerate(configs):
        alone = render.pose_image(render.stored_subject(path, None, None), width, height)
        check_labelled_tile(image, corners[k], band, alone, path)


def test_picture_misuse_is_one_line_and_exit_2(tmp_path, capsys):
    penguin = str(DATA / "penguin.json")
    cases = [[penguin, "--pose", "--montage"], [penguin, "--pose", "--duration", "1"],
             [penguin, "--montage", "--terrain", "hills"], [penguin, "--grid"],
             [penguin, "--grid", "--individual", "1"],
             [penguin, "--montage", "--columns", "0"], [penguin, "--pose", "--columns", "2"],
             [penguin, "--format", "pdf"], [penguin, "--columns", "2"],
             [penguin, "--pose", "--format", "gif"],
             [str(tmp_path / "none-*.sqlite"), "--grid"], [penguin, "--pose", "--width", "0"]]
    for case in cases:
        assert reproduce.main(["--show", *case, "--out", str(tmp_path / "out")]) == 2, case
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("reproduce.py --show: error: "), (case, err)
    # each says what is wrong
    for case, word in (([penguin, "--pose", "--columns", "2"], "--pose is one picture"),
                       ([penguin, "--montage", "--columns", "0"], "at least 1, not 0")):
        assert reproduce.main(["--show", *case, "--out", str(tmp_path / "out")]) == 2
        assert word in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_pdf_picture_without_matplotlib_is_refused_before_rendering(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import raises ImportError
    assert reproduce.main(["--show", str(DATA / "penguin.json"), "--pose", "--format", "pdf",
                           "--out", str(tmp_path / "out")]) == 2
    assert "pip install matplotlib" in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_pose_in_pdf_and_svg(gl_backend, tmp_path):
    pytest.importorskip("matplotlib", reason="the optional extra 'matplotlib' is not installed")
    for format, magic in (("pdf", b"%PDF"), ("svg", b"<?xml")):
        shown = render.picture(picture_args(DATA / "penguin.json", "--pose", "--format",
                                            format, "--out", tmp_path))
        assert (shown.path.endswith(f"-pose.{format}")
                and open(shown.path, "rb").read().startswith(magic))


### render.py: bad input is one line and exit 2

def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    empty_run = str(tmp_path / "empty.sqlite")  # a results file of ours with no individual yet
    ResultsStore.create(empty_run, {"config": config_json(Config())}).close()
    foreign_json = tmp_path / "foreign.json"
    foreign_json.write_text('{"a": 1}')
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    bad_tree = tmp_path / "tree.json"
    bad_tree.write_text('{"type": "core", "children": {"front": {"type": "wheel"}}}')
    cases = [([tmp_path / "missing.sqlite"], "no such file"),
             ([empty_run, "--individual", 999], "has no individual 999"),
             ([empty_run], "holds no individual yet"), ([foreign_json], "neither a genotype"),
             ([text], "not a JSON file"), ([bad_tree], "is a 'wheel'"),
             ([DATA / "penguin_revolve2.xml"], "not a JSON file"),
             ([empty_run, "--terrain", "hills"], "are for JSON files"),
             ([empty_run, "--seed", 5], "--seed are for JSON files"),
             ([DATA / "penguin.json", "--individual", 1], "are for results files"),
             ([DATA / "penguin.json", "--fps", 7], "choose a divisor of 20"),
             ([DATA / "penguin.json", "--params", "own"], "carries no controller parameters"),
             ([DATA / "penguin.json", "--terrain", "moon"], "invalid choice: 'moon'"),
             ([DATA / "penguin.json", "--duration", 0.3], "a positive multiple of 0.2 s"),
             ([DATA / "penguin.json", "--duration", 0], "a positive multiple of 0.2 s")]
    for case, word in cases:
        assert reproduce.main(["--show", *map(str, case), "--out",
                               str(tmp_path / "out")]) == 2, case
        err = capsys.readouterr().err
        assert (err.count("\n") == 1 and err.startswith("reproduce.py --show: error: ")
                and word in err), (case, err)
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_without_mujoco_gl_and_display_a_backend_is_picked_or_named(tmp_path):
    """What a researcher on a headless machine gets with no setup: a working backend, else what to
    install."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL",
                                                             "PYOPENGL_PLATFORM", "DISPLAY",
                                                             "WAYLAND_DISPLAY")}
    shown = subprocess.run([sys.executable, "reproduce.py", "--show", str(DATA / "penguin.json"),
                            "--duration", "0.2",
                            "--out", str(tmp_path), *RENDER_SIZE], cwd=DATA.parent, env=env,
                           capture_output=True, text=True, timeout=300)
    if shown.returncode == 2:
        assert shown.stderr.strip() == f"reproduce.py --show: error: {render.NO_GL}"
        pytest.skip(f"no OpenGL backend can start here: {render.NO_GL}")
    assert shown.returncode == 0, shown.stderr
    assert (any(f"MUJOCO_GL={b})" in shown.stdout for b in render.GL_BACKENDS)
            and list(tmp_path.glob("*.png")))


def test_show_names_the_input_a_picture_or_a_replay_takes(tmp_path, capsys):
    onegen = str(DATA / "one-generation" / "sine-flat-exact-10s-seed0.onegen.sqlite")
    cases = [([str(DATA / "penguin.json"), "--grid"], ("--grid takes results files",
                                                       "--pose or --montage")),
             ([onegen, "--best"],
              ("a one-generation study file of this package, not a results file",
               "--show takes a run's results file", "analysis.py reads")),
             ([str(DATA / "one-generation"), "--grid"], ("--grid takes results files: none in",))]
    for argv, words in cases:
        assert reproduce.main(["--show", *argv, "--out", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and all(w in err for w in words), err
    assert not (tmp_path / "out").exists()


### bench.py: fast physics mode, the fidelity study and bench.py's command line

def test_fast_physics_stays_out_of_the_experiment():
    assert "fast" not in PHYSICS  # it misses the bar (README): --physics fast is refused
    with pytest.raises(ValueError, match="--physics"):
        Config(physics="fast")
    with pytest.raises(TypeError):  # no module can add a setting at run time
        PHYSICS["fast"] = PHYSICS["paper"]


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
    assert (same_order["wall_ratio"] == pytest.approx(4.0)
            and same_order["cpu_ratio"] == pytest.approx(4.0))
    assert same_order["bodies"] == 3 and same_order["episodes"] == 6 and same_order["passes"]
    reversed_order = episode_summary(_rows("hills", paper, paper[::-1]))["hills"]
    assert reversed_order["spearman"] == pytest.approx(-1.0) and not reversed_order["passes"]
    failing = episode_summary(_rows("steps", paper, [None, 0.0, 0.3, 0.4, 0.5, 0.6]))["steps"]
    assert failing["failed_paper"] == 0 and failing["failed_fast"] == pytest.approx(1 / 6)
    assert failing["zeroed_fast"] == pytest.approx(1 / 6) and not failing["passes"]
    assert (failing["zero_flips"] == pytest.approx(2 / 6) and failing["spearman_scored"]
            == pytest.approx(1.0))
    assert same_order["spearman_sine"] == same_order["spearman_cpg"] == pytest.approx(1.0)
    slow = episode_summary(_rows("rugged", paper, paper, wall=(1.0, 0.5)))["rugged"]
    assert slow["spearman"] == pytest.approx(1.0) and not slow["passes"]  # only 2× faster


PHYSICS_STUDY = [str(DATA / "physics-study" / f"bodies-{bodies}.csv")
                 for bodies in ("000-099", "100-199")]


def test_physics_study_figures_recompute_from_the_committed_rows(capsys):
    episodes = [row for path in PHYSICS_STUDY for row in read_rows(path)]
    summary = episode_summary(episodes)
    # README, Physics settings
    quoted = {"flat": 0.898, "hills": 0.881, "steps": 0.899, "rugged": 0.807}
    assert {t: round(f["spearman"], 3) for t, f in summary.items()} == quoted
    assert all(f["episodes"] == 985 and not f["passes"] for f in summary.values())
    assert bench.main(["physics", "--from", *PHYSICS_STUDY]) == 0
    printed = capsys.readouterr().out
    assert "learning, 19 bodies" in printed and printed.count("FAIL") == 4


def test_physics_from_the_documented_glob_takes_both_kinds_of_file_and_says_which(capsys):
    # what the shell makes of *.csv
    files = sorted(str(p) for p in (DATA / "physics-study").glob("*.csv"))
    assert any(f.endswith("-learning.csv") for f in files)
    assert bench.main(["physics", "--from", *files]) == 0
    out = capsys.readouterr().out
    episodes, learning = out.splitlines()[0].split("; ")
    assert (episodes.startswith("episode rows: ") and episodes.count(".csv") == 2
            and "-learning" not in episodes)
    assert (learning
            == f"learning rows: {DATA / 'physics-study' / 'bodies-000-099-learning.csv'} (20 rows)")
    # read once, as with the two episode files
    assert "learning, 19 bodies" in out and out.count("FAIL") == 4
    for bad, word in ((str(DATA / "penguin.json"), "neither episode rows"),
                      (files[0] + ".missing", "No such file"),
                      (str(DATA / "physics-study" / "bodies-000-099-learning.csv"),
                       "no episode rows"),
                      (str(DATA / "one-generation" / "sine-flat-exact-10s-seed0.onegen.sqlite"),
                       "not a CSV")):
        assert bench.main(["physics", "--from", bad]) == 2
        err = capsys.readouterr().err
        assert (err.count("\n") == 1 and err.startswith("bench.py physics: error: ")
                and word in err), err


def test_bench_without_a_benchmark_lists_them_with_their_times_and_runs_nothing(
        monkeypatch, capsys):
    for work in ("bench_sim", "bench_gp", "bench_experiment", "bench_grid",
                 "episode_summary", "bench_bodies"):
        monkeypatch.setattr(bench, work,
                            lambda *args, **kwargs: pytest.fail("the listing ran a benchmark"))
    assert bench.main([]) == 0
    lines = capsys.readouterr().out.splitlines()
    for name in bench.BENCHMARKS:
        (line,) = [line for line in lines if line.split()[:1] == [name]]
        assert re.search(r"\d+ (s|min|h)\b", line), line  # a measured duration beside each
    assert any(line.split()[:1] == ["all"] for line in lines)


@pytest.mark.parametrize("name", ["sim", "gp", "experiment", "grid", "physics", "all"])
def test_benchmark_help_prints_its_flags_and_runs_nothing(name, monkeypatch, capsys):
    for work in ("bench_sim", "bench_gp", "bench_experiment", "bench_grid", "episode_summary"):
        monkeypatch.setattr(bench, work, lambda *args, **kwargs: pytest.fail(f"--help ran {name}"))
    try:
        code = bench.main([name, "--help"])
    except SystemExit as done:
        code = done.code
    assert code == 0 and "usage: python bench.py" in capsys.readouterr().out
    assert bench.main([name, "--no-such-flag"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and ("--no-such-flag" in err or "required: --from" in err), err


def _physics_rows_with(line: int, column: str, value: str) -> str:
    """The header and first 6 episode rows of the committed study, `column` of CSV line `line` set
    to `value`."""
    with open(PHYSICS_STUDY[0], newline="") as handle:
        rows = list(csv.reader(handle))[:7]
    rows[line - 1][rows[0].index(column)] = value
    return "".join(",".join(row) + "\r\n" for row in rows)


# what a study file may hold that the figures cannot use: (its text, words of the one line)
BAD_PHYSICS_ROWS = {
    "truncated last row": (_physics_rows_with(7, "terrain", "flat")[:-40],
                           ["line 7", "13 fields", "cut short"]),
    "non-numeric fitness": (_physics_rows_with(3, "fitness", "abc"),
                            ["line 3", "fitness 'abc' is not a number"]),
    "two extra fields": (_physics_rows_with(4, "cpu_s", "1.5,x,y"),
                         ["line 4", "16 fields, its header has 14"]),
    "zero time": (_physics_rows_with(3, "wall_s", "0"), ["line 3",
                                                         "wall_s '0' is not a positive number"]),
    "flag neither True nor False": (_physics_rows_with(5, "failed", "maybe"),
                                    ["line 5", "failed 'maybe'"]),
}


@pytest.mark.parametrize("case", BAD_PHYSICS_ROWS)
def test_bench_physics_refuses_unusable_rows_naming_file_and_line_and_keeps_the_file(
        case, tmp_path, capsys):
    text, words = BAD_PHYSICS_ROWS[case]
    path = tmp_path / "bodies.csv"
    path.write_bytes(text.encode())
    assert bench.main(["physics", "--from", str(path)]) == 2
    assert_one_line(capsys.readouterr().err, f"bench.py physics: error: {path} line ", *words)
    assert path.read_bytes() == text.encode()  # the stored rows are left as they were


@pytest.mark.parametrize("argv, words", [
    (["bodies", "--seed", "-1"], ["--seed must be in 0..9223372036854775807, not -1"]),
    (["bodies", "--seed", str(evolution.MAX_SEED + 1)], ["--seed must be in 0.."]),
    (["bodies", "--bodies", str(evolution.MAX_POPULATION + 1)],
     [f"--bodies must be in 1..{evolution.MAX_POPULATION}"]),
    (["bodies", "--pool", str(evolution.MAX_POPULATION + 1)],
     [f"--pool must be in 1..{evolution.MAX_POPULATION}"]),
    (["bodies", "--generations", str(evolution.MAX_GENERATIONS + 1)],
     ["--generations must be in 1.."]),
    (["grid", "--workers", "5000", "--runs", "1"],
     [f"--workers must be in 1..{execution.MAX_WORKERS}, not 5000"]),
    (["grid", "--runs", str(evolution.MAX_RUNS + 1)],
     [f"--runs must be in 1..{evolution.MAX_RUNS}"]),
    (["sim", "--duration", "1e9"], ["--duration", f"up to {evolution.MAX_DURATION:g} s"]),
    # a multiple of 0.2
    (["sim", "--duration", str(evolution.MAX_DURATION + 0.2)], ["--duration", "not 3600.2"]),
])
def test_bench_flags_out_of_reproduces_bounds_give_one_line_before_any_work(
        argv, words, monkeypatch, capsys):
    for work in ("bench_sim", "bench_gp", "bench_experiment", "bench_grid",
                 "bench_bodies", "bench_platform"):
        monkeypatch.setattr(bench, work, lambda *args, **kwargs: pytest.fail(f"{argv} ran {work}"))
    assert bench.main(argv) == 2
    assert_one_line(capsys.readouterr().err, f"bench.py {argv[0]}: error: ", *words)


def test_bench_flags_at_reproduces_bounds_are_taken(monkeypatch):
    ran = []
    for work in ("bench_sim", "bench_grid", "bench_bodies"):
        monkeypatch.setattr(bench, work, lambda *args, work=work: ran.append((work, args)))
    top = {"--bodies": evolution.MAX_POPULATION, "--pool": evolution.MAX_POPULATION,
           "--generations": evolution.MAX_GENERATIONS, "--seed": evolution.MAX_SEED}
    for argv in (["sim", "--duration", f"{evolution.MAX_DURATION:g}"], ["bodies", "--seed", "0"],
                 ["grid", "--workers", str(execution.MAX_WORKERS), "--runs",
                  str(evolution.MAX_RUNS)],
                 ["bodies", *(str(word) for flag_value in top.items() for word in flag_value)]):
        assert bench.main(argv) == 0, argv
    assert ran == [("bench_sim", (5, evolution.MAX_DURATION)), ("bench_bodies", (500, 50, 20, 0)),
                   ("bench_grid", (evolution.MAX_RUNS, 6, 3, 2, 6, 1.0, execution.MAX_WORKERS, 3)),
                   ("bench_bodies", tuple(top.values()))]


### reproduce.py: bad input is one line, exit 2, nothing made; the bounds in --help

@pytest.mark.parametrize("flags, message", [
    (["--terrain", "moon"], "moon"),
    (["--method", "inherit,copy"], "copy"),
    # refused before the first run, not after
    (["--method", "none,inherit,none"], "names none twice"),
    (["--controller", "sine,sine"], "names sine twice"),
    (["--terrain", ""], "choose from"),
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
    result = subprocess.run([sys.executable, os.path.join(HERE, "reproduce.py"), *flags,
                             "--out", str(tmp_path)],
                            capture_output=True, text=True, cwd=HERE)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and message in result.stderr
    assert "Traceback" not in result.stderr
    assert not os.listdir(tmp_path)


def test_an_empty_or_file_out_is_refused_before_any_work(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # where the default --out would go
    file = tmp_path / "file"
    file.write_text("kept")
    pilot = str(DATA / "one-generation")
    for main, argv in ((reproduce.main, ["--out", ""]), (reproduce.main, ["--out", str(file)]),
                       (reproduce.main, ["--study", "one-generation", "--out", ""]),
                       (analysis.main, [pilot, "--out", ""]),
                       (analysis.main, [pilot, "--out", str(file)])):
        assert main(argv) == 2, argv
        assert_one_line(capsys.readouterr().err, "--out")
    assert file.read_text() == "kept" and os.listdir(tmp_path) == ["file"]


def test_a_folder_in_place_of_a_results_file_is_named_as_such(tmp_path, capsys):
    (tmp_path / "sine-flat-none-run00.sqlite").mkdir()
    for resume in ([], ["--resume"]):
        assert reproduce.main([*TINY, "--method", "none", "--out", str(tmp_path), *resume]) == 2
        assert_one_line(capsys.readouterr().err,
                        "sine-flat-none-run00.sqlite: a folder, not a results file")
    assert os.listdir(tmp_path) == ["sine-flat-none-run00.sqlite"]


OUT_OF_RANGE = [
    (["--seed", "-1"], "seed"), (["--seed", str(2**63)], "seed"),
    (["--duration", "3600.2"], "duration"),
    (["--population", "100001"], "population"), (["--offspring", "0"], "offspring"),
    (["--budget", "2001"], "budget"), (["--generations", "100001"], "generations"),
    (["--run", "-1"], "run"), (["--runs", "10001"], "runs"), (["--workers", "0"], "workers"),
    (["--workers", "1025"], "workers"),
    (["--tournament", "0"], "tournament"), (["--scheduler", "localhost"], "tcp://HOST:PORT"),
    (["--scheduler", "tcp://10.0.0.1:99999"], "PORT"),
    (["--scheduler", "inproc://x"], "tcp://HOST:PORT"),
]


@pytest.mark.parametrize("flags, word", OUT_OF_RANGE)
def test_out_of_range_values_are_refused_before_anything_is_made(flags, word, tmp_path, capsys):
    stored = tmp_path / RUN_NAME.format("none")
    stored.write_bytes(b"somebody's results")
    before = snapshot(tmp_path)
    assert reproduce.main([*TINY, "--method", "none", "--out", str(tmp_path),
                           "--resume", *flags]) == 2
    assert_one_line(capsys.readouterr().err, word)
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("argv, word", [
    (["--study", "learning-delta", "--random", "0"], "random"),
    (["--study", "learning-delta", "--random", "2001"],
      "random"),
    (["--study", "longer-budget", "--iterations", "2001"], "iterations"),
    (["--study", "learning-delta", "--workers", "0"], "workers"),
    (["--show", str(DATA / "penguin.json"), "--seed", "-1"], "seed"),
    (["--show", str(DATA / "penguin.json"), "--width", "5000"], "width"),
    (["--show", str(DATA / "penguin.json"), "--duration", "3600.2"], "duration"),
])
def test_out_of_range_study_and_show_flags(argv, word, tmp_path, capsys):
    run = tmp_path / "runs"
    run.mkdir()
    ResultsStore.create(str(run / RUN_NAME.format("none")),
                        {"config": config_json(Config())}).close()
    before = snapshot(tmp_path)
    flags = ["--from", str(run)] if argv[0] == "--study" else ["--out", str(tmp_path / "show")]
    assert reproduce.main([*argv, *flags]) == 2
    assert_one_line(capsys.readouterr().err, word)
    assert snapshot(tmp_path) == before


def test_help_states_the_bounds():
    text = " ".join(reproduce.parser().format_help().split())
    for bound in ("0..2**63-1", f"1..{evolution.MAX_POPULATION}", f"1..{evolution.MAX_BUDGET}",
                  f"0..{evolution.MAX_GENERATIONS}", f"up to {evolution.MAX_DURATION:g}",
                  f"1..{execution.MAX_WORKERS}", "tcp://HOST:PORT"):
        assert bound in text, bound


def test_budget_below_the_reevaluations_names_the_flags_that_fix_it(tmp_path, capsys):
    assert reproduce.main(["--budget", "4", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert (err.count("\n") == 1 and "--reevaluated 5" in err
            and "reevaluate is among the methods" in err)
    assert "leave reevaluate out of --method" in err and not os.listdir(tmp_path)
    assert reproduce.main(["--study", "one-generation", "--budget", "4", "--out",
                           str(tmp_path)]) == 2
    err = capsys.readouterr().err  # the study learns under reevaluate too, and has no --reevaluated
    assert err.count("\n") == 1 and "use --budget 5 or more" in err and not os.listdir(tmp_path)


def test_help_lists_every_study_and_usage_lines_name_the_mode_once(capsys):
    text = reproduce.parser().format_help()
    assert all(name in text for name in (*studies.STUDIES, studies.ONE_GENERATION))
    for parser, mode in ((reproduce.study_parser(), "--study"),
                         (reproduce.show_parser(), "--show")):
        usage = " ".join(parser.format_usage().split())
        assert (usage.startswith(f"usage: python reproduce.py [-h] {mode} ")
                and usage.count(f"{mode} ") == 1), usage


### command.py: Ctrl-C while the program is still importing

@pytest.mark.parametrize("program", ["reproduce.py", "analysis.py", "bench.py", "locomotion.py"])
def test_ctrl_c_while_the_program_is_still_importing_gives_one_line_and_130(program, tmp_path):
    process = subprocess.Popen([sys.executable, "-X", "importtime", os.path.join(HERE, program),
                                "--help"],
                               cwd=tmp_path, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    lines = []
    for line in process.stderr:  # -X importtime: a line as each module has loaded
        lines.append(line)
        if re.search(r"\|\s+numpy$", line):  # numpy is in; scipy and MuJoCo are still loading
            process.send_signal(signal.SIGINT)
            break
    _, rest = process.communicate(timeout=60)
    err = "".join(line for line in lines + rest.splitlines(keepends=True)
                  if not line.startswith("import time:"))
    assert process.returncode == 130
    assert_one_line(err, f"{program}: stopped by Ctrl-C while starting")
    assert not os.listdir(tmp_path)


### command.py: every documented command runs (README's and docs' commands, every --help text)

# The commands run in document order in one fresh folder (the repository's data/ copied into it), in
# this process, as a user working through them would, with these substitutions (DOCUMENTED_TINY):
# - runs: --population 2 --offspring 1 --generations 1 --budget 1 --reevaluated 1 --workers 1
#   --quiet, --runs N becomes --runs 1, --controller all and --terrain all their first value (sine,
#   flat); runs of the paper preset also get --duration 0.2 (the quick preset keeps its 6 s, long
#   enough for gait labels); a command that makes runs (no --resume) finds none of its files there
#   yet, as the first command of its kind would;
# - figures: --dpi 50;
# - studies: learning-delta --random 1 (the tiny budget), longer-budget --robots 1 --iterations 2,
#   one-generation --pool 2 --offspring 1 --budget 5 (its least: reevaluate re-runs 5) --duration
#   0.2; --workers 1 --quiet;
# - --show: --width 64 --height 48, a video also --duration 0.2 --fps 5; --individual N becomes 2
#   (the tiny runs' last robot);
# - benchmarks: the flags of TINY_BENCHMARKS; `all` runs sim, gp and experiment so;
# - figures: analysis.py --power N becomes --power 2;
# - placeholders: RUNS -> runs/quick, FILE and RESULTS.sqlite -> a run of it, DIR (also as
#   DIR/...) -> the one-generation study's default folder, runs/one-generation (an output folder
#   elsewhere), M -> 2, genotype.json -> a genotype written by genotype.to_json, `...` -> the rest
#   of the previous command of the same program, cluster/NODE/ -> a copy of runs/paper;
#   data/locomotion holds its first robot;
# - not run: pip, pytest (this suite), Dask clusters (--scheduler, dask:
#   test_dask_cluster_gives_identical_results), and, on a machine without OpenGL, --show and
#   --strips.
# Every command must exit with 0 (or print its --help): a traceback or a refusal fails the test.
DOCUMENTED_TINY = {
    "run": ["--population", "2", "--offspring", "1", "--generations", "1", "--budget", "1",
            "--reevaluated", "1", "--workers", "1", "--quiet"],
    "paper": ["--duration", "0.2"],
    "learning-delta": ["--random", "1"], "longer-budget": ["--robots", "1", "--iterations", "2"],
    # 5: reevaluated
    "one-generation": ["--pool", "2", "--offspring", "1", "--budget", "5", "--duration", "0.2"],
    "study": ["--workers", "1", "--quiet"],
    "picture": ["--width", "64", "--height", "48"], "video": ["--duration", "0.2", "--fps", "5"],
    "figures": ["--dpi", "50"], "power": "2",
}
# what `all` becomes in a tiny run
CONTROLLERS_TINY, TERRAINS_TINY = evolution.CONTROLLERS[0], TERRAINS[0]
TINY_BENCHMARKS = {
    "sim": ["--repeats", "1", "--duration", "0.2"],
    # (a): test_exact_reaches_bayes_opt_204s_ucb
    "gp": ["--timed", "0", "--seeds", "1", "--functions", "branin", "--per-cell", "0"],
    "experiment": ["--offspring", "1", "--budget", "1", "--duration", "0.2"],
    "grid": ["--runs", "1", "--population", "2", "--offspring", "1", "--generations",
             "1", "--budget", "1", "--duration", "0.2", "--workers", "1", "--repeats", "1"],
    "physics": [],
    "bodies": ["--bodies", "5", "--pool", "3", "--generations", "2"],
    "platform": ["--repeats", "1"],
}
PLACEHOLDERS = {"RUNS": "runs/quick", "FILE": "runs/quick/sine-flat-none-run00.sqlite",
                "RESULTS.sqlite": "runs/quick/sine-flat-none-run00.sqlite",
                "DIR": "runs/one-generation", "M": "2"}
CLUSTER = "cluster/node0"  # a copy of runs/paper, as fetched from a cluster
SHELL_RECORDER = ("python() { printf '%s\\0' \"$@\" >> \"$RECORD\"; printf '\\1' >> \"$RECORD\"; "
                  "}; pip() { :; }\n")


def shell_words(script: str, env: dict | None = None) -> list[list[str]]:
    """The arguments of each `python` call of a shell text, as bash expands them (globs, quotes,
    variables), in the current folder; nothing else of the text runs (pip is a no-op)."""
    with tempfile.TemporaryDirectory() as folder:
        record = os.path.join(folder, "calls")
        open(record, "wb").close()
        done = subprocess.run(["bash", "-c", SHELL_RECORDER + script],
                              capture_output=True, text=True,
                              env={**os.environ, **(env or {}), "RECORD": record})
        assert done.returncode == 0, (script, done.stderr)
        with open(record, "rb") as file:
            recorded = file.read().decode()
    return [call.split("\0")[:-1] for call in recorded.split("\1")[:-1]]


def readme_texts() -> list[tuple[str, str, bool]]:
    """(where, shell text, whole script) of README.md and then docs/*.md (documents()): each line of
    their code blocks (a block that is a script, #!, whole; a ```text block is prose, skipped) and
    each `python ...` code span outside them, in document order."""
    texts = []
    for document in documents():
        name, block, prose = document.relative_to(HERE).as_posix(), None, False
        for number, line in enumerate(document.read_text().splitlines(), 1):
            if line.startswith("```"):
                if block is not None and block and block[0][1].startswith("#!"):
                    texts.append((f"{name}:{block[0][0]}", "\n".join(text for _, text in block),
                                  True))
                elif block is not None and not prose:
                    texts += [(f"{name}:{n}", text, False) for n, text in block if text.strip()]
                block, prose = ((None, False) if block is not None
                                else ([], line.strip() == "```text"))
            elif block is not None:
                block.append((number, line))
            else:
                texts += [(f"{name}:{number}", span, False)
                          for span in re.findall(r"`(python [^`]+)`", line)]
    return texts


def help_texts() -> list[tuple[str, str, bool]]:
    """(where, shell text, False) of every `python ...` line of every --help text, in a fixed
    order."""
    commands = [(reproduce.main, ["--help"]), (reproduce.main,
                                               ["--study", "learning-delta", "--help"]),
                (reproduce.main, ["--show", "FILE", "--help"]), (analysis.main, ["--help"]),
                (bench.main, ["--help"]), *((bench.main, [name, "--help"])
                                            for name in bench.BENCHMARKS),
                (locomotion.main, ["--help"])]
    texts = []
    for main, argv in commands:
        out = io.StringIO()
        # argparse's --help exits
        with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
            assert main(argv) == 0  # (--show's help is printed by show_main, which returns)
        where = f"{main.__module__}.py {' '.join(argv)}"
        texts += [(where, line.strip(), False) for line in out.getvalue().splitlines()
                  if line.strip().startswith("python ")]
    return texts


def placeholder(word: str) -> str:
    """A word of a documented command with its placeholder (PLACEHOLDERS; DIR also as DIR/...)
    filled in."""
    head, slash, tail = word.partition("/")
    return PLACEHOLDERS.get(word) or (PLACEHOLDERS[head] + slash + tail if slash
                                      and head in PLACEHOLDERS else word)


def documented_commands() -> list[tuple[str, list[str]]]:
    """(where, argv after `python`) of every documented command, `...` and placeholders resolved, in
    order; (where, None) for a text skipped because it needs a Dask cluster."""
    commands, previous = [], {}
    for where, text, script in readme_texts() + help_texts():
        if not script and ("--scheduler" in text or re.search(r"\bdask\b", text)):
            commands.append((where, None))
            continue
        for argv in shell_words(text, {"SLURM_ARRAY_TASK_ID": "0", "SLURM_CPUS_PER_TASK": "1"}):
            if "..." in argv:
                before = argv[:argv.index("...")]
                earlier = previous[argv[0]]
                assert earlier[:len(before)] == before, (f"{where}: '...' does not continue "
                                                         f"{earlier}")
                argv = before + earlier[len(before):] + argv[argv.index("...") + 1:]
            previous[argv[0]] = argv
            commands.append((where, [placeholder(word) for word in argv]))
    return commands


def tiny_commands(argv: list[str]) -> list[tuple[str, list[str]]] | str:
    """[(program, its arguments at tiny sizes)] by the rules above (bench.py all: its three
    benchmarks), or why the command is not run."""
    program, args = argv[0], list(argv[1:])
    if program == "-m":
        return "the test suite itself"
    if program == "-c" or "--help" in args or "-h" in args:
        return [(program, args)]
    if program == "reproduce.py" and "--study" in args:
        return [(program, args + DOCUMENTED_TINY[args[args.index("--study") + 1]]
                 + DOCUMENTED_TINY["study"])]
    if program == "reproduce.py" and "--show" in args:
        if "--individual" in args:
            args[args.index("--individual") + 1] = "2"
        picture = any(flag in args for flag in ("--pose", "--montage", "--grid"))
        return [(program,
                 args + DOCUMENTED_TINY["picture"] + ([] if picture else DOCUMENTED_TINY["video"]))]
    if program == "reproduce.py":
        for flag, tiny in (("--runs", "1"), ("--controller", CONTROLLERS_TINY),
                           ("--terrain", TERRAINS_TINY)):
            if flag in args and (flag == "--runs" or args[args.index(flag) + 1] == "all"):
                args[args.index(flag) + 1] = tiny
        paper = "--preset" in args and args[args.index("--preset") + 1] == "paper"
        return ([(program, args + DOCUMENTED_TINY["run"] + (DOCUMENTED_TINY["paper"]
                                                            if paper else []))])
    if program == "bench.py":
        if not args:
            return [(program, [])]  # the listing: runs nothing
        name = args[0] if not args[0].startswith("-") else "all"
        if name == "all":
            return [(program, [benchmark, *TINY_BENCHMARKS[benchmark]]) for benchmark in bench.ALL]
        return [(program, args + TINY_BENCHMARKS[name])]
    if program == "analysis.py":
        if "--power" in args:
            args[args.index("--power") + 1] = DOCUMENTED_TINY["power"]
        return [(program, args + (DOCUMENTED_TINY["figures"] if "--plots" in args else []))]
    if program == "locomotion.py":
        return [(program, args)]
    raise AssertionError(f"a documented command of an unknown program: python {' '.join(argv)}")


def run_documented(program: str, args: list[str]) -> int:
    """One documented command in this process (-c in a subprocess): its exit code (0 for a
    --help)."""
    if program == "-c":
        return subprocess.run([sys.executable, "-c", *args], env={**os.environ, "PYTHONPATH": HERE},
                              capture_output=True).returncode
    if program == "reproduce.py" and not {"--study", "--show", "--resume", "--help"} & set(args):
        namespace = reproduce.parser().parse_args(args)  # its runs' files are not there yet
        out = namespace.out or os.path.join("runs", namespace.preset)
        for config in reproduce.grid(namespace):
            path = reproduce.results_path(out, config)
            for stale in (path, database.study_path(path)):
                if os.path.exists(stale):
                    os.remove(stale)
    if any(word.startswith("cluster/") for word in args) and not os.path.exists(CLUSTER):
        os.makedirs(CLUSTER)
        for path in glob.glob("runs/paper/*.sqlite"):
            shutil.copy(path, CLUSTER)
    main = {"reproduce.py": reproduce.main, "analysis.py": analysis.main, "bench.py": bench.main,
            "locomotion.py": locomotion.main}[program]
    try:
        return main(args)
    except SystemExit as done:  # --help
        return done.code


def opengl_available() -> bool:
    try:
        render.choose_gl_backend()
        with render.open_renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 8, 8):
            return True
    except Exception:  # noqa: BLE001 (any failure to make a context means no GL here)
        return False


def test_documented_commands_are_found():
    """The collection itself: README's, docs/*.md's and the --help texts' commands, placeholders
    and `...` resolved."""
    commands = documented_commands()
    argvs = [" ".join(argv) for _, argv in commands if argv]
    assert ("reproduce.py --preset paper --controller all --terrain all --method all --runs 20 "
            "--resume" in argvs)
    assert ("reproduce.py --preset paper --controller sine --terrain flat --method none --run 0 "
            "--workers 1 --out runs/paper --resume" in argvs)  # the SLURM script's first array task
    assert "analysis.py runs/quick --out runs/one-generation --locomotion" in argvs
    assert sum(argv is None for _, argv in commands) >= 3  # the Dask lines
    assert len(argvs) >= 50 and all(tiny_commands(argv) for _, argv in commands if argv)


@pytest.mark.slow
def test_every_documented_command_runs_at_tiny_sizes(tmp_path, monkeypatch, capsys):
    pytest.importorskip("matplotlib", reason="--plots needs the optional extra 'matplotlib'")
    shutil.copytree(DATA, tmp_path / "data")
    robots = (DATA / "locomotion" / "robots.jsonl").read_text().splitlines()[:1]
    (tmp_path / "data" / "locomotion" / "robots.jsonl").write_text("\n".join(robots) + "\n")
    names = {json.loads(robot)["name"] for robot in robots}
    labels = (DATA / "locomotion" / "labels.csv").read_text().splitlines()
    (tmp_path / "data" / "locomotion" / "labels.csv").write_text(
        "\n".join([labels[0], *(row for row in labels[1:] if row.split(",")[0] in names)]) + "\n")
    (tmp_path / "genotype.json").write_text(to_json(random_genotype(np.random.default_rng(0))))
    monkeypatch.chdir(tmp_path)
    # that they run is the point, not their statistics: fewer simulated studies and bootstrap
    # resamples
    monkeypatch.setattr(analysis, "POWER_RESAMPLES", 50)
    monkeypatch.setattr(analysis, "BOOTSTRAP_RESAMPLES", 200)
    gl = opengl_available()
    failures, ran, skipped, seen = [], [], [], set()
    for where, argv in documented_commands():
        commands = tiny_commands(argv) if argv else "needs a Dask cluster"
        if isinstance(commands, str):
            skipped.append(f"{where}: {commands}")
            continue
        for program, args in commands:
            if not gl and ("--show" in args or "--strips" in args):
                skipped.append(f"{where}: no OpenGL here")
                continue
            if (program, *args) in seen:
                continue
            seen.add((program, *args))
            started = time.perf_counter()
            try:
                code = run_documented(program, args)
            except Exception as error:  # noqa: BLE001 (a crash: reported with the command)
                code = f"{type(error).__name__}: {error}"
            ran.append(f"{time.perf_counter() - started:5.1f} s  python {program} {' '.join(args)}")
            if code != 0:
                failures.append(f"{where}: python {program} {' '.join(args)} -> {code}")
    report = "\n".join(ran + [f"skipped {line}" for line in skipped])
    capsys.readouterr()
    print(report)
    assert not failures, "documented commands that failed:\n" + "\n".join(failures) + "\n" + \
        capsys.readouterr().err
    assert len(ran) >= 40, report
