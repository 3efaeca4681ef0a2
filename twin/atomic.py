"""Atomic file writes: a reader (or a process killed mid-write) sees the old file or the new one,
never half of one.

The one recipe the project uses everywhere: write to a temporary file in the destination's own folder
(so the rename never crosses a file system), fsync it, make it world-readable and `os.replace` it onto
the destination; on any error remove the temporary file and re-raise.

    with atomic_path(out, suffix=".png") as tmp:   # suffix for writers that go by the extension
        figure.savefig(tmp)
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

FILE_MODE = 0o644  # results, configs and checkpoints are for everyone on the machine to read


@contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp", fsync: bool = True) -> Iterator[Path]:
    """Yield a temporary path next to `path` (creating the folder) for the caller to write and close;
    on normal exit it replaces `path`, on an exception it is removed and the exception re-raised.

    The temporary file already exists (empty, hidden: `.<name>.<random><suffix>`). `fsync=False`
    skips the flush to disk, for many small files whose loss on a power cut is acceptable.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        if fsync:
            _fsync(tmp)
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """Yield a temporary folder next to `path` for the caller to fill; on normal exit it is renamed
    to `path` (which must not exist yet), on an exception it is removed with all it holds."""
    path = Path(path)
    if path.exists():
        raise FileExistsError(f"{path} already exists")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}."))
    try:
        yield tmp
        os.chmod(tmp, 0o755)
        os.rename(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_text_atomic(path: str | Path, text: str, fsync: bool = True) -> Path:
    """Write `text` (UTF-8) to `path` atomically; returns `path` as a Path."""
    path = Path(path)
    with atomic_path(path, fsync=fsync) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def write_json_atomic(path: str | Path, data: Any, indent: int | None = 2) -> Path:
    """Write `data` as JSON with a final newline to `path` atomically; returns `path` as a Path.
    The JSON is encoded before the file is touched, so data that is not JSON leaves `path` as it was."""
    return write_text_atomic(path, json.dumps(data, indent=indent) + "\n")


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
