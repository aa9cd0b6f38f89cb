"""Files the station writes are whole or absent: a temporary file in the same folder, written
and fsync'ed, then renamed over the target (a crash leaves the old file or the new one, never
half of either). Secret files are created 0600 and an existing one that others can read is
tightened to 0600 with a warning."""

from __future__ import annotations

import contextlib
import logging
import os
import stat
import tempfile
from pathlib import Path

log = logging.getLogger(__name__)
PRIVATE = 0o600


def write_atomic(path: Path, text: str, mode: int = 0o644) -> None:
    """Replace ``path`` with ``text`` (UTF-8) atomically; the file gets ``mode``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def make_private(path: Path) -> bool:
    """Force an existing secret file to 0600; True (and a warning) if it was readable or
    writable by group or others."""
    mode = stat.S_IMODE(path.stat().st_mode)
    if mode & 0o077 == 0:
        return False
    os.chmod(path, PRIVATE)
    log.warning(
        "%s was mode %04o (readable by other users); set to 0600. Anyone who could read it "
        "may hold its secrets: rotate them if that matters.",
        path,
        mode,
    )
    return True
