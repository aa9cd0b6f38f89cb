"""Files a user hands us (capture folders, .cfg files): regular files only, bounded, UTF-8.

A name that is a link to ``/dev/zero``, a FIFO or a directory would make a reader hang or
read forever; a binary file given as text would surface as a ``UnicodeDecodeError``
traceback. These helpers turn each into one :class:`~onboard_agent.errors.UserError` line
naming the file, before anything is read or written.
"""

from __future__ import annotations

import stat
from pathlib import Path

from onboard_agent.errors import UserError

MAX_TEXT_BYTES = 1 << 20
"""The largest text input read (radar.cfg, capture.toml): 1 MiB."""


def regular_file(path: Path, what: str, err: type[UserError] = UserError) -> int:
    """The size in bytes of ``path`` if it is (or links to) a regular file, else ``err``."""
    try:
        st = path.stat()
    except OSError as exc:
        raise err(f"{what} {path}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise err(f"{what} {path}: not a regular file (a device, FIFO, folder or dangling link)")
    return st.st_size


def read_text(path: Path, what: str, err: type[UserError] = UserError) -> str:
    """The UTF-8 text of the regular file ``path`` (at most :data:`MAX_TEXT_BYTES`)."""
    size = regular_file(path, what, err)
    if size > MAX_TEXT_BYTES:
        raise err(f"{what} {path}: {size} bytes; a text file of at most {MAX_TEXT_BYTES} expected")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise err(f"{what} {path}: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise err(
            f"{what} {path}: not UTF-8 text (byte {exc.start} is 0x{data[exc.start]:02x}); "
            "is it a binary file?"
        ) from None
