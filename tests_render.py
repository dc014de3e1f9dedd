"""Tests of render.py (issue 7): the replay is the stored episode, frames show the robot, files are written."""
import json
import os
import pathlib
import subprocess
import sys

import mujoco
import numpy as np
import pytest

import render
import reproduce
from database import ResultsStore
from evolution import Config, config_json, load_individual
from genotype import to_json
from simulation import compile_robot

DATA = pathlib.Path(__file__).with_name("data")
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
    except Exception as error:  # noqa: BLE001: any failure to make a context means no GL here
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
