"""Where the project's shipped files live (configs, models, web assets).

The repository layout is fixed (ARCHITECTURE 3): ``configs/``, ``web/`` and ``models/`` sit
beside the packages. ``BATMOBILITY_HOME`` points elsewhere for a relocated install.
"""

from __future__ import annotations

import os
from pathlib import Path

HOME = Path(os.environ.get("BATMOBILITY_HOME", Path(__file__).resolve().parents[1]))
CONFIGS = HOME / "configs"
BOARDS = CONFIGS / "boards"
PROFILES = CONFIGS / "profiles"
MODELS = HOME / "models"
WEB = HOME / "web"
