"""Atomic output files: written beside the target, then moved into place."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from planner.errors import InputError


def atomic_write(path: str | Path, write: Callable[[str], None], what: str) -> Path:
    """Call ``write(tmp_path)`` then move the temporary file onto ``path``.

    A failure (or Ctrl-C) at any point leaves ``path`` as it was and removes the temporary
    file. A missing or unwritable folder is an :class:`InputError` naming ``what``.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{what}: folder {str(folder)!r} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix or ".tmp",
                                   dir=folder)
    except OSError as exc:
        raise InputError(f"{what}: cannot write in {str(folder)!r}: {exc.strerror}") from None
    os.close(fd)
    try:
        write(tmp)
        # mkstemp makes the file private (0600); an output gets what a plain open() gives.
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _umask() -> int:
    """The process's umask: from /proc on Linux, else by setting it and putting it back
    (os.umask has no read-only form; that briefly changes it for other threads)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def checked_output(flag: str, value: str | None, example: str) -> Path | None:
    """Check an output path before any work: not empty, not a folder, its folder exists and
    takes a new file (probed with a temporary file, removed at once)."""
    if value is None:
        return None
    if not value.strip():
        raise InputError(f"{flag}: empty path; give a file name such as {example}")
    path = Path(value).expanduser()
    if path.is_dir():
        raise InputError(f"{flag}: {value!r} is a folder; give a file name in it, such as "
                         f"{str(path / example)!r}")
    folder = path.parent
    if not folder.is_dir():
        raise InputError(f"{flag}: folder {str(folder)!r} does not exist")
    probe_writable(flag.lstrip("-"), folder)
    return path


def probe_writable(flag: str, folder: Path) -> None:
    """InputError naming ``flag`` unless ``folder`` takes a new file (probed with a temporary
    file, removed at once)."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".planner-probe.", dir=folder)
    except OSError as exc:
        raise InputError(f"{flag}: cannot write in {str(folder)!r}: "
                         f"{exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(probe)
