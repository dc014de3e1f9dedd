"""The results store: one SQLite file per run (SPEC §8–10: what a run produced, and what resume needs).

Start reading at `SCHEMA`; `ResultsStore` wraps it with one method per thing the experiment stores.
Every write is one transaction, so a run killed at any moment (SIGKILL included) leaves a file that
holds every complete individual and every complete generation, and nothing half-written:

- `individuals` row and its `evaluations` rows are committed together as soon as a robot has learned;
- a generation's `population` and its `generations` summary are committed together when it ends.

Everything except the `timings` table and the `meta` rows `started`, `command` and `resumed` is a
deterministic function of the run's configuration, so a resumed run and an uninterrupted one hold identical data
(`deterministic_dump` is what the tests compare).
"""
from __future__ import annotations

import json
import os
import sqlite3

APPLICATION_ID = 0x52424F31  # "RBO1": marks a file as one of ours (PRAGMA application_id)
SCHEMA_VERSION = 1

SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);      -- config, versions, command line
CREATE TABLE individuals (
    id INTEGER PRIMARY KEY,          -- assigned at birth: initial robots 0..P-1, then in birth order
    generation INTEGER NOT NULL,     -- generation of birth (0 = initial population)
    parent INTEGER,                  -- NULL for the initial population
    genotype TEXT NOT NULL,          -- genotype.to_json
    fitness REAL NOT NULL,           -- best own evaluation (0 for a body without hinges)
    hinges INTEGER NOT NULL,         -- number of genotype hinges (D = 3 * hinges)
    parent_distance INTEGER          -- tree edit distance to the parent's genotype
);
CREATE TABLE evaluations (
    individual INTEGER NOT NULL REFERENCES individuals(id),
    idx INTEGER NOT NULL,            -- order in which the learner registered the sample
    kind TEXT NOT NULL,              -- own | reevaluated | inherited (a prior: the parent's value, not run)
    params TEXT NOT NULL,            -- JSON list of 3*hinges numbers in [0, 1], genotype.gene_ids order
    fitness REAL NOT NULL,
    failed INTEGER NOT NULL,         -- 1: the physics went unstable (fitness 0); falling off and outliers give 0 unflagged
    PRIMARY KEY (individual, idx)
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

NONDETERMINISTIC_TABLES = ("timings",)
NONDETERMINISTIC_META = ("started", "command", "resumed")


class StoreError(Exception):
    """A results file that cannot be used: unreadable, foreign, or not matching the request."""


def already_exists(path: str) -> str:
    return f"{path} already exists: pass --resume to continue it, or choose another --out"


def _connect(path: str) -> sqlite3.Connection:
    try:
        connection = sqlite3.connect(path, isolation_level=None)  # explicit transactions only
        connection.execute("PRAGMA foreign_keys = ON")
        return connection
    except sqlite3.Error as error:
        raise StoreError(f"{path}: cannot open as SQLite ({error})") from None


class ResultsStore:
    """One run's results file. Open with `create` (new file) or `open` (existing one)."""

    def __init__(self, path: str, connection: sqlite3.Connection):
        self.path = path
        self.db = connection

    # ### Opening

    @classmethod
    def create(cls, path: str, meta: dict[str, str]) -> "ResultsStore":
        """Make a new results file; refuses to touch an existing one."""
        if os.path.exists(path):
            raise StoreError(already_exists(path))
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        db = _connect(path)
        db.executescript(f"BEGIN; {SCHEMA} PRAGMA application_id = {APPLICATION_ID};"
                         f" PRAGMA user_version = {SCHEMA_VERSION}; COMMIT;")
        with transaction(db):
            db.executemany("INSERT INTO meta VALUES (?, ?)", sorted(meta.items()))
        return cls(path, db)

    @classmethod
    def open(cls, path: str, writable: bool = False) -> "ResultsStore":
        """Open an existing results file, checking that it is one of ours."""
        if not os.path.isfile(path):
            raise StoreError(f"{path}: no such results file")
        uri = f"file:{os.path.abspath(path)}?mode={'rw' if writable else 'ro'}"
        try:
            db = sqlite3.connect(uri, uri=True, isolation_level=None)
            application_id = db.execute("PRAGMA application_id").fetchone()[0]
            version = db.execute("PRAGMA user_version").fetchone()[0]
        except sqlite3.Error as error:
            raise StoreError(f"{path}: not a readable results file ({error})") from None
        if application_id != APPLICATION_ID:
            raise StoreError(f"{path}: not a results file of this package")
        if version != SCHEMA_VERSION:
            raise StoreError(f"{path}: results schema {version}, this code reads {SCHEMA_VERSION}")
        return cls(path, db)

    def close(self) -> None:
        self.db.close()

    # ### Metadata: configuration, versions, command line

    def meta(self) -> dict[str, str]:
        return dict(self.db.execute("SELECT key, value FROM meta"))

    def config(self) -> dict:
        return json.loads(self.meta()["config"])

    def set_meta(self, key: str, value: str) -> None:
        with transaction(self.db):
            self.db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, value))

    # ### Writing

    def add_individual(self, row: dict, evaluations: list[dict], seconds: float, simulation_seconds: float) -> None:
        """One learned robot with all its evaluations, in one transaction."""
        with transaction(self.db):
            self.db.execute(
                "INSERT INTO individuals VALUES (:id, :generation, :parent, :genotype, :fitness, :hinges, :parent_distance)",
                row,
            )
            self.db.executemany(
                "INSERT INTO evaluations VALUES (?, ?, ?, ?, ?, ?)",
                [(row["id"], e["idx"], e["kind"], json.dumps(e["params"]), e["fitness"], int(e["failed"]))
                 for e in evaluations],
            )
            self.db.execute("INSERT INTO timings VALUES (?, ?, ?, ?)",
                            (row["generation"], row["id"], seconds, simulation_seconds))

    def complete_generation(self, generation: int, population: list[int], evaluations: int,
                            best: float, mean: float, seconds: float, simulation_seconds: float) -> None:
        """The population at the end of a generation and its summary, in one transaction."""
        with transaction(self.db):
            self.db.executemany("INSERT INTO populations VALUES (?, ?)", [(generation, i) for i in population])
            self.db.execute("INSERT INTO generations VALUES (?, ?, ?, ?)", (generation, evaluations, best, mean))
            self.db.execute("INSERT INTO timings VALUES (?, NULL, ?, ?)", (generation, seconds, simulation_seconds))

    # ### Reading

    def own_evaluations(self) -> int:
        """Evaluations the run has spent (own and reevaluated; inherited priors are not run)."""
        return self.db.execute("SELECT COUNT(*) FROM evaluations WHERE kind != 'inherited'").fetchone()[0]

    def last_generation(self) -> int | None:
        """The last complete generation, or None when not even the initial population is complete."""
        return self.db.execute("SELECT MAX(generation) FROM generations").fetchone()[0]

    def population(self, generation: int) -> list[int]:
        return [i for (i,) in self.db.execute(
            "SELECT individual FROM populations WHERE generation = ? ORDER BY individual", (generation,))]

    def individual(self, individual_id: int) -> dict | None:
        cursor = self.db.execute("SELECT * FROM individuals WHERE id = ?", (individual_id,))
        row = cursor.fetchone()
        if row is None:
            return None
        return dict(zip([c[0] for c in cursor.description], row))

    def evaluations(self, individual_id: int) -> list[dict]:
        cursor = self.db.execute(
            "SELECT idx, kind, params, fitness, failed FROM evaluations WHERE individual = ? ORDER BY idx",
            (individual_id,))
        return [{"idx": idx, "kind": kind, "params": json.loads(params), "fitness": fitness, "failed": bool(failed)}
                for idx, kind, params, fitness, failed in cursor]

    def deterministic_dump(self) -> dict[str, list[tuple]]:
        """Every deterministic row of the file, table by table, in key order (what tests compare)."""
        dump = {}
        for (table,) in self.db.execute("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name"):
            if table in NONDETERMINISTIC_TABLES:
                continue
            rows = self.db.execute(f"SELECT * FROM {table} ORDER BY 1, 2").fetchall()
            if table == "meta":
                rows = [r for r in rows if r[0] not in NONDETERMINISTIC_META]
            dump[table] = rows
        return dump


class transaction:
    """`with transaction(db):` BEGIN … COMMIT, or ROLLBACK on error."""

    def __init__(self, db: sqlite3.Connection):
        self.db = db

    def __enter__(self):
        self.db.execute("BEGIN IMMEDIATE")

    def __exit__(self, kind, value, traceback):
        self.db.execute("COMMIT" if kind is None else "ROLLBACK")
        return False
