"""Where the project's shipped files live (configs, models, web assets).

The repository layout is fixed (architecture.md 3): ``configs/``, ``web/`` and ``models/`` sit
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

# Model files: one naming for every reader and writer (ship, inference, the agent, replay,
# the CLI). A flow model is named after the profile it serves, the collision model is one.
COLLISION_MODEL_NAME = "collision"


def flow_model_name(profile_name: str) -> str:
    """``flow_<profile>``: the flow model's name (file stem, model card, run label)."""
    return f"flow_{profile_name}"


def model_file(name: str, models_dir: Path | None = None) -> Path:
    """``<models_dir>/<name>.onnx`` (default ``models/``)."""
    return (MODELS if models_dir is None else models_dir) / f"{name}.onnx"


def flow_model_file(profile_name: str, models_dir: Path | None = None) -> Path:
    """The flow model file serving ``profile_name``."""
    return model_file(flow_model_name(profile_name), models_dir)


def collision_model_file(models_dir: Path | None = None) -> Path:
    """The collision model file."""
    return model_file(COLLISION_MODEL_NAME, models_dir)
