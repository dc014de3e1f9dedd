"""Reproduce the experiment of de Bruin, Glette & Ellefsen (ALIFE 2025) from the command line.

    python reproduce.py                      # quick preset: sine, flat, the three methods; minutes on 2 cores
    python reproduce.py --preset paper --controller all --terrain all --method all --runs 20   # the paper's grid
    python reproduce.py --preset paper --controller cpg --terrain rugged --method inherit --run 7   # one array job
    python reproduce.py --preset paper --controller cpg --terrain rugged --method inherit --run 7 --resume
                                       # the same flags again plus --resume: continue after a crash or a time limit
    python reproduce.py --scheduler tcp://10.0.0.1:8786 --preset paper ...   # learning tasks on a Dask cluster
    python reproduce.py --study learning-delta --from runs/paper    # a study on stored runs (studies.py)
    python reproduce.py --show runs/quick/sine-flat-none-run00.sqlite --best   # film a stored robot (render.py)

Each run writes one SQLite file, OUT/CONTROLLER-TERRAIN-METHOD-runII.sqlite (see database.py), and
prints one line per generation. This file is the package's one command line: the experiment, the
studies (--study) and rendering (--show) are libraries that it calls. Start reading at `main`; the
experiment itself is evolution.evolution, and the runs of a grid share one pool (execution.evolve_grid).
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import importlib.util
import os
import signal
import sys
import threading
import textwrap
import time
from concurrent.futures import BrokenExecutor

import numeric_platform  # noqa: E402  first: pins the numeric platform before numpy is loaded
import command  # noqa: E402  (loads no numpy)

if __name__ == "__main__":
    command.stop_quietly_while_starting("reproduce.py")

import render  # noqa: E402  (after the numeric platform)
import studies  # noqa: E402
from database import (InterruptedCommit, NotStarted, ResultsStore, StoreError, already_exists,  # noqa: E402
                      check_not_being_written, never_created, now, results_files)
from evolution import (CONTROLLERS, FIELD_TYPE, LIMITS, MAX_BUDGET, MAX_DURATION, MAX_POPULATION,  # noqa: E402
                       MAX_RUNS, MAX_SEED, METHODS, PAPER, PRESETS, Config, check_rules, config_json, evolution,
                       new_meta, stored_config, say, stored_genotype)
from command import (FORMATS, Parser, UsageError, add_continue_flags, add_execution_flags, add_out_flag,  # noqa: E402
                     executor_from, one_line_error, out_folder, refuse_broken)
from execution import evolve_grid  # noqa: E402
from gp import ACQUISITIONS  # noqa: E402
from controllers import SAMPLE_PERIOD  # noqa: E402
from terrains import TERRAINS  # noqa: E402

versions = numeric_platform.versions

GRID_AXES = {"controller": CONTROLLERS, "terrain": TERRAINS, "method": METHODS}  # accept "a,b" or "all"


### Stopping: Ctrl-C, and what a cluster scheduler sends at a time limit

STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name))


class Stopped(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread: handled exactly as Ctrl-C is."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


@contextlib.contextmanager
def stop_signals():
    """Inside, SIGTERM and SIGHUP raise Stopped (the first one; more during the clean-up are ignored); the
    previous handlers come back on leaving. Pool workers ignore them: the main process stops them."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, frame):
        for s in STOP_SIGNALS:
            signal.signal(s, signal.SIG_IGN)
        raise Stopped(signum)
    previous = {s: signal.signal(s, stop) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def stopped(program: str, interruption: BaseException, kept: str) -> int:
    """Report a stop on one line; the exit code: 128 + the signal's number (Ctrl-C 130, SIGTERM 143, SIGHUP 129),
    or 1 when a pool worker died (BrokenExecutor: killed on its own, or out of memory)."""
    if isinstance(interruption, BrokenExecutor):
        print(f"{program}: error: a learning process died (out of memory? killed?); {kept}", file=sys.stderr)
        return 1
    signum = interruption.signum if isinstance(interruption, Stopped) else signal.SIGINT
    name = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
    print(f"{program}: stopped by {name}; {kept}", file=sys.stderr)
    return 128 + signum


### Command line, built from the Config fields

def parser() -> argparse.ArgumentParser:
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False)
    p.add_argument("--preset", choices=sorted(PRESETS), default="quick",
                   help="quick (default): the same algorithm scaled down; paper: SPEC's full configuration")
    for f in dataclasses.fields(Config):
        if f.name in GRID_AXES:
            p.add_argument(f"--{f.name}", default=None, metavar="LIST",
                           help=f"{f.metadata['help']}; a comma list or 'all' (default: "
                                f"{'all' if f.name == 'method' else f.default})")
        elif f.name == "run":
            continue  # --run and --runs below
        else:
            kind = FIELD_TYPE[f.type]
            p.add_argument(f"--{f.name}", type=kind, default=None, metavar=kind.__name__.upper(),
                           help=f"{f.metadata['help']} (preset quick: {getattr(PRESETS['quick'], f.name)}"
                                f"{bounds(f.name)})")
    runs = p.add_mutually_exclusive_group()
    runs.add_argument("--runs", type=int, default=1, metavar="N",
                      help=f"repetitions 0..N-1, N in 1..{MAX_RUNS} (paper: 20; default 1)")
    runs.add_argument("--run", type=int, default=None, metavar="I", help="only repetition I (for job arrays)")
    add_execution_flags(p)
    add_out_flag(p, None, "results folder (default: runs/PRESET)")
    add_continue_flags(p, "continue existing results files from their last complete generation")
    other = p.add_argument_group("other modes (each has its own --help)")
    other.add_argument("--study", metavar="NAME", help=f"{', '.join(studies.STUDIES)} (studies on stored runs) or "
                       f"{studies.ONE_GENERATION} (its own robots): python reproduce.py --study NAME --help")
    other.add_argument("--show", metavar="FILE", help="render a stored robot, a body tree or a genotype JSON "
                       "(python reproduce.py --show FILE --help)")
    return p


def bounds(name: str) -> str:
    """What a Config field allows, for --help (evolution.LIMITS and MAX_DURATION)."""
    if name == "duration":
        return f"; a multiple of {SAMPLE_PERIOD} up to {MAX_DURATION:g}"
    if name not in LIMITS:
        return ""
    lowest, highest = LIMITS[name]
    return f"; {lowest}..{'2**63-1' if highest == MAX_SEED else highest}"


def study_parser(study: str | None = None) -> argparse.ArgumentParser:
    """python reproduce.py --study NAME --from RUNS [its parameters]: studies.run_study. With `study`: the parser
    of that study's own --help (its description, example and flags alone; parsing uses the whole one)."""
    if study is None:
        p = Parser(prog="python reproduce.py", description=studies.__doc__,
                   formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False)
        p.add_argument("--study", required=True, choices=(*studies.STUDIES, studies.ONE_GENERATION),
                       help="which study: the first two study stored runs, one-generation makes its own robots")
    else:
        text, example = STUDY_HELP[study]
        p = Parser(prog="python reproduce.py", usage=f"python reproduce.py --study {study} [flags]",
                   description=f"{textwrap.fill(text, 100)}\n\n    {example}",
                   formatter_class=argparse.RawDescriptionHelpFormatter)
    own = (lambda dest: True) if study is None else (lambda dest: dest in STUDY_FLAGS[study])

    def flag(group, dest: str, *names: str, **how) -> None:
        if own(dest):
            group.add_argument(*names, dest=dest, **how)
    flag(p, "paths", "--from", nargs="+", metavar="DIR_OR_GLOB",
         help="run files: folders, files or quoted globs (the studies of stored runs)")
    flag(p, "restart", "--restart", action="store_true",
         help="remove this study's rows from each run's study file (RUN.study.sqlite; the other study's rows are "
              "kept) and start it afresh, e.g. with other parameters; an interrupted restart resumes with the same "
              "command without --restart")
    names = {name: parameters[name] for parameters in studies.PARAMETERS.values() for name in parameters}
    for name, paper in names.items():
        flag(p, name, f"--{name}", type=int, default=None, metavar="N",
             help=studies.HELP[name] + (f" (paper: {paper})" if paper is not None else ""))
    runs_of = {name: f"only the runs of this controller (default {c})" for name, c in studies.RUNS_CONTROLLER.items()}
    controller = {**runs_of, studies.ONE_GENERATION: "the robots' controller (default sine)"}.get(study, (
        "only the runs of this controller (default: " + "; ".join(f"{s}: {c}" for s, c in
                                                                   studies.RUNS_CONTROLLER.items()) +
        "); one-generation: the robots' controller (default sine)"))
    flag(p, "controller", "--controller", choices=(*CONTROLLERS, "all"), default=None, help=controller)
    one = p if study else p.add_argument_group("one-generation: a pool of P random bodies, M offspring drawn by "
                                               "the EA's tournament, each learned under each method")
    flag(one, "pool", "--pool", type=int, default=None, metavar="P", help=f"random initial bodies the parents are "
         f"drawn from (default {studies.POOL}; another P is another study file)")
    flag(one, "offspring", "--offspring", type=int, default=None, metavar="M", help=f"offspring (default "
         f"{studies.OFFSPRING}; a larger M later extends the same study, its first offspring unchanged)")
    flag(one, "budget", "--budget", type=int, default=None, metavar="N",
         help=f"evaluations per search (default {PAPER.budget}, the paper's)")
    flag(one, "terrain", "--terrain", choices=TERRAINS, default=None, help="default flat")
    flag(one, "acquisition", "--acquisition", choices=ACQUISITIONS, default=None,
         help=f"the learner's acquisition maximiser (default {PAPER.acquisition})")
    flag(one, "duration", "--duration", type=float, default=None, metavar="S",
         help=f"simulated seconds per evaluation (default {PAPER.duration:g})")
    flag(one, "seed", "--seed", type=int, default=None, metavar="SEED", help="base seed (default 0)")
    if own("out"):
        add_out_flag(p, None, "one-generation: folder of the study file (default runs/one-generation)")
    add_continue_flags(p, "what every study does anyway: an interrupted or extended study continues where it "
                          "stopped when its command is rerun, with or without --resume")
    add_execution_flags(p)
    return p


STUDY_HELP = {  # --study NAME --help: what the study does, for its user, and an example
    "learning-delta": (
        "The paper's learning delta: every genotype of the stored populations gets uniformly random controllers "
        "(as many as the run's budget) on its own body and terrain; analysis.py subtracts their best from the "
        "robot's learned fitness. Results go beside each run, in RUN.study.sqlite (the run's own file is only "
        "read); rerunning the command continues where it stopped.",
        "python reproduce.py --study learning-delta --from runs/paper --workers 8"),
    "longer-budget": (
        "The paper's longer budget: genotypes drawn from each stored run each get random controllers and Bayesian "
        "optimisation from scratch for many more evaluations; analysis.py turns the two best-so-far curves into the "
        "scaled improvement. Results go beside each run, in RUN.study.sqlite; rerunning the command continues it.",
        "python reproduce.py --study longer-budget --from runs/paper --robots 20 --iterations 500"),
    studies.ONE_GENERATION: (
        "The paper's mechanism in the EA's first offspring generation: a pool of P random bodies learned from "
        "scratch, M offspring of the EA's tournament winners, each learned under none, inherit and reevaluate and "
        "beside the best of as many random controllers. It costs (P + 4 M) x budget episodes and says so first. "
        "Its file is OUT/CONTROLLER-TERRAIN-ACQUISITION-DURs-budgetB-poolP-seedS.onegen.sqlite: rerunning the "
        "command continues it robot by robot, a larger --offspring extends it. Then: python analysis.py OUT --out "
        "OUT/stats.",
        "python reproduce.py --study one-generation --pool 50 --offspring 150 --out runs/one-generation"),
}
STUDY_FLAGS = {  # the flags of each study's own --help (parsing takes them all, and refuses the misplaced ones)
    "learning-delta": ("paths", "restart", "random", "controller"),
    "longer-budget": ("paths", "restart", "robots", "iterations", "controller"),
    studies.ONE_GENERATION: ("controller", "pool", "offspring", "budget", "terrain", "acquisition", "duration",
                             "seed", "out"),
}


def study_help(study: str | None) -> str:
    """--study NAME --help: that study's description, example and flags, each with its default (all studies
    listed when NAME is not one)."""
    if study in STUDY_HELP:
        return study_parser(study).format_help()
    return study_parser().format_usage() + "\n" + "\n\n".join(
        f"--study {name}: {text}\n    {example}" for name, (text, example) in STUDY_HELP.items()) + \
        "\n\npython reproduce.py --study NAME --help lists that study's flags.\n"


def show_parser() -> argparse.ArgumentParser:
    """python reproduce.py --show FILE [flags]: render.show."""
    p = Parser(prog="python reproduce.py", description=render.__doc__,
               formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False)
    p.add_argument("--show", dest="source", required=True, metavar="FILE", help="a results file (.sqlite), a "
                   "genotype JSON, a body tree JSON (data/penguin.json vocabulary), or a genotype of the authors' "
                   "database (their serialized body, or {\"serialized_body\": ..., \"serialized_brain\": ...})")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--individual", type=int, metavar="ID", help="results file: the individual with this id")
    which.add_argument("--best", action="store_true", help="results file: the fittest individual (the default)")
    add_out_flag(p, render.ShowRequest.out, f"output folder (default {render.ShowRequest.out})")
    p.add_argument("--duration", type=float, metavar="S", help="simulated seconds (default: the run's; JSON: 30)")
    p.add_argument("--fps", type=int, default=render.FPS, metavar="N",
                   help=f"frames per simulated second, a divisor of 20 (default {render.FPS})")
    p.add_argument("--width", type=int, default=render.WIDTH, metavar="W", help=f"pixels (default {render.WIDTH})")
    p.add_argument("--height", type=int, default=render.HEIGHT, metavar="H",
                   help=f"pixels (default {render.HEIGHT})")
    p.add_argument("--terrain", choices=TERRAINS, help="JSON file: terrain (default flat)")
    p.add_argument("--controller", choices=CONTROLLERS, help="JSON file: controller (default sine)")
    p.add_argument("--params", choices=("own", "random", "zero"), help="JSON file: controller parameters "
                   "(default: a genotype's own; a body tree: random)")
    p.add_argument("--seed", type=int, default=None, help="--params random: generator seed (default 0)")
    pictures = p.add_argument_group("pictures: bodies at spawn, no episode (--width and --height per tile)")
    kind = pictures.add_mutually_exclusive_group()
    kind.add_argument("--pose", action="store_true", help="FILE-pose.png: the body at spawn, framed whole")
    kind.add_argument("--montage", action="store_true", help="FILE-montage.png: the body at spawn on "
                      f"{', '.join(TERRAINS)}, one labelled tile each")
    kind.add_argument("--grid", action="store_true", help="DIR-grid.png: each run's best body at spawn, one "
                      "labelled tile per results file (FILE: a folder or a quoted glob of results files)")
    pictures.add_argument("--columns", type=int, metavar="N", help="tiles per row (default: montage "
                          f"{render.MONTAGE_COLUMNS}, grid a square)")
    pictures.add_argument("--format", choices=FORMATS, help="the picture's file format (default png; "
                          "pdf and svg need matplotlib)")
    return p


def grid(args) -> list[Config]:
    """The runs the command line asks for, one Config each, in a fixed order."""
    preset = PRESETS[args.preset]
    overrides = {f.name: getattr(args, f.name) for f in dataclasses.fields(Config)
                 if f.name not in GRID_AXES and f.name != "run" and getattr(args, f.name) is not None}
    axes = [choices(args, name, allowed) for name, allowed in GRID_AXES.items()]
    if args.run is not None and not 0 <= args.run <= MAX_SEED or not 1 <= args.runs <= MAX_RUNS:
        raise UsageError(f"--run must be in 0..2**63-1 and --runs in 1..{MAX_RUNS}")
    runs = [args.run] if args.run is not None else range(args.runs)
    try:
        return [dataclasses.replace(preset, controller=c, terrain=t, method=m, run=r, **overrides)
                for c in axes[0] for t in axes[1] for m in axes[2] for r in runs]
    except ValueError as error:
        raise UsageError(str(error)) from None


def choices(args, name: str, allowed: tuple[str, ...]) -> list[str]:
    """The values of a grid axis flag (`--method none,inherit`, `all`, or the preset's), each a known one, once."""
    value = getattr(args, name)
    if value is None:
        value = "all" if name == "method" else getattr(PRESETS[args.preset], name)
    if value == "all":
        return list(allowed)
    chosen = [v.strip() for v in value.split(",")]
    for v in chosen:
        if v not in allowed:
            raise UsageError(f"--{name} {v!r}: choose from {', '.join(allowed)} or all")
        if chosen.count(v) > 1:
            raise UsageError(f"--{name} {value!r} names {v} twice: name each once")
    return chosen


def results_path(out: str, config: Config) -> str:
    return os.path.join(out, f"{config.controller}-{config.terrain}-{config.method}-run{config.run:02d}.sqlite")


### Opening results files: refuse anything that could lose stored results
# check_store reads (and writes nothing) for every file of the command first; open_store then takes each
# run's write lock when its turn comes. A resume's own meta rows go in with its first robot.

COMPLETE = "complete"  # check_store: a run with nothing left to do (it needs no writes, so read-only is fine)


def check_store(path: str, config: Config, resume: bool, allow_version_change: bool) -> bool | str:
    """Refuse a results file this command must not touch or cannot continue (StoreError), reading only,
    before anything is created or written. COMPLETE for a run with nothing left to do; False when the file
    could not be read yet (creation or a commit interrupted) and open_store has to check it once it has
    repaired it."""
    if not os.path.exists(path):
        return True
    if not resume:
        raise StoreError(existing(path))
    try:
        store = ResultsStore.open(path)
    except (NotStarted, InterruptedCommit) as interrupted:
        check_writable(path)
        if isinstance(interrupted, NotStarted):
            print(f"{path} was never completely created: --resume starts it afresh", flush=True)
        return False
    with store:
        if resume_meta(store, config, allow_version_change, thorough=True) is None:
            return COMPLETE
    check_writable(path)
    return True


def check_writable(path: str) -> None:
    """StoreError unless this process may write PATH now: writable, in a writable folder, and not being
    written by another process."""
    folder = os.path.dirname(os.path.abspath(path))
    if not (os.access(path, os.W_OK) and os.access(folder, os.W_OK)):
        raise StoreError(f"{path} is read-only (or its folder is): it cannot be resumed there")
    check_not_being_written(path)


def open_store(path: str, config: Config, resume: bool, command: str, allow_version_change: bool = False,
               checked: bool = False) -> ResultsStore | None:
    """A store to run `config` in, holding the run's write lock; None when it is complete already. `checked`:
    check_store has read the whole file already (else it is read through here)."""
    if os.path.exists(path) and not resume:
        raise StoreError(existing(path))
    # a hot journal is rolled back on opening; a file whose creation was interrupted is started afresh
    store, created = ResultsStore.open_or_create(path, {**new_meta(config, command), "started": now()})
    if created:
        return store
    with store.closed_on_error():
        meta = resume_meta(store, config, allow_version_change, thorough=not checked)
    if meta is None:
        store.close()
        return None
    store.add_meta_on_write(meta)
    return store


def existing(path: str) -> str:
    """Why a run without --resume refuses an existing file."""
    try:
        with ResultsStore.open(path):
            pass
    except NotStarted:
        return never_created(path)
    except StoreError as error:
        if os.path.isdir(path):  # no --resume continues that
            return str(error)
    return already_exists(path)


def resume_meta(store: ResultsStore, config: Config, allow_version_change: bool, thorough: bool) -> dict | None:
    """Check that `store` can be continued as `config` (StoreError otherwise): the same rules, configuration
    and package versions (or --allow-version-change); `thorough`: every page and stored genotype sound too.
    The meta rows the resume adds with its first write; None when the run is complete."""
    path = store.path
    check_rules(path, store.rules(), "it cannot be continued")
    stored = store.config()
    try:
        stored_config(stored)
    except ValueError as error:
        raise StoreError(f"{path}: {error}: damaged") from None
    if stored != json.loads(config_json(config)):
        differ = ", ".join(f"--{k} {stored.get(k)} (asked {v})" for k, v in dataclasses.asdict(config).items()
                           if stored.get(k) != v)
        raise StoreError(f"{path} was made with {differ}: repeat the flags it was made with to resume it")
    if store.last_generation() == config.generations:
        return None
    if thorough:
        store.check_integrity()
        for individual, text in store.genotypes_born(config.generations):
            stored_genotype(store, individual, text)
    meta = {"resumed": now()}
    return {**meta, **store.version_change(versions(), allow_version_change, meta["resumed"])}


EPISODE_PACE = 0.12  # s of CPU per simulated second of an episode: the one-generation study's pool (50 random bodies
# learning on the authors' flat field, MuJoCo 2.3.7: 2 613 s of wall time on 2 workers for about 1 440 episodes of 30 s,
# on the development machine's 2 cores with other jobs beside)
LONG_WORK = 600  # s of wall time: a command that will take longer first says what it will do and about how long


def cost_line(episodes: int, duration: float, workers: int | None) -> str | None:
    """What long work will do and about how long it takes (None when it takes less than LONG_WORK)."""
    cpu = episodes * duration * EPISODE_PACE  # s
    wall = cpu / workers if workers else None
    if (wall if wall is not None else cpu) < LONG_WORK:
        return None
    on = f", about {wall / 3600:.1f} h of wall time on {workers} workers" if wall else " (on the cluster's workers)"
    return (f"this will simulate up to {episodes} episodes of {duration:g} s: about {cpu / 3600:.1f} CPU-hours{on} "
            f"(at {EPISODE_PACE} s of CPU per simulated second, measured on the flat field; other terrains about 1.1x)")


def print_cost(episodes: int, duration: float, args) -> None:
    line = cost_line(episodes, duration, None if args.scheduler else args.workers)
    if line and not args.quiet:
        print(line, flush=True)


def next_steps(out: str) -> str:
    """The run's last line: the analysis (with --plots where matplotlib is installed, else how to get it)."""
    plots = importlib.util.find_spec("matplotlib") is not None
    analyse = f"python analysis.py {out} --out {os.path.join(out, 'stats')}" + (" --plots" if plots else "")
    extras = "" if plots else "; for its figures and videos: pip install -r requirements-extras.txt"
    return (f"next: {analyse}   (statistics as CSV{', figures as PNG' if plots else ''}); python reproduce.py --show "
            f"FILE --best   (a video of the best robot){extras}")


def print_platform_warning() -> None:
    """One line when this machine's numbers are not the pinned platform's (numeric_platform.py), and one
    when its MuJoCo is not the authors'."""
    for warning in (numeric_platform.warning(), numeric_platform.simulator_notice()):
        if warning:
            print(warning, flush=True)


### Summary

def summary(rows: list[tuple[Config, str]]) -> str:
    """The runs' table: generations, evaluations made (of those planned), the best fitness so far and the last
    population's mean (m); then why evaluations fall short, and that one run per cell compares nothing."""
    lines = [f"{'controller':<10} {'terrain':<8} {'method':<10} {'run':>3} {'gens':>5} {'evals':>15} "
             f"{'best so far':>11} {'pop. mean':>9}  file"]
    short, cells = False, {}
    for config, path in rows:
        with ResultsStore.open(path) as store:
            last = store.last_generation()
            best, _ = store.best_and_born(last)
            generation = store.generation_summary(last)
        evaluations, mean = generation["evaluations"], generation["mean"]
        short |= last == config.generations and evaluations < config.evaluations
        cells[(config.controller, config.terrain, config.method)] = cells.get((config.controller, config.terrain,
                                                                             config.method), 0) + 1
        lines.append(f"{config.controller:<10} {config.terrain:<8} {config.method:<10} {config.run:>3} {last:>5} "
                     f"{f'{evaluations} of {config.evaluations}':>15} {best:>9.3f} m {mean:>7.3f} m  {path}")
    if short:
        lines.append("fewer evaluations than planned: a body without hinges scores 0 and spends none (SPEC §3)")
    if max(cells.values()) == 1 and len(cells) > 1:
        lines.append("one run per method: this table compares nothing (the paper's statistics: --runs 20, then "
                     "python analysis.py)")
    return "\n".join(lines)


### One run of the grid in its file

def run_in_file(config: Config, path: str, checked: bool | str, args, command: str, log, named: bool):
    """The Runner of `config`'s loop in its results file, which is opened (its write lock taken) only when the
    grid starts the run, and closed when the run ends or stops. `named`: the run's lines carry its name
    (several runs interleave)."""
    def runner(learn_all):
        store = None if checked == COMPLETE else open_store(path, config, args.resume, command,
                                                             args.allow_version_change, checked)
        if store is None:
            print(f"{path}: complete already", flush=True)
            return None
        name = os.path.basename(path)[:-len(".sqlite")]
        if log:
            log(f"run {path}: {config.controller} {config.terrain} {config.method} run {config.run}, "
                f"{config.evaluations} evaluations")
        run_log = (lambda line: log(f"{name} {line}")) if log and named else log
        started = time.perf_counter()
        with store:
            population = evolution(config, store, learn_all, run_log)
        if log:
            log(f"{name + ' ' if named else ''}done in {time.perf_counter() - started:.0f} s")
        return population
    return runner


### Main

def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if any(a.split("=")[0] == "--study" for a in argv):  # the paper's extra studies on stored runs
        return study_main(argv)
    if any(a.split("=")[0] == "--show" for a in argv):  # replay and render a stored robot
        return show_main(argv)
    with stop_signals():
        try:
            args = parser().parse_args(argv)
            configs = grid(args)
            out = out_folder(args.out, os.path.join("runs", args.preset))
            command = " ".join(["python reproduce.py", *argv])
            paths = [results_path(out, c) for c in configs]
            pool_context = executor_from(args)  # --workers and --scheduler checked (it connects when entered)
            checked = [check_store(path, config, args.resume, args.allow_version_change)  # every file first
                       for config, path in zip(configs, paths)]
            log = None if args.quiet else say
            print_platform_warning()
            print_cost(sum(c.evaluations for c, read in zip(configs, checked) if read != COMPLETE),
                       max(c.duration for c in configs), args)
            if not grid_is_complete(paths, checked, args.resume):
                runs = [(config, run_in_file(config, path, read, args, command, log, named=len(configs) > 1))
                        for config, path, read in zip(configs, paths, checked)]
                with pool_context as pool:
                    evolve_grid(runs, pool, log)  # one pool for the whole grid; each run in its own file
            print(summary(list(zip(configs, paths))))
            print(next_steps(out))
            return 0
        except (UsageError, StoreError, OSError) as error:  # OSError: e.g. an --out that cannot be created
            return one_line_error("reproduce.py", error)
        except (KeyboardInterrupt, BrokenExecutor) as interruption:
            return stopped("reproduce.py", interruption, "every robot learned so far is stored: rerun the same "
                           "command with --resume")


def grid_is_complete(paths: list[str], checked: list, resume: bool) -> bool:
    """Whether every run of the grid is complete already (then each says so); with --resume, each file not
    there yet is named as a new run first."""
    if resume:
        for path in (p for p in paths if not os.path.exists(p)):
            print(f"{path}: no such results file yet: --resume starts it as a new run", flush=True)
    if any(read != COMPLETE for read in checked):
        return False
    for path in paths:
        print(f"{path}: complete already", flush=True)
    print(f"the grid is complete already: {len(paths)} run{'s' * (len(paths) != 1)}, nothing left to learn",
          flush=True)
    return True


ONE_GENERATION_FLAGS = ("pool", "offspring", "budget", "terrain", "acquisition", "duration", "seed", "out")


def study_main(argv: list[str]) -> int:
    with stop_signals():
        return _study_main(argv)


def _study_main(argv: list[str]) -> int:
    if "-h" in argv or "--help" in argv:  # the named study's own help
        named = [a.split("=", 1)[1] for a in argv if a.startswith("--study=")] + \
                [argv[k + 1] for k, a in enumerate(argv[:-1]) if a == "--study"]
        print(study_help(named[0] if named else None), end="")
        return 0
    try:
        args = study_parser().parse_args(argv)
        if args.study == studies.ONE_GENERATION:
            return one_generation_main(args, " ".join(["python reproduce.py", *argv]))
        asked = study_parameters(args)
        refuse_broken(study_flag_rules(args, asked))
        paths = results_files(args.paths)
        if not paths:
            raise UsageError(f"no results files in {' '.join(args.paths)}")
        pool_context = executor_from(args)  # --workers and --scheduler checked (it connects when entered)
        controller = args.controller or studies.RUNS_CONTROLLER[args.study]
        ready, chosen = studied_runs(args, paths, asked, controller)
        print_platform_warning()
        if args.restart:
            print(studies.restart_study(args.study, chosen, args.allow_version_change), flush=True)
        with pool_context as pool:
            studies.run_study(args.study, ready, asked, pool, None if args.quiet else say, controller,
                              args.allow_version_change)
        return 0
    except ValueError as error:  # a parameter the run's configuration refuses
        return one_line_error("reproduce.py --study", UsageError(str(error)))
    except (UsageError, StoreError, OSError) as error:  # OSError: e.g. a run folder that is not writable
        return one_line_error("reproduce.py --study", error)
    except (KeyboardInterrupt, BrokenExecutor) as interruption:
        return stopped("reproduce.py --study", interruption, "every finished robot is stored: rerun the same command")


def study_parameters(args) -> dict:
    """The study's parameters (studies.PARAMETERS): the flag's value, else the study's default."""
    return {name: default if getattr(args, name) is None else getattr(args, name)
            for name, default in studies.PARAMETERS[args.study].items()}


def study_flag_rules(args, asked: dict):
    """(holds, refusal) of a study of stored runs' flags, in the order they are checked."""
    for name in ONE_GENERATION_FLAGS:
        yield getattr(args, name) is None, f"--{name} is for --study {studies.ONE_GENERATION}"
    yield bool(args.paths), f"--study {args.study} needs --from: the run files to study"
    for name, value in asked.items():
        yield value is None or 1 <= value <= MAX_BUDGET, f"--{name} must be in 1..{MAX_BUDGET}, not {value}"
    for name in {n for parameters in studies.PARAMETERS.values() for n in parameters} - asked.keys():
        yield getattr(args, name) is None, f"--{name} does not apply to --study {args.study}"


def studied_runs(args, paths: list[str], asked: dict, controller: str) -> tuple[list[str], list[str]]:
    """Every run file checked before any work: (those the study reads, those of `controller` among them); a run
    interrupted during a commit is skipped, saying so (its --resume repairs it)."""
    ready, chosen = [], []
    for path in paths:
        try:
            config = studies.check_run(path, args.study, asked, args.restart, args.allow_version_change)
            ready.append(path)
            chosen += [path] if controller in ("all", config.controller) else []
        except InterruptedCommit as error:
            print(f"skipped: {error}", flush=True)
    return ready, chosen


def one_generation_main(args, command: str) -> int:
    """--study one-generation: make (or extend) the study file and learn what is missing."""
    pool = studies.POOL if args.pool is None else args.pool
    offspring = studies.OFFSPRING if args.offspring is None else args.offspring
    refuse_broken(one_generation_flag_rules(args, pool, offspring))
    try:
        config = studies.one_generation_config(args.controller or "sine", args.terrain or "flat",
                                               args.acquisition or PAPER.acquisition,
                                               PAPER.duration if args.duration is None else args.duration,
                                               0 if args.seed is None else args.seed, pool,
                                               PAPER.budget if args.budget is None else args.budget)
    except ValueError as error:
        raise UsageError(str(error)) from None
    path = studies.one_generation_path(out_folder(args.out, os.path.join("runs", studies.ONE_GENERATION)), config)
    log = None if args.quiet else say
    print_platform_warning()
    meta = new_meta(config, command)
    with executor_from(args) as workers, \
            studies.open_one_generation(path, config, meta, args.allow_version_change) as store:
        asked = {(j, learner) for j, learner in store.done() if learner == studies.PARENT or j < offspring}
        print_cost((pool + 4 * offspring - len(asked)) * config.budget, config.duration, args)
        started = time.perf_counter()
        line = studies.one_generation(config, offspring, store, workers, log)
    if log:
        log(f"{studies.ONE_GENERATION} {path}: {line} in {time.perf_counter() - started:.0f} s")
    print(f"next: python analysis.py {path} --out {os.path.join(os.path.dirname(path), 'stats')}")
    return 0


def one_generation_flag_rules(args, pool: int, offspring: int):
    """(holds, refusal) of --study one-generation's flags, in the order they are checked."""
    for name in ("paths", *(n for parameters in studies.PARAMETERS.values() for n in parameters)):
        flag = "--from" if name == "paths" else f"--{name}"
        yield getattr(args, name) is None, f"{flag} does not apply to --study {args.study}"
    yield not args.restart, (f"--restart is for the studies of stored runs ({', '.join(studies.STUDIES)}); a "
                             f"{args.study} study file holds that study alone: to start it afresh, move the file "
                             f"away, or choose another --out or --seed")
    yield args.controller != "all", f"--study {args.study} takes one --controller: {' or '.join(CONTROLLERS)}"
    for name, value in (("pool", pool), ("offspring", offspring)):
        yield 1 <= value <= MAX_POPULATION, f"--{name} must be in 1..{MAX_POPULATION}, not {value}"


def show_main(argv: list[str]) -> int:
    if "-h" in argv or "--help" in argv:  # also `--show --help`, which argparse reads as --show missing its FILE
        show_parser().print_help()
        return 0
    try:
        args = show_parser().parse_args(argv)
        if not args.grid and any(c in args.source for c in "*?[") and not os.path.exists(args.source):
            raise UsageError(f"{args.source}: a pattern of several results files is for --grid (each run's best body, "
                             f"one tile each): add --grid, or name one file")
        request = render.ShowRequest(**vars(args))
        log = lambda line: print(line, file=sys.stderr)  # noqa: E731
        if request.picture:
            lines, code = render.picture_report(render.picture(request, log)), 0
        else:
            lines, code = render.report(render.show(request, log), args.fps)
    except (render.ShowError, UsageError, OSError) as error:  # OSError: e.g. an --out that cannot be created
        return one_line_error("reproduce.py --show", error)
    print("\n".join(lines))
    command.simulator_notice()  # after the work: a refusal stays one line
    return code


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.default_int_handler)  # loaded: a Ctrl-C is main's to report
    sys.exit(main())
