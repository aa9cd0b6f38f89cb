"""Names the user picks for boards, profiles, missions and recordings: names, never paths.

A name matches ``^[a-z0-9][a-z0-9._-]{0,63}$`` (lower case, no ``/``, no leading dot, at
most 64 characters); a file is only ever looked up by a name that passed this check, or in a
registry of the files that exist, so no user string decides where a file is read or written.
"""

from __future__ import annotations

import re
from typing import Annotated

from pydantic import StringConstraints

NAME_PATTERN = r"^[a-z0-9][a-z0-9._-]{0,63}$"
NAME_RE = re.compile(NAME_PATTERN)
NAME_RULE = "1-64 of a-z 0-9 . _ -, starting with a letter or digit"

Name = Annotated[str, StringConstraints(pattern=NAME_PATTERN)]
"""A pydantic field type for such a name."""


def is_name(value: object) -> bool:
    return isinstance(value, str) and NAME_RE.fullmatch(value) is not None
