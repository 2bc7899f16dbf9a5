"""File I/O shared by every wing: atomic writes, and .npz reads that refuse pickles.

Atomic file writes: a file is either complete or absent, never half written.

A write goes to a temporary file beside its target (`.NAME.XXXXXXXX.tmp`; recordings use
`.partial`) and is renamed into place; `atomic_write_set` renames several only once all of them
are written. A failed or interrupted write removes its temporary file; a process killed
mid-write leaves it, and `remove_temporary_files` (a folder) or `remove_temporaries_of` (one
target) clears it at the start of the next run. A failed write raises OSError naming its target.

`load_arrays` reads an .npz file with allow_pickle=False and turns whatever a damaged, truncated
or foreign file raises into one ValueError with a one-line reason.
"""

from __future__ import annotations

import glob
import io
import json
import os
import tempfile
import zipfile
import zlib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

__all__ = ["TEMPORARY_SUFFIXES", "atomic_savez", "atomic_torch_save", "atomic_write_json", "atomic_write_set",
           "atomic_write_text", "atomic_write_with", "json_text", "load_arrays", "remove_temporaries_of",
           "remove_temporary_files", "torch_bytes"]

Writer = Callable[[io.BufferedWriter], object]


def _staged(path: Path, write: Writer) -> Path:
    """Call write(handle) on a temporary file beside `path`, synced to disk; returns its name. On
    any failure the temporary file is removed, and an OSError without a file name gets `path`."""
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
    except OSError as error:
        Path(tmp).unlink(missing_ok=True)
        if error.filename is None and error.errno is not None:
            raise OSError(error.errno, error.strerror, str(path)) from error
        raise
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return Path(tmp)


def atomic_write_set(files: Mapping[str | Path, bytes | str | Writer]) -> None:
    """Write several files as a set, each given as its bytes, its text or a write(handle): each goes
    to a temporary file beside its target, and only once every one is written are they renamed
    into place. If any fails (a full disk) or is interrupted, the temporary files are removed and
    no target is touched."""
    staged: list[tuple[Path, Path]] = []
    try:
        for path, content in files.items():
            staged.append((_staged(Path(path), _writer(content)), Path(path)))
        for tmp, path in staged:
            os.replace(tmp, path)
    finally:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)


def _writer(content: bytes | str | Writer) -> Writer:
    if callable(content):
        return content
    data = content.encode() if isinstance(content, str) else content
    return lambda handle: handle.write(data)


def atomic_write_with(path, write: Writer) -> None:
    """Call write(handle) on a temporary file beside `path`, then rename it into place."""
    atomic_write_set({path: write})


def atomic_savez(path, **arrays: np.ndarray) -> None:
    """np.savez to `path` atomically (the name is used as given)."""
    atomic_write_with(path, lambda handle: np.savez(handle, **arrays))


def atomic_write_text(path, text: str) -> None:
    """Write text to `path` atomically."""
    atomic_write_set({path: text})


def json_text(obj) -> str:
    """obj as the JSON capsim writes: indented, keys sorted, a final newline."""
    return json.dumps(obj, indent=2, sort_keys=True) + "\n"


def atomic_write_json(path, obj) -> None:
    """Write JSON (`json_text`) to `path` atomically."""
    atomic_write_text(path, json_text(obj))


def torch_bytes(obj) -> bytes:
    """`torch.save` of obj into memory: torch's writer turns a failed write into RuntimeErrors
    chained to the OSError, so the bytes are made first and written as a plain file."""
    import torch

    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def atomic_torch_save(path, obj) -> None:
    """torch.save of obj to `path` atomically; a failed write is a plain OSError naming `path`."""
    atomic_write_set({path: torch_bytes(obj)})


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


def remove_temporaries_of(path) -> list[Path]:
    """Delete the temporary files that interrupted atomic writes of `path` left beside it; returns them."""
    path = Path(path)
    if not path.parent.is_dir():
        return []
    found = [p for p in path.parent.glob(f".{glob.escape(path.name)}.*.tmp") if p.is_file()]
    for tmp in found:
        tmp.unlink(missing_ok=True)
    return found


def load_arrays(source, keys: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """The arrays of an .npz file (a path or a binary file object): all of them, or `keys`. Pickled
    objects are refused unread (allow_pickle=False). A damaged, truncated or foreign file, or one
    without a key, is a ValueError whose message is the reason in one line; FileNotFoundError
    where there is no file."""
    try:
        with np.load(source, allow_pickle=False) as data:
            return {key: data[key] for key in (data.files if keys is None else keys)}
    except FileNotFoundError:
        raise
    except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile, zlib.error) as error:
        if "pickle" in str(error):  # numpy's advice to allow pickles is not repeated
            raise ValueError("it holds pickled Python objects, refused unread") from None
        if isinstance(error, KeyError):
            raise ValueError(f"it has no array {error}") from None
        raise ValueError(" ".join(str(error).split()) or type(error).__name__) from None
