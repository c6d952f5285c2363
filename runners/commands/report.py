"""``graspbench report RUN [--out DIR] [--compare OTHER_RUN] [--keep-run]``: a run's results as
report.html (self-contained), report.md with figures/*.png, and the tables as tables/*.csv.

RUN and OTHER_RUN are run folders (``results.sqlite``) or a kept run: ``--keep-run`` also writes the
run's results, references and manifest into ``DIR/run/`` (gzipped CSV, a few MB at most), so the
committed ``results/reference`` can be compared with: ``graspbench report MY_RUN --compare
results/reference``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import UsageError

if TYPE_CHECKING:  # pandas and matplotlib load only when the command runs, not with every CLI call
    import pandas as pd


def add_parser(sub: Any) -> None:
    p = sub.add_parser("report", help="turn a run's results into report.html, report.md, figures and CSV tables")
    p.add_argument("run", metavar="RUN", help="a run folder written by 'graspbench run'")
    p.add_argument("--out", metavar="DIR", help="output folder (default: RUN/report)")
    p.add_argument("--compare", metavar="OTHER_RUN",
                   help="another run (or a report folder written with --keep-run) to set beside this one; "
                        "regressions flagged")
    p.add_argument("--keep-run", action="store_true",
                   help="also keep the run's results, references and manifest in DIR/run/ (gzipped CSV) for --compare")
    p.add_argument("--readme", metavar="FILE",
                   help="also write the pick table into FILE between its pick markers (make reference: README.md)")
    p.add_argument("--simulation", metavar="FILE",
                   help="a 'graspbench simulate --out' file: adds section 13, 'Does it hold?'")
    p.set_defaults(handler=run)


def _simulation(path: str | None) -> dict[str, Any] | None:
    """A simulate --out document, checked for the fields the section reads (one line where not)."""
    if not path:
        return None
    try:
        document = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise UsageError(f"--simulation {path}: cannot read it as JSON ({err})") from None
    for key in ("rows", "grasps"):
        if not isinstance(document, dict) or not isinstance(document.get(key), list):
            raise UsageError(f"--simulation {path}: {key}: missing or not a list (not a 'simulate --out' file?)")
    return document


KEPT_DIR = "run"
KEPT_RESULTS = "results.csv.gz"
KEPT_REFS = "refs.csv.gz"


def _kept(run_dir: Path) -> Path | None:
    """The folder of a kept run inside ``run_dir`` (a report folder) or ``run_dir`` itself."""
    for folder in (run_dir / KEPT_DIR, run_dir):
        if (folder / KEPT_RESULTS).is_file():
            return folder
    return None


KEEP_WRITER = "report --keep-run"
KEPT_FILES = (KEPT_RESULTS, KEPT_REFS, "manifest.json")


def adopt_legacy_kept(folder: Path) -> None:
    """A kept run written before the marker existed (results.csv.gz, and no run store beside it):
    its files are taken as --keep-run's own."""
    from graspbench.problems.owned import MARKER, record

    from ..store import DB_NAME

    if not (folder / MARKER).exists() and (folder / KEPT_RESULTS).is_file() and not (folder / DB_NAME).exists():
        record(folder, KEEP_WRITER, [name for name in KEPT_FILES if (folder / name).is_file()])


def keep_run(results: pd.DataFrame, refs: pd.DataFrame | None, manifest: dict[str, Any], out_dir: Path) -> Path:
    """Write a run as ``out_dir/run/``: results and references as gzipped CSV, the manifest as JSON.
    Only a kept run's own files (its marker's) are replaced: another run's manifest is refused."""
    import gzip
    import io
    import json

    from graspbench.problems.owned import claim, record, write_atomic

    folder = Path(out_dir) / KEPT_DIR
    adopt_legacy_kept(folder)
    before = claim(folder, KEEP_WRITER, KEPT_FILES)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    # mtime 0: the same run gives the same bytes, so a committed reference diffs cleanly
    for name, frame in ((KEPT_RESULTS, results), (KEPT_REFS, refs)):
        if frame is None:
            continue
        buffer = io.BytesIO()
        with gzip.GzipFile(fileobj=buffer, mode="wb", mtime=0) as handle:
            handle.write(frame.to_csv(index=False).encode("utf-8"))
        write_atomic(folder / name, buffer.getvalue())
        written.append(name)
    write_atomic(folder / "manifest.json", json.dumps(manifest, indent=2, sort_keys=True, default=str) + "\n")
    record(folder, KEEP_WRITER, [*written, "manifest.json"], before)
    return folder


def load_run(run_dir: Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    """The run's tidy results table and manifest, from the run store or a kept run."""
    import json

    import pandas as pd

    from ..store import DB_NAME, StoreError, load_results

    kept = _kept(Path(run_dir))
    if not (Path(run_dir) / DB_NAME).is_file() and kept is not None:
        try:
            results = pd.read_csv(kept / KEPT_RESULTS, keep_default_na=True, low_memory=False)
            path = kept / "manifest.json"
            manifest = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
        except (OSError, ValueError) as err:
            raise StoreError(f"{kept}: unreadable kept run: {err}") from None
        return results, dict(manifest)
    results, manifest = load_results(run_dir)
    return results, dict(manifest or {})


def load_refs(run_dir: Path) -> pd.DataFrame | None:
    """The store's reference optima (for the report's bracket), or None where the folder has none."""
    import sqlite3
    from contextlib import closing

    import pandas as pd

    from ..store import DB_NAME, REF_NAMES, checked_refs

    db_path = Path(run_dir) / DB_NAME
    kept = _kept(Path(run_dir))
    if not db_path.is_file():
        if kept is None or not (kept / KEPT_REFS).is_file():
            return None
        try:
            return pd.read_csv(kept / KEPT_REFS)
        except (OSError, ValueError):
            return None
    try:
        with closing(sqlite3.connect(f"{db_path.resolve().as_uri()}?mode=ro", uri=True, timeout=30)) as db:
            rows = checked_refs(db, db_path)  # a StoreError where one was changed in place
    except sqlite3.DatabaseError:
        return None
    return pd.DataFrame.from_records(rows, columns=REF_NAMES.split(", "), coerce_float=True)


def _refs(path: str) -> pd.DataFrame | None:
    from ..store import StoreError

    try:
        return load_refs(Path(path))
    except StoreError as err:
        raise UsageError(f"{path!r} is not a readable run folder: {err}") from None


def _load(path: str) -> tuple[pd.DataFrame, dict[str, Any]]:
    from ..store import StoreError

    run_dir = Path(path)
    if not run_dir.is_dir():
        raise UsageError(f"no run folder {path!r}")
    try:
        return load_run(run_dir)
    except (OSError, StoreError) as err:
        raise UsageError(f"{path!r} is not a readable run folder: {err}") from None


def _write_readme(readme: Path, text: str, out: Path) -> None:
    import pandas as pd
    from graspbench.problems.owned import write_atomic
    from graspbench.report.pick import replace_pick

    try:
        picks = pd.read_csv(out / "tables" / "pick.csv")
        write_atomic(readme, replace_pick(text, picks).encode("utf-8"))
    except (OSError, ValueError) as err:
        raise UsageError(f"--readme {readme}: cannot write the pick table: {err}") from None
    print(f"wrote the pick table into {readme}")


def run(args: argparse.Namespace) -> int:
    import shlex

    from graspbench.problems.owned import OwnershipError, claim
    from graspbench.report import Run, write_report

    out = Path(args.out) if args.out else Path(args.run) / "report"
    command = f"graspbench report {shlex.quote(args.run)} --out {shlex.quote(str(out))}"
    if args.compare:
        command += f" --compare {shlex.quote(args.compare)}"
    if args.keep_run:
        command += " --keep-run"
    readme = Path(args.readme) if args.readme else None
    if readme is not None:
        from graspbench.report.pick import README_BEGIN, README_END

        try:
            readme_text = readme.read_text(encoding="utf-8")
        except OSError as err:
            raise UsageError(f"--readme {args.readme}: cannot read it: {err.strerror or err}") from None
        if README_BEGIN not in readme_text or README_END not in readme_text:
            raise UsageError(f"--readme {args.readme}: no pick markers ({README_BEGIN} ... {README_END})")
    if args.simulation:
        command += f" --simulation {shlex.quote(args.simulation)}"
    results, manifest = _load(args.run)
    this = Run(results, manifest, Path(args.run).name, _refs(args.run), command, _simulation(args.simulation))
    other = None
    if args.compare:
        other_results, other_manifest = _load(args.compare)
        other = Run(other_results, other_manifest, Path(args.compare).name, _refs(args.compare))

    existing = out
    while not existing.exists() and existing.parent != existing:
        existing = existing.parent
    if not existing.is_dir():
        raise UsageError(f"--out {out}: {existing} is not a folder")
    try:
        if args.keep_run:  # refused before anything is written
            adopt_legacy_kept(out / KEPT_DIR)
            claim(out / KEPT_DIR, KEEP_WRITER, KEPT_FILES)
        files = write_report(this, out, other)
        kept = keep_run(results, this.refs, manifest, out) if args.keep_run else None
    except OwnershipError as err:
        raise UsageError(str(err)) from None
    except OSError as err:
        raise UsageError(f"--out {out}: cannot write the report: {err.strerror or err}") from None
    if readme is not None:
        _write_readme(readme, readme_text, out)
    figures, tables = len(files.figures), len(files.tables)
    counts = f"{figures} figure{'' if figures == 1 else 's'}, {tables} CSV table{'' if tables == 1 else 's'}"
    print(f"wrote {files.html} and {files.markdown} ({counts})")
    if kept is not None:
        size = sum(p.stat().st_size for p in kept.iterdir() if p.is_file())
        print(f"kept the run in {kept} ({size / 2**20:.1f} MB): 'graspbench report RUN --compare {out}' reads it")
    for regression in files.regressions:
        print(f"regression: {' '.join(regression.split())}")  # one line, whatever a plugin named itself
    return 0
