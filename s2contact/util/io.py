"""Atomic file output and generation locks: a reader never sees a half-written table, record or
shard, and two processes never generate the same folder at once; inside `cached_only`, nothing is
generated at all (a status read)."""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path
from typing import TYPE_CHECKING

from filelock import FileLock, Timeout

if TYPE_CHECKING:
    import numpy as np
    import pandas as pd

TMP_INFIX = ".tmp-"  # temporary folders are ``.<name>.tmp-<random>`` beside their target


log = logging.getLogger(__name__)
_CACHED_ONLY: ContextVar[bool] = ContextVar("cached_only", default=False)


class NotGenerated(LookupError):
    """A folder the code inside `cached_only` needs is not generated yet."""


@contextmanager
def cached_only() -> Iterator[None]:
    """Run the block without generating anything: a generated folder it needs and that is not
    there raises `NotGenerated` naming it (e.g. ``bench.sweep --status``, which must run nothing)."""
    token = _CACHED_ONLY.set(True)
    try:
        yield
    finally:
        _CACHED_ONLY.reset(token)


def may_generate(folder: str | os.PathLike[str]) -> None:
    """Called by every generator before it generates `folder`: `NotGenerated` inside `cached_only`."""
    if _CACHED_ONLY.get():
        raise NotGenerated(f"{folder} is not generated yet")


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write `text` to `path` through a temporary file in the same folder and `os.replace`."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write `data` to `path` through a temporary file in the same folder and `os.replace`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; results are for everyone to read
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


@contextmanager
def write_dir_atomic(root: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary sibling folder to fill; it replaces `root` when the block ends, and is deleted
    if the block raises, so `root` is always complete or absent. An old `root` is renamed aside
    (a temporary of its own, which `remove_stale_temporaries` removes if a kill leaves it) before
    the new one takes its name, and deleted after, so no kill leaves it half deleted."""
    root = Path(root)
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=root.parent, prefix=f".{root.name}{TMP_INFIX}"))
    old = None
    try:
        yield tmp
        if root.exists() or root.is_symlink():
            old = root.with_name(f".{root.name}{TMP_INFIX}old-{uuid.uuid4().hex[:8]}")  # a name nothing holds
            os.replace(root, old)
        os.replace(tmp, root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and not (root.exists() or root.is_symlink()):
            os.replace(old, root)  # the new one never took its name: the old stays
        raise
    if old is not None:
        _remove(old)


def remove_stale_temporaries(root: str | os.PathLike[str]) -> list[Path]:
    """Delete what writers killed mid-write left beside `root`: temporary folders of
    `write_dir_atomic` (``.<name>.tmp-*``). Call it only while holding `root`'s generation lock, so no
    live writer's folder is taken. Returns what was removed."""
    root = Path(root)
    stale = sorted(root.parent.glob(f".{root.name}{TMP_INFIX}*")) if root.parent.is_dir() else []
    for path in stale:
        _remove(path)
    return stale


def _remove(path: Path) -> None:
    """Delete `path`: a folder with what it holds, or a file or link (never what a link points to)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def read_json_index(path: str | os.PathLike[str], missing: str) -> dict:
    """The JSON object in `path`; a missing file raises `MissingFile` with `missing` appended,
    invalid JSON a `LoaderError` naming the file."""
    from s2contact.util.safe_pickle import LoaderError, MissingFile

    path = Path(path)
    if not path.is_file():
        raise MissingFile(f"{path}: {missing}")

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise LoaderError(f"{path}: not valid JSON ({err})") from err
    except OSError as err:
        raise LoaderError(f"{path}: cannot be read ({err.strerror or err})") from err
    if not isinstance(data, dict):
        raise LoaderError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def read_npy(path: str | os.PathLike[str], what: str, mmap: bool = True) -> np.ndarray:
    """One ``.npy`` array of a folder a loader reads (memory-mapped unless `mmap` is False, no
    pickled objects); `MissingFile` or `LoaderError` naming the file and the folder's kind `what`."""
    import numpy as np

    from s2contact.util.safe_pickle import LoaderError, MissingFile

    path = Path(path)
    if not path.is_file():
        raise MissingFile(f"{path}: missing array of the {what}")
    try:
        return np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
    except (ValueError, OSError, EOFError) as err:
        raise LoaderError(f"{path}: unreadable or truncated array ({err})") from err


COMMIT_COLUMNS = ("commit", "commits")  # git hashes: text, though "33501e513373" parses as a float (inf)


def read_csv_checked(path: str | os.PathLike[str], columns: tuple[str, ...] = ()) -> pd.DataFrame:
    """The table in the CSV `path`, with at least the `columns`; a `LoaderError` naming the file
    when it cannot be read, is empty or lacks one (a stale file from an older command, say). Its
    `COMMIT_COLUMNS` are read as text."""
    import pandas as pd

    from s2contact.util.safe_pickle import LoaderError

    try:
        df = pd.read_csv(path, dtype=dict.fromkeys(COMMIT_COLUMNS, str))
    except (pd.errors.EmptyDataError, pd.errors.ParserError, UnicodeDecodeError) as err:
        raise LoaderError(f"{path}: not a readable CSV table ({' '.join(str(err).split())})") from err
    except OSError as err:
        raise LoaderError(f"{path}: cannot be read ({err.strerror or err})") from err
    missing = [c for c in columns if c not in df.columns]
    if missing or df.empty:
        what = f"lacks column(s) {', '.join(missing)}" if missing else "has no rows"
        raise LoaderError(f"{path}: {what}; write it again with the command that made it")
    return df


def lock_file(path: str | os.PathLike[str]) -> Path:
    """The generation lock of `path`: its hidden sibling ``.<name>.lock``."""
    path = Path(path)
    return path.with_name(f".{path.name}.lock")


@contextmanager
def generation_lock(folder: str | os.PathLike[str]) -> Iterator[None]:
    """Hold `folder`'s generation lock, the hidden sibling file ``.<name>.lock`` (an ``flock``, so
    across processes and hosts of a shared file system; the file stays, as deleting a lock file
    races its next holder): a second process that wants the same generated folder (two torchrun
    ranks, two sweep workers) waits here, says so, and then loads what the first one wrote instead
    of racing it."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    lock = FileLock(lock_file(folder))
    try:
        lock.acquire(timeout=0)
    except Timeout:
        log.warning("waiting for another process that generates %s", folder)  # shown even where logging is not set up
        lock.acquire()
    try:
        yield
    finally:
        lock.release()
