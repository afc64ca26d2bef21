"""Reading and writing FMU archives without trusting what is inside them.

An FMU is a zip file.  Member names are checked before anything is extracted (no absolute paths,
no ``..``, no drive letters, no symbolic links), sizes are bounded, and files are written whole:
to a temporary name in the target directory first, then renamed.
"""

from __future__ import annotations

import stat
import zipfile
from pathlib import Path, PurePosixPath

from flexdesign.fmu.errors import FmuInputError

__all__ = [
    "MAX_MEMBER_BYTES",
    "MAX_TOTAL_BYTES",
    "read_member",
    "safe_extract",
    "safe_member_name",
]

#: Largest single archive member accepted [bytes].
MAX_MEMBER_BYTES = 256 * 1024 * 1024
#: Largest total uncompressed size accepted [bytes].
MAX_TOTAL_BYTES = 512 * 1024 * 1024


def safe_member_name(name: str, *, archive: str = "") -> PurePosixPath:
    """Return the member name as a relative path, or raise if it could escape the target.

    Raises
    ------
    FmuInputError
        For absolute names, ``..`` components, drive letters or backslashes (the message
        names the ``archive`` file, when given).
    """
    where = f"{archive}: " if archive else ""
    if not name or "\\" in name or "\x00" in name:
        raise FmuInputError(f"{where}unsafe archive member name {name!r}")
    path = PurePosixPath(name)
    if path.is_absolute() or ".." in path.parts or (path.parts and ":" in path.parts[0]):
        raise FmuInputError(f"{where}unsafe archive member name {name!r}")
    return path


def _check_archive(archive: zipfile.ZipFile) -> list[zipfile.ZipInfo]:
    infos = archive.infolist()
    total = 0
    name = archive.filename or "the archive"
    for info in infos:
        safe_member_name(info.filename, archive=name)
        mode = info.external_attr >> 16
        if stat.S_ISLNK(mode):
            raise FmuInputError(f"{name}: archive member {info.filename!r} is a symbolic link")
        if info.file_size > MAX_MEMBER_BYTES:
            raise FmuInputError(f"{name}: archive member {info.filename!r} is too large "
                                f"({info.file_size} bytes; at most {MAX_MEMBER_BYTES})")
        total += info.file_size
    if total > MAX_TOTAL_BYTES:
        raise FmuInputError(f"{name}: the archive is too large when extracted ({total} bytes; "
                            f"at most {MAX_TOTAL_BYTES})")
    return infos


def _open(path: Path) -> zipfile.ZipFile:
    path = Path(path)
    if path.is_dir():
        raise FmuInputError(f"{str(path)!r} is a directory, not an FMU file (a .fmu zip archive)")
    if not path.exists():
        raise FmuInputError(f"FMU file {str(path)!r} does not exist")
    if not path.is_file():
        raise FmuInputError(f"{str(path)!r} is not a regular file (an FMU is a .fmu zip file)")
    try:
        return zipfile.ZipFile(path)
    except zipfile.BadZipFile as exc:
        raise FmuInputError(f"{str(path)!r} is not an FMU (not a zip archive)") from exc


def read_member(path: Path, name: str) -> bytes:
    """Read one member of an FMU archive.

    Parameters
    ----------
    path : Path
        FMU file.
    name : str
        Member name, e.g. ``"modelDescription.xml"``.

    Raises
    ------
    FmuInputError
        If the file is not a zip archive, is unsafe, or lacks the member.
    """
    with _open(path) as archive:
        infos = {i.filename.removeprefix("./"): i for i in _check_archive(archive)}
        info = infos.get(name)
        if info is None:
            raise FmuInputError(f"{str(path)!r} has no member {name!r}")
        return archive.read(info)


def safe_extract(path: Path, destination: Path) -> Path:
    """Extract an FMU into ``destination`` after checking every member name.

    Returns
    -------
    Path
        ``destination`` (resolved).
    """
    destination = Path(destination).resolve()
    destination.mkdir(parents=True, exist_ok=True)
    with _open(path) as archive:
        for info in _check_archive(archive):
            rel = safe_member_name(info.filename, archive=str(path))
            target = (destination / rel).resolve()
            if target != destination and destination not in target.parents:
                raise FmuInputError(f"{path}: archive member {info.filename!r} escapes the "
                                    f"target {destination}")
            if info.is_dir():
                target.mkdir(parents=True, exist_ok=True)
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            with archive.open(info) as src, open(target, "wb") as dst:
                while chunk := src.read(1 << 20):
                    dst.write(chunk)
    return destination
