"""Crash-safe file writing: a result file is either its old or its new content, never half."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to a temporary file beside ``path``, sync it, then rename it over ``path``.

    The folder is created if needed; the file gets mode 0644. Returns the path.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


def atomic_write_json(path: str | os.PathLike[str], data: Any, **dumps: Any) -> Path:
    """:func:`atomic_write_text` of ``json.dumps(data, indent=1, allow_nan=False, **dumps)``.

    NaN or inf in ``data`` raise ``ValueError`` (they are not JSON) before anything is written.
    """
    options = {"indent": 1, "allow_nan": False, **dumps}
    return atomic_write_text(path, json.dumps(data, **options) + "\n")


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary sibling of ``path`` (same suffix) for a writer that takes a file name; it
    replaces ``path`` when the block ends without an error, and is removed when it raises."""
    p = Path(path)
    tmp = p.with_name(f".{p.stem}.tmp{p.suffix}")
    try:
        yield tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, p)
