"""Output files: written whole (a temporary name in the same folder, then an atomic rename) with the
usual permissions (0666 less the umask, as ``open`` gives), JSON without NaN, and output paths
checked before any work is done.

Every writer of the package goes through :func:`atomic_path` (directly or by
:func:`write_atomic` / :func:`write_json`), so an interrupted run leaves the old file or the new
one, never half of one, and no file is left readable by its owner only (``tempfile.mkstemp``
creates 0600).
"""

from __future__ import annotations

import errno
import json
import math
import os
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = ["atomic_path", "write_atomic", "json_safe", "json_bytes", "write_json", "check_writable"]


def _file_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (its folder is created if missing); when the block ends
    without an error it becomes ``path`` (mode 0666 less the umask, renamed atomically),
    otherwise it is removed.

    For writers that need a file name (a zip archive, a validator that reads the file)::

        with atomic_path(out) as tmp:
            write_archive(tmp)
            check(tmp)            # an exception here leaves ``out`` untouched
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, _file_mode())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` whole (:func:`atomic_path`); returns ``path``."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path


def json_safe(value: Any) -> Any:
    """``value`` as JSON-safe data: non-finite floats become None, numpy scalars and arrays
    Python numbers and lists, complex numbers ``[re, im]``, paths strings, mapping keys strings."""
    import numpy as np

    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, complex | np.complexfloating):
        return [json_safe(float(value.real)), json_safe(float(value.imag))]
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, Path):
        return str(value)
    return value


def json_bytes(value: Any, *, indent: int | None = 2) -> bytes:
    """``value`` (through :func:`json_safe`) as JSON text, ending in a newline."""
    return (json.dumps(json_safe(value), indent=indent, allow_nan=False) + "\n").encode()


def write_json(path: str | Path, value: Any, *, indent: int | None = 2) -> Path:
    """Write ``value`` as JSON (:func:`json_bytes`) to ``path`` whole; returns ``path``."""
    return write_atomic(path, json_bytes(value, indent=indent))


def check_writable(path: str | Path, *, name: str, folder: bool = True) -> Path:
    """Check that ``path`` (a folder, or a file with ``folder=False``) can be created and written,
    without creating anything: its nearest existing ancestor must be a folder that accepts a new
    file, and an existing ``path`` must be of the right kind.

    Parameters
    ----------
    name : str
        What to call the path in the message (the option the user typed, e.g. ``--out``).

    Raises
    ------
    flexdesign.errors.ParameterError
        Naming ``name``, the path and the rule broken.
    """
    from .errors import ParameterError

    path = Path(path)
    if path.exists():
        if folder and not path.is_dir():
            raise ParameterError(f"{name}: {path} exists and is not a folder"
                                 + (": it is a file (give a folder)" if path.is_file() else ""))
        if not folder and path.is_dir():
            raise ParameterError(f"{name}: {path} is a folder, not a file")
    probe = path if folder else path.parent
    ancestor = probe
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise ParameterError(f"{name}: cannot create {path}: {ancestor} is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=ancestor):
            pass
    except OSError as exc:
        fs = _file_system(ancestor)
        if fs in _KERNEL_FILE_SYSTEMS or exc.errno == errno.ENOENT:  # the folder exists
            where = f"is on the kernel's {fs} file system, which" if fs in _KERNEL_FILE_SYSTEMS \
                else "is a folder that"
            raise ParameterError(f"{name}: cannot create {path}: {ancestor} {where} accepts no "
                                 f"new files; choose another folder") from None
        raise ParameterError(f"{name}: cannot write into {ancestor} "
                             f"({exc.strerror or exc})") from None
    return path


#: File systems of the kernel's own (``/proc``, ``/sys`` ...): no new files can be made there.
_KERNEL_FILE_SYSTEMS = frozenset({"proc", "sysfs", "cgroup", "cgroup2", "debugfs", "tracefs",
                                  "securityfs", "configfs", "pstore", "bpf", "efivarfs"})


def _file_system(path: Path) -> str | None:
    """The type of the file system ``path`` is on (Linux: /proc/self/mounts), or None."""
    try:
        mounts = Path("/proc/self/mounts").read_text().splitlines()
    except OSError:
        return None
    target, best = os.path.realpath(path), ("", None)
    for line in mounts:
        fields = line.split()
        if len(fields) < 3:
            continue
        point = fields[1].replace("\\040", " ")
        inside = target == point or target.startswith(point.rstrip("/") + "/")
        if inside and len(point) >= len(best[0]):
            best = (point, fields[2])
    return best[1]
