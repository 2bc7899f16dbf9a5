"""Atomic file writes: a file is either complete or absent, never half written.

A write goes to a temporary file beside its target (`.NAME.XXXXXXXX.tmp`; recordings use
`.partial`) and is renamed into place; a process killed mid-write leaves the temporary file,
which `remove_temporary_files` clears at the start of the next run in that folder."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np


def atomic_write_with(path, write) -> None:
    """Call write(handle) on a temporary file beside `path`, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the file ordinary permissions
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_savez(path, **arrays: np.ndarray) -> None:
    """np.savez to `path` atomically (the name is used as given)."""
    atomic_write_with(path, lambda handle: np.savez(handle, **arrays))


def atomic_write_text(path, text: str) -> None:
    """Write text to `path` atomically."""
    atomic_write_with(path, lambda handle: handle.write(text.encode()))


def atomic_write_json(path, obj) -> None:
    """Write JSON (indented, sorted keys) to `path` atomically."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


TEMPORARY_SUFFIXES = (".tmp", ".partial")
"""Endings of the temporary files of interrupted writes (`atomic_write_with`, `capsim.loop.record`)."""


def remove_temporary_files(folder) -> list[Path]:
    """Delete the temporary files (hidden, ending in TEMPORARY_SUFFIXES) that interrupted writes
    left anywhere under `folder`; returns them. A missing folder has none."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = [p for p in folder.rglob(".*") if p.name.endswith(TEMPORARY_SUFFIXES) and p.is_file()]
    for path in found:
        path.unlink(missing_ok=True)
    return found
