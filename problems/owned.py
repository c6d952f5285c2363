"""Output a command owns: a marker file it writes beside its output lists the files it wrote, so a
later run of the command replaces or removes exactly those and refuses to touch anything else.

Used by every writer that works in a folder a person chooses (``report --out``, ``report
--keep-run``, ``make-set --out``, ``export-problems --out``): a user's paper folder with its own
figures, a run's manifest or a set's files are never replaced or deleted. Plain Python, here in
``problems`` because every layer (the report included) may import it.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path, PurePosixPath

MARKER = ".graspbench-output.json"


class OwnershipError(Exception):
    """A command would replace a file it did not write; one line."""


def _safe(name: str) -> bool:
    path = PurePosixPath(name)
    return bool(name) and not path.is_absolute() and ".." not in path.parts


def owned(folder: Path, writer: str) -> set[str]:
    """The files (relative paths) ``writer`` recorded in ``folder``'s marker; none without one. A
    marker of another writer, or one that is not ours, is refused."""
    marker = Path(folder) / MARKER
    if not marker.exists():
        return set()
    try:
        data = json.loads(marker.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise OwnershipError(
            f"{marker}: unreadable output marker ({type(err).__name__}); remove it or choose another folder"
        ) from None
    if not isinstance(data, dict) or not isinstance(data.get("files"), list):
        raise OwnershipError(f"{marker}: not a graspbench output marker; choose another folder")
    if data.get("writer") != writer:
        raise OwnershipError(f"{folder}: holds the output of {str(data.get('writer'))!r}, not of {writer!r}; "
                             "choose another folder")
    return {name for name in data["files"] if isinstance(name, str) and _safe(name)}


def claim(folder: Path, writer: str, planned: Iterable[str]) -> set[str]:
    """Check that every planned file is new or ``writer``'s own; returns what it owned before."""
    folder = Path(folder)
    before = owned(folder, writer)
    for name in planned:
        path = folder / name
        if (path.exists() or path.is_symlink()) and name not in before:
            raise OwnershipError(
                f"{path}: exists and was not written by graspbench {writer}; "
                "refusing to replace it (move it away or choose another folder)"
            )
        if path.is_dir():
            raise OwnershipError(f"{path}: is a folder; refusing to replace it")
    return before


def record(folder: Path, writer: str, files: Iterable[str], previous: Iterable[str] = ()) -> None:
    """Remove what ``writer`` wrote before and not this time, then write the marker (atomically)."""
    folder = Path(folder)
    current = sorted(set(files))
    for name in set(previous) - set(current):
        path = folder / name
        if path.is_file() or path.is_symlink():
            path.unlink()
    write_atomic(folder / MARKER, json.dumps({"writer": writer, "files": current}, indent=1) + "\n")


def write_atomic(path: Path, data: str | bytes) -> None:
    """A temporary file beside ``path``, renamed over it: a full disk or a kill leaves the old
    file or none, never half of one. Raises OSError."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data.encode("utf-8") if isinstance(data, str) else data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


__all__ = ["MARKER", "OwnershipError", "claim", "owned", "record", "write_atomic"]
