"""The results store: every stored byte of the package, in SQLite (SPEC §8–11: what a run and its
studies produced, and what resume needs). No other module contains SQL.

Start reading at `SCHEMA` (one file per run) and `ResultsStore`, then `STUDY_SCHEMA` (one study file
beside each run) and `StudyStore`; `results_files` finds run files in folders and globs. Each store has
one method per thing that is written or read, and returns plain rows (dicts, tuples, lists).

Every write is one transaction, so a run killed at any moment (SIGKILL included) leaves a file that
holds every complete individual and every complete generation, and nothing half-written:

- `individuals` row and its `evaluations` rows are committed together as soon as a robot has learned;
- a generation's `population` and its `generations` summary are committed together when it ends.

Everything except the `timings` table and the `meta` rows `started`, `command`, `resumed` and
`version_changes` is a deterministic function of the run's configuration, so a resumed run and an
uninterrupted one hold identical data (`deterministic_dump` is what the tests compare).

Nothing lost, nothing crashes:

- a file appears only complete: `_create` builds FILE.part in the same folder and renames it;
- one writer per file: `_lock` holds an exclusive flock on FILE.lock while a store is open for writing
  (SQLite's own locks last one transaction); a second writer gets "FILE is being written by another process";
- every SQLite error (a damaged page, a full disk, a read-only file) is a StoreError naming the file
  (`_Connection`), and `_open` checks a file's marks, tables and meta before anything reads it;
- a hot journal (a writer killed in a commit) is rolled back only by the file's writer (--resume, or the
  study), which SQLite does when it opens the file for writing. Readers open read-only and cannot: they
  raise InterruptedCommit, which analysis.py and the studies list and skip. Rolling back from a reader
  would mean writing to the run from analysis.py (on a copy from a cluster, a read-only share, or a run
  whose files must stay byte-identical to what the run wrote), so readers never do it.
"""
from __future__ import annotations

import contextlib
import datetime
import glob
import json
import os
import pathlib
import re
import sqlite3
from dataclasses import dataclass, replace

try:
    import fcntl  # POSIX: the write lock (see _lock)
except ImportError:  # Windows: no lock
    fcntl = None

import numpy as np

from vocabulary import INHERITED, UNSTABLE

APPLICATION_ID = 0x52424F31  # "RBO1": marks a file as a run file of this package (PRAGMA application_id)
SCHEMA_VERSION = 2  # 2: parent_distance_authors, evaluations.reason, trajectories

SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);      -- config, versions, command line
CREATE TABLE individuals (
    id INTEGER PRIMARY KEY,          -- assigned at birth: initial robots 0..P-1, then in birth order
    generation INTEGER NOT NULL,     -- generation of birth (0 = initial population)
    parent INTEGER,                  -- NULL for the initial population
    genotype TEXT NOT NULL,          -- genotype.to_json
    fitness REAL NOT NULL,           -- best own evaluation (0 for a body without hinges)
    hinges INTEGER NOT NULL,         -- number of genotype hinges (D = 3 * hinges)
    parent_distance INTEGER,         -- tree edit distance to the parent's genotype (Zhang-Shasha, unit costs)
    parent_distance_authors INTEGER  -- the authors' top-down distance to the parent's genotype (SPEC §11)
);
CREATE TABLE evaluations (
    individual INTEGER NOT NULL REFERENCES individuals(id),
    idx INTEGER NOT NULL,            -- order in which the learner registered the sample
    kind TEXT NOT NULL,              -- own | reevaluated | inherited (a prior: the parent's value, not run)
    params TEXT NOT NULL,            -- JSON list of 3*hinges numbers in [0, 1], genotype.gene_ids order
    fitness REAL NOT NULL,
    failed INTEGER NOT NULL,         -- 1 if reason = 'unstable'
    reason TEXT NOT NULL,            -- ok | fell (fell off: 0) | outlier (> 1 outlier step: 0) | unstable (physics: 0)
    PRIMARY KEY (individual, idx)
);
CREATE TABLE trajectories (          -- each robot's best own evaluation (the earliest among equals)
    individual INTEGER PRIMARY KEY REFERENCES individuals(id),
    xyz BLOB NOT NULL                -- (samples, 3) float32 core position at 5 Hz from t = 0, m (NaN after a failure)
);
CREATE TABLE populations (
    generation INTEGER NOT NULL,
    individual INTEGER NOT NULL REFERENCES individuals(id),
    PRIMARY KEY (generation, individual)
);
CREATE TABLE generations (
    generation INTEGER PRIMARY KEY,  -- present only once the generation is complete
    evaluations INTEGER NOT NULL,    -- own evaluations spent so far in the run
    best REAL NOT NULL,              -- best fitness in the population
    mean REAL NOT NULL               -- mean fitness of the population
);
CREATE TABLE timings (               -- wall-clock figures: not part of the deterministic results
    generation INTEGER NOT NULL,
    individual INTEGER,              -- NULL: the whole generation
    seconds REAL NOT NULL,
    simulation_seconds REAL NOT NULL
);
"""


@dataclass(frozen=True)
class _Kind:
    """A kind of file of this package: its schema and how it is marked, named, and repaired."""
    schema: str
    application_id: int
    version: int  # PRAGMA user_version
    what: str     # for messages: "results file", "study file"
    repair: str   # who rolls back its hot journal or makes it afresh (InterruptedCommit's, NotStarted's message)
    continuing: str  # what continuing it is called in messages: "resuming", "continuing the study"

    @property
    def tables(self) -> set[str]:
        return set(re.findall(r"CREATE TABLE (\w+)", self.schema))


RESULTS = _Kind(SCHEMA, APPLICATION_ID, SCHEMA_VERSION, "results file", "rerunning its command with --resume",
                "resuming")

NONDETERMINISTIC_TABLES = ("timings",)
NONDETERMINISTIC_META = ("started", "command", "resumed", "version_changes")

PART_SUFFIX = ".part"  # RUN.sqlite.part: a file being created; renamed to RUN.sqlite once complete
LOCK_SUFFIX = ".lock"  # RUN.sqlite.lock: locked (flock) by the one process writing RUN.sqlite
JOURNAL_SUFFIX = "-journal"  # SQLite's rollback journal beside a file (hot when its writer died in a commit)


class StoreError(Exception):
    """A results or study file that cannot be used: unreadable, foreign, damaged, being written by another
    process, or not matching the request. Its message is one line naming the file."""


class WrongKind(StoreError):
    """A file that is not of the kind asked for: foreign, or another kind of file of this package (a study file
    where a results file was asked for, ...). Its message says which."""


class NotStarted(StoreError):
    """A file whose creation was interrupted (by code older than the atomic creation): empty, or its
    schema without any meta row or data. `--resume` (and a study) start it afresh; everything else refuses."""


class InterruptedCommit(StoreError):
    """A file whose writer died in the middle of a commit: its hot journal must be rolled back, which a
    read-only reader cannot do; the file's own writer (--resume, or the study) does it on opening."""


def already_exists(path: str) -> str:
    return f"{path} already exists: pass --resume to continue it, or choose another --out"


def never_created(path: str, kind: _Kind | None = None) -> str:
    return (f"{path} was never completely created (its creation was interrupted): "
            f"{(kind or RESULTS).repair} starts it afresh, or delete it")


### Connections: every SQLite error becomes one StoreError line naming the file

def _uri(path: str, mode: str) -> str:
    """An SQLite URI for `path`: characters such as #, ? and % in folder names are percent-escaped."""
    return f"{pathlib.Path(os.path.abspath(path)).as_uri()}?mode={mode}"


def _problem(db: "_Connection", error: sqlite3.Error) -> StoreError:
    """The StoreError for an SQLite error on `db`'s file: what is wrong in words, then SQLite's own."""
    name, path = getattr(error, "sqlite_errorname", ""), db.path
    if name == "SQLITE_READONLY_ROLLBACK":
        return InterruptedCommit(f"{path} was interrupted during a commit (hot journal {path}{JOURNAL_SUFFIX}): "
                                 f"{db.repair} rolls it back; this reader only reads")
    if name.startswith(("SQLITE_CORRUPT", "SQLITE_NOTADB")):
        return StoreError(f"{path}: damaged, or not a {db.what} ({error})")
    if name.startswith(("SQLITE_FULL", "SQLITE_READONLY", "SQLITE_IOERR", "SQLITE_CANTOPEN")):
        return StoreError(f"{path}: cannot read or write it ({error}); the last commit is kept")
    return StoreError(f"{path}: {error}")


def _guarded(db: "_Connection", call, *args):
    """call(*args), with an SQLite error raised as the StoreError of `_problem`."""
    try:
        return call(*args)
    except sqlite3.Error as error:
        raise _problem(db, error) from None


class _Cursor(sqlite3.Cursor):
    """Rows are read lazily: a damaged page can surface while iterating, so fetching is guarded too."""

    def __next__(self):
        return _guarded(self.connection, super().__next__)

    def fetchone(self):
        return _guarded(self.connection, super().fetchone)

    def fetchall(self):
        return _guarded(self.connection, super().fetchall)


class _Connection(sqlite3.Connection):
    """An SQLite connection that knows its file: each error (a damaged page, a full disk, a read-only file,
    a hot journal) is raised as a StoreError naming it, never as a traceback."""
    path: str = ""
    what: str = "file of this package"
    repair: str = "its writer"

    def execute(self, sql: str, parameters=()) -> _Cursor:
        return _guarded(self, lambda: self.cursor(_Cursor).execute(sql, parameters))

    def executemany(self, sql: str, rows) -> _Cursor:
        return _guarded(self, lambda: self.cursor(_Cursor).executemany(sql, rows))

    def executescript(self, script: str) -> _Cursor:
        return _guarded(self, lambda: self.cursor(_Cursor).executescript(script))


def _connect(path: str, mode: str, kind: "_Kind") -> _Connection:
    """A connection in explicit-transaction mode (BEGIN ... COMMIT in `transaction` only). A run's loop may write
    from another thread than the one that opened its file (execution.InTurn), never two at once."""
    try:
        db = sqlite3.connect(_uri(path, mode), uri=True, isolation_level=None, factory=_Connection,
                             check_same_thread=False)
    except sqlite3.Error as error:
        raise StoreError(f"{path}: cannot open it ({error})") from None
    db.path, db.what, db.repair = path, kind.what, kind.repair
    return db


### One writer per file: an exclusive lock held while the file is open for writing
# SQLite's own locks last one transaction only, so two processes could otherwise interleave robots of the
# same run. flock on a separate FILE.lock (not on the database) never interferes with SQLite's fcntl locks;
# the kernel releases it when its process dies (SIGKILL included), so a lock file left behind blocks nobody.

def _lock(path: str) -> int | None:
    """Lock PATH.lock for this process (its descriptor), or StoreError "PATH is being written by another
    process". None where the platform has no flock."""
    if fcntl is None:
        return None
    lock_path = path + LOCK_SUFFIX
    while True:
        try:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as error:
            raise StoreError(f"{path}: cannot write in its folder ({error.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise StoreError(f"{path} is being written by another process") from None
        except OSError as error:
            os.close(fd)
            raise StoreError(f"{path}: cannot lock {lock_path} ({error.strerror})") from None
        try:
            current = os.stat(lock_path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            current = False
        if current:
            return fd
        os.close(fd)  # its holder removed it between our open and our lock: lock the new one


def _unlock(path: str, fd: int | None) -> None:
    """Release a lock of `_lock`, removing its file first (a waiting process then sees a new file and retries)."""
    if fd is None:
        return
    try:
        os.unlink(path + LOCK_SUFFIX)
    except OSError:
        pass
    os.close(fd)


def check_not_being_written(path: str) -> None:
    """StoreError if another process holds PATH's write lock now (a check before any work; nothing is kept)."""
    _unlock(path, _lock(path))


### Creating and opening files

def _create(path: str, kind: _Kind, meta: dict[str, str], afresh: bool = False) -> tuple[_Connection, int | None]:
    """A new file with its schema and meta rows, and its write lock. It is built as PATH.part in the same
    folder and renamed to PATH only once complete, so PATH never exists half-made (a kill during the creation
    leaves PATH.part, which the next creation removes). Refuses an existing PATH, unless `afresh` and PATH
    is a file whose own creation was interrupted (NotStarted)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    lock = _lock(path)
    try:
        if os.path.exists(path):
            if not afresh:
                raise StoreError(already_exists(path))
            try:
                _open(path, kind, False).close()
            except NotStarted:
                pass
            else:
                raise StoreError(already_exists(path))
        part = path + PART_SUFFIX
        for leftover in (part, part + JOURNAL_SUFFIX):
            if os.path.exists(leftover):
                os.remove(leftover)
        db = _connect(part, "rwc", kind)
        try:
            db.executescript(f"BEGIN; {kind.schema} PRAGMA application_id = {kind.application_id};"
                             f" PRAGMA user_version = {kind.version}; COMMIT;")
            with transaction(db):
                db.executemany("INSERT INTO meta VALUES (?, ?)", sorted(meta.items()))
        finally:
            db.close()
        os.replace(part, path)  # atomic: PATH appears complete (or, with afresh, replaces the unfinished one)
        _sync_folder(path)
        return _connect(path, "rw", kind), lock
    except BaseException as error:
        _unlock(path, lock)
        if isinstance(error, OSError):
            raise StoreError(f"{path}: cannot create it ({error.strerror or error})") from None
        raise


def _sync_folder(path: str) -> None:
    """Make a rename durable (POSIX: fsync the folder); best effort where folders cannot be opened."""
    try:
        fd = os.open(os.path.dirname(os.path.abspath(path)), os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _open(path: str, kind: _Kind, writable: bool) -> _Connection:
    """An existing file, checked to be one of ours of this schema version with all its tables. NotStarted for
    a file whose creation was interrupted; InterruptedCommit for a hot journal when not `writable` (opened
    writable, SQLite rolls it back)."""
    if not os.path.isfile(path):
        raise StoreError(f"{path}: {'a folder, not a' if os.path.isdir(path) else 'no such'} {kind.what}")
    db = _connect(path, "rw" if writable else "ro", kind)
    try:
        if db.execute("PRAGMA page_count").fetchone()[0] == 0:  # empty, or a creation rolled back
            raise NotStarted(never_created(path, kind))
        found_id = db.execute("PRAGMA application_id").fetchone()[0]
        found_version = db.execute("PRAGMA user_version").fetchone()[0]
        if found_id != kind.application_id:
            other = next((k for k in KINDS if k.application_id == found_id), None)
            raise WrongKind(f"{path}: a {other.what} of this package, not a {kind.what}" if other else
                            f"{path}: not a {kind.what} of this package")
        if found_version != kind.version:
            raise StoreError(f"{path}: {kind.what} schema {found_version}, this code reads {kind.version}")
        tables = {name for (name,) in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        missing = sorted(kind.tables - tables)
        if missing:
            raise StoreError(f"{path}: a {kind.what} of this package without its table(s) {', '.join(missing)}: "
                             f"damaged")
        if db.execute("SELECT COUNT(*) FROM meta").fetchone()[0] == 0:
            data = [t for t in sorted(kind.tables - {"meta"})
                    if db.execute(f"SELECT EXISTS (SELECT 1 FROM {t})").fetchone()[0]]
            if not data:
                raise NotStarted(never_created(path, kind))
            raise StoreError(f"{path}: no meta rows (configuration) beside data in {data[0]}: damaged")
    except BaseException:
        db.close()
        raise
    if writable:
        db.execute("PRAGMA foreign_keys = ON")
    return db


class transaction:
    """`with transaction(db):` BEGIN … COMMIT, or ROLLBACK on error (also when the COMMIT itself fails, e.g.
    on a full disk): the file keeps its last commit."""

    def __init__(self, db: sqlite3.Connection):
        self.db = db

    def __enter__(self):
        self.db.execute("BEGIN IMMEDIATE")

    def __exit__(self, kind, value, traceback):
        if kind is None:
            try:
                self.db.execute("COMMIT")
            except StoreError:
                self._rollback()
                raise
        else:
            self._rollback()
        return False

    def _rollback(self) -> None:
        if self.db.in_transaction:
            try:
                self.db.execute("ROLLBACK")
            except StoreError:
                pass  # the error being raised is the one to report; closing the connection rolls back too


def now() -> str:
    """The time stamps of meta rows ('started', 'resumed', a version change's 'at'): local, to the second."""
    return datetime.datetime.now().isoformat(timespec="seconds")


def _meta(db: sqlite3.Connection) -> dict[str, str]:
    return dict(db.execute("SELECT key, value FROM meta"))


def _reject_constant(name: str):
    raise ValueError(f"{name} is not a number JSON allows")


def parse_json(path: str, text, what: str):
    """A stored JSON value, or StoreError naming the file and `what` (NaN and Infinity are refused)."""
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except (TypeError, ValueError, RecursionError) as error:
        raise StoreError(f"{path}: {what} is not valid JSON ({error})") from None


### One run's results file

class _Store:
    """What every file of this package shares: its lifecycle and its meta rows. Open with `create` (a new
    file), `open` (an existing one) or `open_or_create`, and use in a `with` block: leaving it closes the file
    and releases its write lock (a store opened for writing holds it until then)."""
    KIND: _Kind

    def __init__(self, path: str, connection: sqlite3.Connection, lock: int | None = None):
        self.path, self.db, self.lock = path, connection, lock

    @classmethod
    def create(cls, path: str, meta: dict[str, str], afresh: bool = False):
        """Make a new file (it appears complete, with `meta`, or not at all); refuses to touch an existing one,
        except with `afresh` one whose creation was interrupted (NotStarted)."""
        return cls(path, *_create(path, cls.KIND, meta, afresh))

    @classmethod
    def open(cls, path: str, writable: bool = False, kind: _Kind | None = None):
        """Open an existing file, checking that it is one of ours (of `kind`, by default the store's) with its
        meta rows (StoreError, NotStarted, InterruptedCommit). Writable: under the file's write lock, a hot
        journal rolled back."""
        lock = _lock(path) if writable else None
        try:
            store = cls(path, _open(path, kind or cls.KIND, writable), lock)
        except BaseException:
            _unlock(path, lock)
            raise
        with store.closed_on_error():
            store.check_meta()
        return store

    @classmethod
    def open_or_create(cls, path: str, meta: dict[str, str]) -> tuple:
        """(store, created) for writing: the existing file, or a new one with `meta` (also in place of one
        whose creation was interrupted)."""
        if not os.path.exists(path):
            return cls.create(path, meta), True
        try:
            return cls.open(path, writable=True), False
        except NotStarted:
            return cls.create(path, meta, afresh=True), True

    def close(self) -> None:
        self.db.close()
        _unlock(self.path, self.lock)
        self.lock = None

    def __enter__(self):
        return self

    def __exit__(self, *exception) -> None:
        self.close()

    @contextlib.contextmanager
    def closed_on_error(self):
        """`with store.closed_on_error():` checks on a store being handed out: an error closes it."""
        try:
            yield self
        except BaseException:
            self.close()
            raise

    def check_meta(self) -> None:
        """StoreError unless the meta rows hold a configuration (a JSON object)."""
        self.config()

    def meta(self) -> dict[str, str]:
        return _meta(self.db)

    def config(self) -> dict:
        """The meta row 'config' (evolution.Config's fields) as a dict; StoreError unless a JSON object."""
        meta = self.meta()
        if "config" not in meta:
            raise StoreError(f"{self.path}: no configuration stored (meta row 'config'): damaged")
        config = parse_json(self.path, meta["config"], "its configuration")
        if not isinstance(config, dict):
            raise StoreError(f"{self.path}: its configuration is not a JSON object: damaged")
        return config

    def version_changes(self) -> list:
        """The version changes recorded in meta 'version_changes', oldest first ([] when none)."""
        changes = parse_json(self.path, self.meta().get("version_changes", "[]"), "its meta version_changes")
        return changes if isinstance(changes, list) else []

    def made_with(self) -> dict:
        """The versions (numeric_platform.versions: packages and numeric platform) the file was last written with:
        its last recorded version change, else meta 'versions' ({} when neither was recorded)."""
        changes = self.version_changes()
        made = changes[-1].get("to") if changes and isinstance(changes[-1], dict) else \
            parse_json(self.path, self.meta().get("versions", "{}"), "its meta versions")
        return made if isinstance(made, dict) else {}

    def version_change(self, current: dict, allow: bool, at: str | None = None) -> dict[str, str]:
        """Continuing the file with the `current` versions: {} when it was last written with them; else, with
        `allow` (--allow-version-change), the meta row 'version_changes' that records the change at time `at`,
        and StoreError without it (the results could then differ from an uninterrupted run's)."""
        made = self.made_with()
        if made == current:
            return {}
        changed = ", ".join(f"{name} {made.get(name)} (now {version})" for name, version in current.items()
                            if made.get(name) != version) if made else "versions it did not record"
        if not allow:
            raise StoreError(f"{self.path} was made with {changed}: {self.KIND.continuing} could change its results; "
                             f"pass --allow-version-change to continue it anyway (recorded in the file)")
        return {"version_changes": json.dumps([*self.version_changes(), {"at": at or now(), "from": made,
                                                                          "to": current}])}

    def write_meta(self, rows: dict[str, str]) -> None:
        """Meta rows written now, in one transaction (none: nothing written)."""
        if not rows:
            return
        with transaction(self.db):
            self.db.executemany("INSERT OR REPLACE INTO meta VALUES (?, ?)", sorted(rows.items()))

    def rules(self) -> int:
        """The meta row 'rules': the version of the rules the file was made under (evolution.RULES_VERSION; 1
        before it was recorded)."""
        rules = str(self.meta().get("rules", "1"))
        if not rules.isdigit():
            raise StoreError(f"{self.path}: its rules version {rules!r} is not a number: damaged")
        return int(rules)


class ResultsStore(_Store):
    """One run's results file."""
    KIND = RESULTS

    def __init__(self, *args):
        super().__init__(*args)
        self.pending_meta: dict[str, str] = {}  # meta rows written with the next write (see add_meta_on_write)

    # ### Metadata: configuration, versions, command line

    def add_meta_on_write(self, rows: dict[str, str]) -> None:
        """Meta rows (e.g. 'resumed') written in the same transaction as the next robot or generation, so a
        command refused or stopped before storing anything leaves the file exactly as it was."""
        self.pending_meta.update(rows)

    def _write_pending_meta(self) -> None:
        self.db.executemany("INSERT OR REPLACE INTO meta VALUES (?, ?)", sorted(self.pending_meta.items()))

    def check_integrity(self) -> None:
        """StoreError unless SQLite's quick_check finds every page sound (reads the whole file)."""
        problems = [row[0] for row in self.db.execute("PRAGMA quick_check")]
        if problems != ["ok"]:
            raise StoreError(f"{self.path}: damaged ({problems[0]})")

    # ### Writing

    def add_individual(self, row: dict, evaluations: list[dict], seconds: float, simulation_seconds: float,
                       trajectory: np.ndarray | None = None) -> None:
        """One learned robot with all its evaluations (and its best evaluation's trajectory), in one transaction."""
        with transaction(self.db):
            self._write_pending_meta()
            self.db.execute(
                "INSERT INTO individuals VALUES (:id, :generation, :parent, :genotype, :fitness, :hinges, :parent_distance,"
                " :parent_distance_authors)",
                row,
            )
            self.db.executemany(
                "INSERT INTO evaluations VALUES (?, ?, ?, ?, ?, ?, ?)",
                [(row["id"], e["idx"], e["kind"], json.dumps(e["params"]), e["fitness"],
                  int(e["reason"] == UNSTABLE), e["reason"]) for e in evaluations],
            )
            if trajectory is not None:
                self.db.execute("INSERT INTO trajectories VALUES (?, ?)",
                                (row["id"], np.asarray(trajectory, dtype="<f4").tobytes()))
            self.db.execute("INSERT INTO timings VALUES (?, ?, ?, ?)",
                            (row["generation"], row["id"], seconds, simulation_seconds))
        self.pending_meta = {}

    def complete_generation(self, generation: int, population: list[int], evaluations: int,
                            best: float, mean: float, seconds: float, simulation_seconds: float) -> None:
        """The population at the end of a generation and its summary, in one transaction."""
        with transaction(self.db):
            self._write_pending_meta()
            self.db.executemany("INSERT INTO populations VALUES (?, ?)", [(generation, i) for i in population])
            self.db.execute("INSERT INTO generations VALUES (?, ?, ?, ?)", (generation, evaluations, best, mean))
            self.db.execute("INSERT INTO timings VALUES (?, NULL, ?, ?)", (generation, seconds, simulation_seconds))
        self.pending_meta = {}

    # ### Reading: individuals and populations

    def own_evaluations(self) -> int:
        """Evaluations the run has spent (own and reevaluated; inherited priors are not run)."""
        return self.db.execute("SELECT COUNT(*) FROM evaluations WHERE kind != ?", (INHERITED,)).fetchone()[0]

    def last_generation(self) -> int | None:
        """The last complete generation, or None when not even the initial population is complete."""
        return self.db.execute("SELECT MAX(generation) FROM generations").fetchone()[0]

    def population(self, generation: int) -> list[int]:
        return [i for (i,) in self.db.execute(
            "SELECT individual FROM populations WHERE generation = ? ORDER BY individual", (generation,))]

    def populations(self, up_to: int) -> dict[int, list[int]]:
        """generation -> its members' ids, for generations 0..up_to."""
        members: dict[int, list[int]] = {}
        for g, i in self.db.execute("SELECT generation, individual FROM populations WHERE generation <= ?"
                                    " ORDER BY generation, individual", (up_to,)):
            members.setdefault(g, []).append(i)
        return members

    def first_seen(self) -> list[tuple[int, int]]:
        """(individual, first generation it is a population member in) for every member, in that order."""
        return self.db.execute(
            "SELECT individual, MIN(generation) FROM populations GROUP BY individual ORDER BY 2, 1").fetchall()

    def individual_ids(self) -> list[int]:
        return [i for (i,) in self.db.execute("SELECT id FROM individuals ORDER BY id")]

    def individual(self, individual_id: int) -> dict | None:
        cursor = self.db.execute("SELECT * FROM individuals WHERE id = ?", (individual_id,))
        row = cursor.fetchone()
        if row is None:
            return None
        return dict(zip([c[0] for c in cursor.description], row))

    def genotypes_born(self, up_to: int) -> list[tuple[int, str]]:
        """(id, genotype JSON) of every individual born up to generation `up_to`, by id."""
        return self.db.execute("SELECT id, genotype FROM individuals WHERE generation <= ? ORDER BY id",
                               (up_to,)).fetchall()

    def fitness_by_id(self) -> dict[int, float]:
        return dict(self.db.execute("SELECT id, fitness FROM individuals"))

    def best_individual(self, up_to: int | None = None) -> int | None:
        """The fittest individual's id (the lowest among equals) of those born up to generation `up_to` (None:
        all), None in an empty run."""
        row = self.db.execute("SELECT id FROM individuals WHERE generation <= ? ORDER BY fitness DESC, id LIMIT 1",
                              (2**62 if up_to is None else up_to,)).fetchone()
        return None if row is None else row[0]

    def learned_individuals(self) -> set[int]:
        """Individuals with at least one evaluation of their own (bodies that learned)."""
        return {i for (i,) in self.db.execute(
            "SELECT DISTINCT individual FROM evaluations WHERE kind != ?", (INHERITED,))}

    def evaluations(self, individual_id: int) -> list[dict]:
        cursor = self.db.execute(
            "SELECT idx, kind, params, fitness, failed, reason FROM evaluations WHERE individual = ? ORDER BY idx",
            (individual_id,))
        what = f"individual {individual_id}'s params"
        return [{"idx": idx, "kind": kind, "params": parse_json(self.path, params, what), "fitness": fitness,
                 "failed": bool(failed), "reason": reason} for idx, kind, params, fitness, failed, reason in cursor]

    def trajectory(self, individual_id: int) -> np.ndarray | None:
        """(samples, 3) core trajectory of the robot's best own evaluation; None without hinges."""
        row = self.db.execute("SELECT xyz FROM trajectories WHERE individual = ?", (individual_id,)).fetchone()
        return None if row is None else np.frombuffer(row[0], dtype="<f4").reshape(-1, 3).astype(float)

    def reason_counts(self, up_to: int) -> dict[str, int]:
        """reason -> how many own evaluations (inherited priors are not run) of the individuals born up to
        generation `up_to` scored for that reason."""
        return dict(self.db.execute(
            "SELECT reason, COUNT(*) FROM evaluations JOIN individuals ON individual = id"
            " WHERE kind != ? AND generation <= ? GROUP BY reason", (INHERITED, up_to)))

    # ### Reading: summaries

    def best_born_by_generation(self, up_to: int) -> dict[int, float]:
        """generation -> max fitness of the individuals born in it, for the generations 0..`up_to` with births."""
        return dict(self.db.execute("SELECT generation, MAX(fitness) FROM individuals WHERE generation <= ? "
                                    "GROUP BY generation", (up_to,)))

    def best_and_born(self, up_to: int) -> tuple[float | None, int]:
        """(max fitness, number of individuals) over the individuals born up to generation `up_to`."""
        return self.db.execute(
            "SELECT MAX(fitness), COUNT(*) FROM individuals WHERE generation <= ?", (up_to,)).fetchone()

    def generation_summary(self, generation: int) -> dict | None:
        """The `generations` row of a complete generation: evaluations, best, mean."""
        row = self.db.execute("SELECT evaluations, best, mean FROM generations WHERE generation = ?",
                              (generation,)).fetchone()
        return None if row is None else dict(zip(("evaluations", "best", "mean"), row))

    def offspring_distances(self, up_to: int) -> list[tuple[int, int, int, int, bool]]:
        """(id, parent id, Zhang-Shasha distance, the authors' distance, fitter than the parent) of every
        offspring born up to generation `up_to`, by id."""
        return [(child, parent, distance, authors, bool(fitter)) for child, parent, distance, authors, fitter
                in self.db.execute(
                    "SELECT child.id, child.parent, child.parent_distance, child.parent_distance_authors,"
                    " child.fitness > parent.fitness"
                    " FROM individuals AS child JOIN individuals AS parent ON child.parent = parent.id"
                    " WHERE child.generation <= ? ORDER BY child.id", (up_to,))]

    def simulation_seconds(self) -> float:
        """Time spent inside the simulator by every stored robot."""
        return self.db.execute(
            "SELECT COALESCE(SUM(simulation_seconds), 0) FROM timings WHERE individual IS NOT NULL").fetchone()[0]

    def generation_timings(self) -> list[tuple[int, float, float]]:
        """(generation, wall seconds, seconds inside the simulator) of every complete generation."""
        simulated = dict(self.db.execute("SELECT generation, SUM(simulation_seconds) FROM timings"
                                         " WHERE individual IS NOT NULL GROUP BY generation"))
        return [(g, seconds, simulated.get(g, 0.0)) for g, seconds in self.db.execute(
            "SELECT generation, seconds FROM timings WHERE individual IS NULL ORDER BY generation")]

    def deterministic_dump(self) -> dict[str, list[tuple]]:
        """Every deterministic row of the file, table by table, in key order (what tests compare)."""
        return _dump(self.db, NONDETERMINISTIC_TABLES, NONDETERMINISTIC_META)


def _dump(db: sqlite3.Connection, skip_tables=(), skip_meta=()) -> dict[str, list[tuple]]:
    dump = {}
    for (table,) in db.execute("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name"):
        if table in skip_tables:
            continue
        rows = db.execute(f"SELECT * FROM {table} ORDER BY 1, 2").fetchall()
        if table == "meta":
            rows = [r for r in rows if r[0] not in skip_meta]
        dump[table] = rows
    return dump


### Finding run files

RESULTS_SUFFIX = ".sqlite"
STUDY_SUFFIX = ".study.sqlite"


def study_path(run_path: str) -> str:
    """RUN.sqlite -> RUN.study.sqlite (a run file named otherwise: RUN.ext -> RUN.ext.study.sqlite)."""
    stem = run_path[:-len(RESULTS_SUFFIX)] if run_path.endswith(RESULTS_SUFFIX) else run_path
    return stem + STUDY_SUFFIX


def results_files(patterns: list[str]) -> list[str]:
    """Run files named by folders, files or globs (study files beside them and one-generation study files are
    skipped: `one_generation_files`), sorted, unique."""
    found = []
    for pattern in patterns:
        if os.path.isdir(pattern):
            matches = glob.glob(os.path.join(glob.escape(pattern), "*" + RESULTS_SUFFIX))
        else:
            matches = glob.glob(pattern) or [pattern]  # a missing file is reported by whoever opens it
        found += [m for m in matches if not m.endswith((STUDY_SUFFIX, ONE_GENERATION_SUFFIX))]
    unique = {os.path.realpath(p): p for p in sorted(found)}
    return sorted(unique.values())


def one_generation_files(patterns: list[str]) -> list[str]:
    """One-generation study files (*.onegen.sqlite) named by folders, files or globs, sorted, unique."""
    found = []
    for pattern in patterns:
        if os.path.isdir(pattern):
            found += glob.glob(os.path.join(glob.escape(pattern), "*" + ONE_GENERATION_SUFFIX))
        else:
            found += [m for m in glob.glob(pattern) if m.endswith(ONE_GENERATION_SUFFIX)]
    return sorted({os.path.realpath(p): p for p in found}.values())


### One run's study file (SPEC §11: learning delta, longer budget)

STUDY_APPLICATION_ID = 0x52424F53  # "RBOS": marks a file as a study file of this package
STUDY_SCHEMA_VERSION = 3  # 3: each sample's reason (vocabulary.REASONS); 1 and 2 stored only a failed flag

STUDY_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);   -- run_config; each study's parameters
CREATE TABLE random_robots (           -- learning delta: one row per genotype, committed with its samples
    individual INTEGER PRIMARY KEY,    -- id in the run's individuals table
    best REAL NOT NULL                 -- best of the random controllers (0 for a body without hinges)
);
CREATE TABLE random_samples (          -- params: row idx of stream(config, generation, individual,
    individual INTEGER NOT NULL,       --   RANDOM_CONTROLLERS).random((random, 3 * hinges)), not stored
    idx INTEGER NOT NULL,
    fitness REAL NOT NULL,
    reason TEXT NOT NULL,              -- ok | fell | outlier | unstable (vocabulary.REASONS)
    PRIMARY KEY (individual, idx)
);
CREATE TABLE longer_robots (           -- longer budget: the chosen genotypes, committed with the parameters
    robot INTEGER PRIMARY KEY,         -- 0..robots-1
    individual INTEGER NOT NULL        -- id in the run's individuals table
);
CREATE TABLE longer_samples (          -- one search of one robot is committed in one transaction
    robot INTEGER NOT NULL,
    search TEXT NOT NULL,              -- random | bo
    idx INTEGER NOT NULL,              -- evaluation order, 0..iterations-1
    params TEXT NOT NULL,              -- JSON list of 3*hinges numbers in [0, 1], genotype.gene_ids order
    fitness REAL NOT NULL,
    reason TEXT NOT NULL,              -- ok | fell | outlier | unstable (vocabulary.REASONS)
    PRIMARY KEY (robot, search, idx)
);
"""


STUDY_TABLES = {  # the tables each study of a study file writes (besides its parameters, meta row STUDY)
    "learning-delta": ("random_samples", "random_robots"),
    "longer-budget": ("longer_samples", "longer_robots"),
}

STUDY = _Kind(STUDY_SCHEMA, STUDY_APPLICATION_ID, STUDY_SCHEMA_VERSION, "study file", "rerunning the study",
              "continuing the study")


class StudyStore(_Store):
    """One run's study file. `open_for(run_path, run_config)` creates it or checks it belongs to the run, and
    holds its write lock until closed; `open(path)` reads it (its run is checked by `check`)."""
    KIND = STUDY

    @classmethod
    def open_for(cls, run_path: str, run_config: dict, versions: dict,
                 allow_version_change: bool = False) -> "StudyStore":
        """The run's study file, created with the run's configuration and `versions` (numeric_platform.versions),
        or reopened when it belongs to the run and was last written with `versions` (or allow_version_change:
        the change recorded)."""
        meta = {"run_config": json.dumps(run_config, sort_keys=True), "versions": json.dumps(versions)}
        store, created = cls.open_or_create(study_path(run_path), meta)
        with store.closed_on_error():
            store.check(run_config)
            if not created:
                store.write_meta(store.version_change(versions, allow_version_change))
        return store

    def check_meta(self) -> None:
        """Nothing on opening: `check` compares the stored run configuration with the run's."""

    def check(self, run_config: dict) -> None:
        meta = self.meta()
        if "run_config" not in meta:
            raise StoreError(f"{self.path}: no run configuration stored (meta row 'run_config'): damaged")
        if parse_json(self.path, meta["run_config"], "its run configuration") != run_config:
            raise StoreError(f"{self.path} belongs to another run than the run file beside it: "
                             f"move it away to start the study afresh")

    def parameters(self, study: str, asked: dict) -> dict | None:
        """The parameters the study was started with (None: not started). Resuming with other parameters
        would mix two studies in one file: refused."""
        stored = self.meta().get(study)
        if stored is None:
            return None
        stored = parse_json(self.path, stored, f"its {study} parameters")
        if not isinstance(stored, dict):
            raise StoreError(f"{self.path}: its {study} parameters are not a JSON object: damaged")
        differ = [f"--{k} {stored.get(k)} (asked {v})" for k, v in asked.items() if stored.get(k) != v]
        if differ:
            others = [s for s in STUDY_TABLES if s != study]
            raise StoreError(f"{self.path}: {study} was started with {', '.join(differ)}: repeat those flags to "
                             f"continue it, or add --restart to remove its rows and start it afresh with the new "
                             f"ones (the {' and '.join(others)} rows in the file are kept)")
        return stored

    def clear(self, study: str) -> dict:
        """Remove every row of `study` (its tables of STUDY_TABLES and its parameters), in one transaction,
        leaving the other study's rows as they are: {table: rows removed, "parameters": the stored ones or None}."""
        parameters = self.meta().get(study)
        with transaction(self.db):
            removed = {table: self.db.execute(f"DELETE FROM {table}").rowcount for table in STUDY_TABLES[study]}
            self.db.execute("DELETE FROM meta WHERE key = ?", (study,))
        return {**removed, "parameters": None if parameters is None else parse_json(self.path, parameters,
                                                                                      f"its {study} parameters")}

    def start(self, study: str, parameters: dict, longer_robots: list[tuple[int, int]] = ()) -> None:
        with transaction(self.db):
            self.db.execute("INSERT INTO meta VALUES (?, ?)", (study, json.dumps(parameters, sort_keys=True)))
            self.db.executemany("INSERT INTO longer_robots VALUES (?, ?)", longer_robots)

    def dump(self) -> dict[str, list[tuple]]:
        """Every row of the file, table by table, in key order (what tests compare)."""
        return _dump(self.db)

    # ### Learning delta

    def random_done(self) -> set[int]:
        return {i for (i,) in self.db.execute("SELECT individual FROM random_robots")}

    def add_random(self, individual: int, episodes: list[tuple[float, str]]) -> None:
        """One genotype's random controllers, (fitness, reason) in draw order, in one transaction."""
        with transaction(self.db):
            self.db.execute("INSERT INTO random_robots VALUES (?, ?)",
                            (individual, max((f for f, _ in episodes), default=0.0)))
            self.db.executemany("INSERT INTO random_samples VALUES (?, ?, ?, ?)",
                                [(individual, k, f, reason) for k, (f, reason) in enumerate(episodes)])

    def random_best(self) -> dict[int, float]:
        return dict(self.db.execute("SELECT individual, best FROM random_robots"))

    def random_fitness(self, individual: int) -> list[float]:
        """The fitness of each random controller of one genotype, in draw order."""
        return [f for (f,) in self.db.execute(
            "SELECT fitness FROM random_samples WHERE individual = ? ORDER BY idx", (individual,))]

    # ### Longer budget

    def longer_robots(self) -> dict[int, int]:
        return dict(self.db.execute("SELECT robot, individual FROM longer_robots ORDER BY robot"))

    def longer_done(self) -> set[tuple[int, str]]:
        return set(self.db.execute("SELECT DISTINCT robot, search FROM longer_samples"))

    def add_longer(self, robot: int, search: str, samples: list[tuple[np.ndarray, float, str]]) -> None:
        """One search of one robot, (params, fitness, reason) in evaluation order, in one transaction."""
        with transaction(self.db):
            self.db.executemany("INSERT INTO longer_samples VALUES (?, ?, ?, ?, ?, ?)",
                                [(robot, search, k, json.dumps(x.tolist()), f, reason)
                                 for k, (x, f, reason) in enumerate(samples)])

    def longer_fitness(self) -> dict[tuple[int, str], np.ndarray]:
        """(robot, search) -> fitness in evaluation order, for every search stored."""
        curves: dict[tuple[int, str], list[float]] = {}
        for robot, search, fitness in self.db.execute(
                "SELECT robot, search, fitness FROM longer_samples ORDER BY robot, search, idx"):
            curves.setdefault((robot, search), []).append(fitness)
        return {key: np.array(values) for key, values in curves.items()}

    def longer_samples(self, robot: int, search: str) -> list[tuple[list[float], float]]:
        """(params, fitness) of one search of one robot, in evaluation order."""
        return [(parse_json(self.path, params, f"longer-budget robot {robot}'s params"), fitness)
                for params, fitness in self.db.execute(
            "SELECT params, fitness FROM longer_samples WHERE robot = ? AND search = ? ORDER BY idx",
            (robot, search))]


### The one-generation study's file (its own: it makes its robots rather than reading a run's)

ONE_GENERATION_SUFFIX = ".onegen.sqlite"
ONE_GENERATION_APPLICATION_ID = 0x52424F47  # "RBOG"
ONE_GENERATION_SCHEMA_VERSION = 3  # 3: samples.reason (2 had a failed flag); 2: a pool of parents drawn by
PILOT_SCHEMA_VERSION = 1           # tournament (robots.parent); 1: the pilot's design, every random body bred
                                   # once (read only: data/one-generation)

ONE_GENERATION_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);   -- config, rules, versions, command
CREATE TABLE robots (                  -- one learner of one robot, committed with its samples
    body INTEGER NOT NULL,             -- learner parent: pool index 0..P-1; the others: offspring index 0..M-1
    learner TEXT NOT NULL,             -- parent (a pool body) | none | inherit | reevaluate | random (offspring)
    parent INTEGER,                    -- offspring: pool index of its parent (tournament winner); NULL for the pool
    genotype TEXT NOT NULL,            -- genotype.to_json: the pool body's, or the offspring's
    fitness REAL NOT NULL,             -- best own evaluation (random: best random controller; 0 without hinges)
    hinges INTEGER NOT NULL,
    parent_distance INTEGER,           -- offspring: Zhang-Shasha distance to the parent (NULL for the pool)
    parent_distance_authors INTEGER,   -- offspring: the authors' top-down distance to the parent
    PRIMARY KEY (body, learner)
);
CREATE TABLE samples (
    body INTEGER NOT NULL,
    learner TEXT NOT NULL,
    idx INTEGER NOT NULL,              -- registration order (as evaluations.idx of a run)
    kind TEXT NOT NULL,                -- own | reevaluated | inherited | random
    params TEXT NOT NULL,              -- JSON list of 3*hinges numbers in [0, 1], genotype.gene_ids order
    fitness REAL NOT NULL,
    reason TEXT NOT NULL,              -- ok | fell | outlier | unstable (vocabulary.REASONS)
    PRIMARY KEY (body, learner, idx)
);
"""
# Schema 1 (the pilot) had the same tables without robots.parent (offspring `body` was the child of pool body
# `body`) and with samples.failed (1 if unstable) in place of samples.reason. Such files are read (robots()
# gives parent = body, samples() what reason `failed` tells), never written.

ONE_GENERATION = _Kind(ONE_GENERATION_SCHEMA, ONE_GENERATION_APPLICATION_ID, ONE_GENERATION_SCHEMA_VERSION,
                       "one-generation study file", "rerunning the study", "continuing the study")
ONE_GENERATION_PILOT = replace(ONE_GENERATION, version=PILOT_SCHEMA_VERSION)
PILOT, TOURNAMENT = "pilot", "tournament"  # OneGenerationStore.design of schema 1 and of the others


def _user_version(path: str) -> int | None:
    """PRAGMA user_version of an SQLite file, None if it cannot be read (`_open` then says why)."""
    try:
        db = sqlite3.connect(_uri(path, "ro"), uri=True)
        try:
            return db.execute("PRAGMA user_version").fetchone()[0]
        finally:
            db.close()
    except sqlite3.Error:
        return None


KINDS = (RESULTS, STUDY, ONE_GENERATION)  # every kind of file of this package, for messages


class OneGenerationStore(_Store):
    """One one-generation study: `create(path, meta)`, `open(path, writable)` or `open_or_create`."""
    KIND = ONE_GENERATION

    @classmethod
    def open(cls, path: str, writable: bool = False) -> "OneGenerationStore":
        """An existing study; a pilot's file (schema 1) read-only only."""
        if os.path.isfile(path) and _user_version(path) == PILOT_SCHEMA_VERSION:
            if writable:
                raise StoreError(f"{path}: a study of the pilot's design (schema 1: every random body bred once, "
                                 f"no tournament): it can be analysed, not extended; move it away to start afresh")
            return super().open(path, False, ONE_GENERATION_PILOT)
        return super().open(path, writable)

    @property
    def design(self) -> str:
        """TOURNAMENT (parents drawn from a pool by the EA's tournament) or PILOT (schema 1)."""
        return PILOT if self.db.execute("PRAGMA user_version").fetchone()[0] == PILOT_SCHEMA_VERSION else TOURNAMENT

    def done(self) -> set[tuple[int, str]]:
        return set(self.db.execute("SELECT body, learner FROM robots"))

    def add_robot(self, row: dict, samples: list[dict]) -> None:
        """One learner of one body with all its samples, in one transaction."""
        with transaction(self.db):
            self.db.execute("INSERT INTO robots VALUES (:body, :learner, :parent, :genotype, :fitness, :hinges,"
                            " :parent_distance, :parent_distance_authors)", row)
            self.db.executemany("INSERT INTO samples VALUES (?, ?, ?, ?, ?, ?, ?)",
                                [(row["body"], row["learner"], s["idx"], s["kind"], json.dumps(s["params"]),
                                  s["fitness"], s["reason"]) for s in samples])

    def _robots(self, where: str = "", parameters=()) -> list[dict]:
        """robots rows as dicts; a pilot's file gets parent = body for its offspring (schema 1's design)."""
        parent = "parent" if self.design == TOURNAMENT else "CASE WHEN learner = 'parent' THEN NULL ELSE body END"
        cursor = self.db.execute(f"SELECT body, learner, {parent} AS parent, genotype, fitness, hinges,"
                                 f" parent_distance, parent_distance_authors FROM robots {where}"
                                 f" ORDER BY body, learner", parameters)
        names = [c[0] for c in cursor.description]
        return [dict(zip(names, row)) for row in cursor]

    def robot(self, body: int, learner: str) -> dict | None:
        rows = self._robots("WHERE body = ? AND learner = ?", (body, learner))
        return rows[0] if rows else None

    def robots(self) -> list[dict]:
        """Every stored learner of every body, by body then learner."""
        return self._robots()

    def samples(self, body: int, learner: str) -> list[dict]:
        """One learner's samples in registration order; a pilot's file (schema 1) recorded only whether each
        failed: its reason is then UNSTABLE or None (not recorded)."""
        reason = "reason" if self.design == TOURNAMENT else f"CASE WHEN failed THEN '{UNSTABLE}' END"
        cursor = self.db.execute(f"SELECT idx, kind, params, fitness, {reason} FROM samples WHERE body = ? AND"
                                 f" learner = ? ORDER BY idx", (body, learner))
        return [{"idx": idx, "kind": kind, "params": json.loads(params), "fitness": fitness, "reason": reason}
                for idx, kind, params, fitness, reason in cursor]

    def dump(self) -> dict[str, list[tuple]]:
        """Every deterministic row (the command line and versions left out), table by table (tests compare)."""
        return _dump(self.db, skip_meta=(*NONDETERMINISTIC_META, "versions"))


if __name__ == "__main__":  # run by mistake: say what to run instead (exit 2, as for any misuse)
    import sys
    print("database.py is a module of the package, not a command: "
          "run python reproduce.py (or analysis.py, bench.py, locomotion.py; each with --help)", file=sys.stderr)
    sys.exit(2)
