"""The run store: a folder holding ``results.sqlite`` (stdlib sqlite3, WAL) and ``manifest.json``.

- ``results``: one row per (family, case, problem_id, method, options, faces, pyramid,
  trajectory_step), every metric, status, message, timing and iteration count (the tidy table's
  columns, ``RESULT_COLUMNS``). The case is part of the key: one problem in two cases (a set's copy
  of a family's grasp, the first state of two trajectories) is two rows.
- ``refs``: the reference optima of each problem (``faces = 0, pyramid = 'exact'`` for the cone).
- ``problems``: each problem's JSON document, so a run can be re-solved exactly.
- ``tasks_done``: finished tasks; a task's rows and its mark are committed in one transaction, so
  a SIGKILL loses at most the tasks in flight and ``--resume`` skips exactly what is stored.
- ``manifest.json``: written atomically (temporary file, fsync, rename).
A lock file (``fcntl.flock``) keeps a second run off the same store.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import math
import os
import sqlite3
import tempfile
from collections.abc import Iterable, Mapping
from contextlib import closing
from pathlib import Path
from typing import Any

from graspbench.problems.contract import CONTRACT_NAMES, RESULT_ROW, ROW_NAMES
from graspbench.problems.model import one_line

DB_NAME = "results.sqlite"
MANIFEST_NAME = "manifest.json"
LOCK_NAME = ".lock"
# A run folder's own files: no command but ``run`` writes them (export refuses them as targets).
PROTECTED_NAMES = (DB_NAME, f"{DB_NAME}-wal", f"{DB_NAME}-shm", f"{DB_NAME}-journal", MANIFEST_NAME, LOCK_NAME)
SQLITE_HEADER = b"SQLite format 3\x00"
CONFIG_META = "config"  # the meta key holding the sweep's effective configuration (what --resume continues)

# The row is declared once, in problems.contract; these are its SQLite columns, the tidy table's
# contract (in order: the report reads exactly these) and then the store's bookkeeping extras.
SQLITE_TYPES = {"text": "TEXT", "integer": "INTEGER", "real": "REAL", "bool": "INTEGER"}
RESULT_COLUMNS: list[tuple[str, str]] = [(c.name, SQLITE_TYPES[c.kind]) for c in RESULT_ROW if c.contract]
EXTRA_COLUMNS: list[tuple[str, str]] = [(c.name, SQLITE_TYPES[c.kind]) for c in RESULT_ROW if not c.contract]
CONTRACT = list(CONTRACT_NAMES)
ALL_COLUMNS = list(ROW_NAMES)
NO_STEP = -1  # trajectory_step in the database for static problems (NULLs would not be unique)
# A row's key. Stores of before the case was part of it (keyed by problem_id onwards) are read by
# report and export, and refused by a resume: its rows would overwrite each other there.
KEY_COLUMNS = ("family", "case", "problem_id", "method", "options", "faces", "pyramid", "trajectory_step")


class StoreError(Exception):
    """The store cannot be used (locked, missing, or not a graspbench store); one line."""


CHECKSUM = "row_checksum"  # the store's own column: a hash of the row's stored values (not in the table read)


def row_checksum(values: Iterable[Any]) -> str:
    """A hash of a row's stored values (``ALL_COLUMNS``, as SQLite holds them): a page damaged in
    place changes a value and no longer matches, whatever SQLite's own check says."""
    # Numbers as floats: SQLite's column affinity may hand back 0 stored into a REAL as 0.0.
    text = json.dumps([repr(float(v)) if isinstance(v, int | float) else v for v in values], default=str)
    return hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:32]


def _schema() -> str:
    columns = ",\n  ".join(
        f'"{name}" {kind}' for name, kind in [*RESULT_COLUMNS, *EXTRA_COLUMNS, (CHECKSUM, "TEXT")]
    )
    return f"""
CREATE TABLE IF NOT EXISTS results (
  {columns},
  PRIMARY KEY ({", ".join(f'"{name}"' for name in KEY_COLUMNS)})
);
CREATE TABLE IF NOT EXISTS refs (
  problem_id TEXT, faces INTEGER, pyramid TEXT, status TEXT, objective REAL, message TEXT, {CHECKSUM} TEXT,
  PRIMARY KEY (problem_id, faces, pyramid)
);
CREATE TABLE IF NOT EXISTS problems (problem_id TEXT PRIMARY KEY, name TEXT, family TEXT, document TEXT);
CREATE TABLE IF NOT EXISTS tasks_done (task_key TEXT PRIMARY KEY);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT);
"""


class RunLock:
    """An exclusive, non-blocking lock on a run folder, held while a run writes it."""

    def __init__(self, run_dir: Path) -> None:
        self.path = Path(run_dir) / LOCK_NAME
        self.handle: Any = None

    def acquire(self) -> RunLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        handle = open(self.path, "a+")  # noqa: SIM115 - held open for the run's duration
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            raise StoreError(
                f"another graspbench run is writing {self.path.parent}; wait for it or use another --out"
            ) from None
        self.handle = handle
        return self

    def release(self) -> None:
        if self.handle is not None:
            fcntl.flock(self.handle, fcntl.LOCK_UN)
            self.handle.close()
            self.handle = None


class Store:
    def __init__(self, run_dir: str | Path) -> None:
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        path = self.dir / DB_NAME
        existed = path.exists()
        if existed:
            _check_store_file(path)
        try:
            # isolation_level=None: transactions are explicit, one per finished task.
            self.db = sqlite3.connect(path, isolation_level=None, timeout=30)
        except sqlite3.Error as err:
            raise StoreError(f"{path}: cannot open the store: {err}") from None
        try:
            if existed:
                # A truncated or damaged store is refused before anything is added to it.
                # A truncated or damaged store, or a row changed in place, is refused before a resume adds to it.
                _check_integrity(self.db, path)
                tables = {name for (name,) in self.db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
                if tables and "results" not in tables:
                    raise StoreError(f"{path}: a SQLite database but not a graspbench store")
                if tables:
                    self._check_schema(path)
                    _check_rows(self.db.execute("SELECT * FROM results"), path)
                    checked_refs(self.db, path)
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=NORMAL")  # durable against a killed process
            self.db.executescript(_schema())
        except sqlite3.Error as err:
            self.db.close()
            raise StoreError(f"{path}: {_sqlite_reason(err)}") from None
        except StoreError:
            self.db.close()
            raise

    def close(self) -> None:
        self.db.close()

    def _check_schema(self, path: Path) -> None:
        """A store of another row key is refused for writing (``report`` and ``export`` still read it)."""
        info = self.db.execute("PRAGMA table_info(results)").fetchall()
        key = tuple(name for _, name, _, _, _, pk in sorted(info, key=lambda c: c[5]) if pk)
        missing = [name for name in ALL_COLUMNS if info and name not in {c[1] for c in info}]
        if key == KEY_COLUMNS and missing:
            raise StoreError(
                f"{path}: a store of an older layout (no column {missing[0]!r}); it cannot be resumed: start a new "
                "run with another --out (report and export still read it)"
            )
        if key != KEY_COLUMNS:
            raise StoreError(
                f"{path}: a store of an older layout (rows keyed by {', '.join(key) or 'nothing'}, not by their case); "
                "it cannot be resumed: start a new run with another --out (report and export still read it)"
            )
        missing = [name for name, _ in RESULT_COLUMNS if name not in {column[1] for column in info}]
        if missing:  # a column added since (limit_violation, of the contact models): rows would not fit
            raise StoreError(
                f"{path}: a store of an older layout (no {', '.join(missing)} column); it cannot be resumed: "
                "start a new run with another --out (report and export still read it)"
            )

    # --- writing ---

    def add_problems(self, problems: Iterable[tuple[str, str, str, str]]) -> None:
        with self._transaction():
            self.db.executemany("INSERT OR IGNORE INTO problems VALUES (?, ?, ?, ?)", list(problems))

    def add_refs(self, refs: Iterable[Mapping[str, Any]]) -> None:
        rows = [(r["problem_id"], r["faces"], r["pyramid"], r["status"], r["objective"], r["message"]) for r in refs]
        rows = [(*row, row_checksum(row)) for row in rows]
        with self._transaction():
            insert = f"INSERT OR REPLACE INTO refs ({REF_NAMES}, {CHECKSUM}) VALUES (?, ?, ?, ?, ?, ?, ?)"
            self.db.executemany(insert, rows)

    def commit_task(self, task_key: str, rows: list[Mapping[str, Any]], done: bool = True) -> None:
        """A task's rows and its done-mark, atomically. Without ``done`` (a cell lost to a fault of
        the machinery) the rows are stored unmarked: --resume runs the task again and replaces them."""
        names = ", ".join(f'"{c}"' for c in [*ALL_COLUMNS, CHECKSUM])
        marks = ", ".join("?" for _ in range(len(ALL_COLUMNS) + 1))
        values = []
        for row in rows:
            stored = tuple(_to_db(c, row.get(c)) for c in ALL_COLUMNS)
            values.append((*stored, row_checksum(stored)))
        with self._transaction():
            self.db.executemany(f"INSERT OR REPLACE INTO results ({names}) VALUES ({marks})", values)
            if done:
                self.db.execute("INSERT OR REPLACE INTO tasks_done VALUES (?)", (task_key,))
            else:
                self.db.execute("DELETE FROM tasks_done WHERE task_key = ?", (task_key,))

    def set_meta(self, key: str, value: Any) -> None:
        with self._transaction():
            self.db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, json.dumps(value, default=str)))

    def get_meta(self, key: str) -> Any:
        """A meta value, or None when absent or unreadable."""
        row = self.db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        if row is None:
            return None
        try:
            return json.loads(row[0])
        except (TypeError, ValueError):
            return None

    def recorded_config(self) -> dict[str, Any] | None:
        """The sweep configuration this store was started with (``meta.config``; stores written
        before it existed kept it inside ``meta.manifest``), or None."""
        config = self.get_meta(CONFIG_META)
        if config is None:
            manifest = self.get_meta("manifest")
            config = manifest.get("config") if isinstance(manifest, dict) else None
        return config if isinstance(config, dict) else None

    def _transaction(self) -> Any:
        store = self

        class _Tx:
            def __enter__(self) -> None:
                store.db.execute("BEGIN IMMEDIATE")

            def __exit__(self, kind: Any, *rest: Any) -> None:
                store.db.execute("ROLLBACK" if kind else "COMMIT")

        return _Tx()

    # --- reading ---

    def done_tasks(self) -> set[str]:
        return {key for (key,) in self.db.execute("SELECT task_key FROM tasks_done")}

    def refs(self) -> dict[str, dict[str, Any]]:
        out = {}
        for pid, faces, pyramid, status, objective, message in checked_refs(self.db, self.dir / DB_NAME):
            out[f"{pid}|{faces}|{pyramid}"] = {"status": status, "objective": objective, "message": message}
        return out

    def count_results(self) -> int:
        return int(self.db.execute("SELECT COUNT(*) FROM results").fetchone()[0])


def _sqlite_reason(err: sqlite3.Error) -> str:
    text = str(err)
    if "not a database" in text or "malformed" in text:
        return f"the store is damaged or not a SQLite file ({text})"
    if "readonly" in text or "read-only" in text:
        return f"the store is on read-only media ({text})"
    return text


def _check_store_file(path: Path) -> None:
    """A regular file starting with SQLite's header (an empty file is a store not yet written)."""
    if not path.is_file():
        raise StoreError(f"{path}: not a regular file")
    try:
        with path.open("rb") as handle:
            head = handle.read(len(SQLITE_HEADER))
    except OSError as err:
        raise StoreError(f"{path}: cannot read: {err.strerror or err}") from None
    if head and head != SQLITE_HEADER:
        raise StoreError(f"{path}: not a graspbench store (not a SQLite file)")


def _to_db(column: str, value: Any) -> Any:
    if column == "trajectory_step" and value is None:
        return NO_STEP
    if column in ("family", "case") and value is None:
        return ""  # key columns: NULLs would not be unique
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


# --- the manifest ----------------------------------------------------------------------------------


def write_manifest(run_dir: str | Path, manifest: Mapping[str, Any]) -> None:
    """Atomically: a crash leaves the old manifest or the new one, never half of one."""
    run_dir = Path(run_dir)
    fd, tmp = tempfile.mkstemp(prefix=".manifest-", suffix=".tmp", dir=run_dir)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            json.dump(manifest, handle, indent=2, sort_keys=True, default=str)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, run_dir / MANIFEST_NAME)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_manifest(run_dir: str | Path) -> dict[str, Any]:
    """The manifest, {} when there is none; one that is not a JSON object (with an object
    ``config``) is a StoreError."""
    path = Path(run_dir) / MANIFEST_NAME
    if not path.exists():
        return {}
    if not path.is_file():
        raise StoreError(f"{path}: not a regular file")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as err:
        raise StoreError(f"{path}: unreadable manifest: {one_line(str(err))}") from None
    if not isinstance(manifest, dict):
        raise StoreError(f"{path}: the manifest is not a JSON object")
    if not isinstance(manifest.get("config", {}), dict):
        raise StoreError(f"{path}: the manifest's config is not a JSON object")
    return manifest


def check_overwrite(run_dir: Path) -> None:
    """``run --overwrite`` discards a run's store and manifest, and only a run's: a folder whose
    ``manifest.json`` is not a run's (a problem set's), or whose store is not graspbench's where no
    run's manifest vouches for it (a damaged run store may be replaced), is refused."""
    db_path, manifest_path = run_dir / DB_NAME, run_dir / MANIFEST_NAME
    if manifest_path.exists() or manifest_path.is_symlink():
        try:
            manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError, RecursionError):
            manifest = None
        if isinstance(manifest, dict) and "config" in manifest and "format" not in manifest:
            return
        raise StoreError(
            f"--overwrite: {manifest_path} is not a graspbench run's manifest; "
            "refusing to delete it (choose another --out)"
        )
    if not db_path.exists():
        return
    try:
        _check_store_file(db_path)
        with closing(sqlite3.connect(f"{db_path.resolve().as_uri()}?mode=ro", uri=True, timeout=30)) as db:
            tables = {name for (name,) in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    except (StoreError, sqlite3.Error):
        tables = {"unknown"}
    if tables and "results" not in tables:
        raise StoreError(
            f"--overwrite: {db_path} is not a graspbench store; refusing to delete it (choose another --out)"
        )


# --- loading and export ----------------------------------------------------------------------------


def load_results(run_dir: str | Path) -> tuple[Any, dict[str, Any]]:
    """The tidy table (a pandas DataFrame with the contract's columns first, one row per cell) and
    the manifest. ``trajectory_step`` is NaN for static problems; ``warm`` is bool."""
    import pandas as pd

    run_dir = Path(run_dir)
    db_path = run_dir / DB_NAME
    if not db_path.is_file():
        raise StoreError(f"{run_dir} holds no graspbench run ({DB_NAME} missing)")
    _check_store_file(db_path)
    frame = _read_results(db_path, pd)
    # A store of an older schema lacks the columns added since: each is read as its declared
    # default. Only a row's identity cannot be made up.
    for column in RESULT_ROW:
        if column.name in frame.columns:
            continue
        if column.required and column.contract and column.default is None:
            raise StoreError(f"{db_path}: not a graspbench store (no column {column.name!r})")
        frame[column.name] = column.default
    for column in RESULT_ROW:
        name = column.name
        if column.kind in ("real", "integer"):
            frame[name] = pd.to_numeric(frame[name], errors="coerce").astype(float)
        if name == "trajectory_step":  # NaN for a static problem
            frame[name] = frame[name].where(frame[name] != NO_STEP)
        elif column.kind == "integer":  # optional counts are NA where a fault left none
            frame[name] = frame[name].astype("int64" if column.required else "Int64")
        elif column.kind == "bool" and column.default is not None:
            frame[name] = frame[name].fillna(int(column.default)).astype(bool)
        elif column.kind == "bool":  # True, False or None (unknown)
            frame[name] = frame[name].map({1: True, 0: False}).astype(object)
    return frame[ALL_COLUMNS], read_manifest(run_dir)


def _read_results(db_path: Path, pd: Any) -> Any:
    """The results table, opened read-only (never written, never locked against a running sweep),
    after SQLite's integrity check and each row's checksum. On read-only media SQLite cannot make
    the WAL index: the file is then read as immutable."""
    last: Exception | None = None
    for flags in ("mode=ro", "mode=ro&immutable=1"):
        try:
            with closing(sqlite3.connect(f"{db_path.resolve().as_uri()}?{flags}", uri=True, timeout=30)) as db:
                _check_integrity(db, db_path)
                cursor = db.execute("SELECT * FROM results ORDER BY rowid")
                names = [d[0] for d in cursor.description]
                rows = _check_rows(cursor, db_path, names)
                frame = pd.DataFrame.from_records(rows, columns=names, coerce_float=True)
                return frame.drop(columns=[CHECKSUM], errors="ignore")
        except sqlite3.Error as err:
            last = err
            if "unable to open" not in str(err) and "readonly" not in str(err):
                break
    raise StoreError(f"{db_path}: {_sqlite_reason(last)}") from None  # type: ignore[arg-type]


REF_NAMES = "problem_id, faces, pyramid, status, objective, message"


def checked_refs(db: sqlite3.Connection, path: Path) -> list[tuple]:
    """The refs table's rows (its six columns), each checked against its checksum where the store
    has them: a reference optimum changed in place would judge every later cell against it."""
    names = {row[1] for row in db.execute("PRAGMA table_info(refs)")}
    if CHECKSUM not in names:
        return db.execute(f"SELECT {REF_NAMES} FROM refs").fetchall()
    rows = []
    for number, (*row, mark) in enumerate(db.execute(f"SELECT {REF_NAMES}, {CHECKSUM} FROM refs"), 1):
        if mark != row_checksum(row):
            raise StoreError(
                f"{path}: reference {number} does not match its checksum (the store is damaged); it cannot be trusted"
            )
        rows.append(tuple(row))
    return rows


def _check_integrity(db: sqlite3.Connection, path: Path) -> None:
    verdict = db.execute("PRAGMA integrity_check(1)").fetchone()[0]
    if verdict != "ok":
        raise StoreError(f"{path}: the store is damaged ({one_line(str(verdict))}); it cannot be trusted")


def _check_rows(cursor: Any, path: Path, names: list[str] | None = None) -> list[tuple]:
    """Every row of ``cursor`` whose checksum matches its values (stores of before the checksum
    have none to check); a row that does not is a StoreError."""
    names = names or [d[0] for d in cursor.description]
    rows = cursor.fetchall()
    if CHECKSUM not in names or any(name not in names for name in ALL_COLUMNS):
        return rows
    where = [names.index(name) for name in ALL_COLUMNS]
    mark = names.index(CHECKSUM)
    for number, row in enumerate(rows, 1):
        if row[mark] != row_checksum(row[i] for i in where):
            raise StoreError(
                f"{path}: row {number} of the results does not match its checksum (the store is damaged); "
                "it cannot be trusted"
            )
    return rows


def check_export_target(target: Path) -> None:
    """Refuse an export target that is a folder or any run's own file (store, manifest, lock) or
    any SQLite database: an export never overwrites what a run wrote."""
    if target.is_dir():
        raise StoreError(f"--out {target}: is a folder; give a file name")
    resolved = target.resolve()
    folder = resolved.parent
    is_run_folder = any((folder / name).exists() for name in (DB_NAME, MANIFEST_NAME))
    if resolved.name in PROTECTED_NAMES and is_run_folder:
        raise StoreError(f"--out {target}: is a run's own file; export elsewhere")
    if resolved.is_file():
        try:
            with resolved.open("rb") as handle:
                head = handle.read(len(SQLITE_HEADER))
        except OSError:
            head = b""
        if head == SQLITE_HEADER:
            raise StoreError(f"--out {target}: is a SQLite database (a run store?); export elsewhere")
        if not _is_export(resolved):
            raise StoreError(
                f"--out {target}: exists and is not a table graspbench exported; refusing to replace it "
                "(move it away or choose another file)"
            )
    if not folder.is_dir():
        raise StoreError(f"--out {target}: no folder {folder}")


def _is_export(path: Path) -> bool:
    """An earlier export's file: its header (CSV) or its columns (Parquet) are the row's, in order."""
    try:
        with path.open("rb") as handle:
            head = handle.read(4)
            if head == b"PAR1":
                import pyarrow.parquet as pq

                return list(pq.read_schema(path).names) == ALL_COLUMNS
            handle.seek(0)
            first = handle.readline(1 << 16).decode("utf-8").rstrip("\r\n")
    except (OSError, UnicodeDecodeError, ValueError, ImportError):
        return False
    return first == ",".join(ALL_COLUMNS)


def export(run_dir: str | Path, fmt: str, out: str | Path | None = None) -> Path:
    if fmt not in ("csv", "parquet"):
        raise StoreError(f"unknown export format {fmt!r}; choose csv or parquet")
    target = Path(out) if out else Path(run_dir) / f"results.{fmt}"
    check_export_target(target)
    frame, _ = load_results(run_dir)
    if fmt == "parquet":
        frame = frame.astype({"status_correct": "boolean"})
    try:
        if target.exists() and not target.is_file():  # a device or pipe (/dev/stdout): written in place
            _write_table(frame, fmt, target)
            return target
        # A temporary file renamed over the target: a full disk or a kill leaves the old file or none.
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}-", suffix=".tmp", dir=target.resolve().parent)
        os.close(fd)
        try:
            _write_table(frame, fmt, Path(tmp))
            os.replace(tmp, target)
        finally:
            Path(tmp).unlink(missing_ok=True)
    except OSError as err:
        raise StoreError(f"--out {target}: cannot write: {err.strerror or err}") from None
    return target


def _write_table(frame: Any, fmt: str, path: Path) -> None:
    if fmt == "csv":
        frame.to_csv(path, index=False)
    else:
        frame.to_parquet(path, index=False)
