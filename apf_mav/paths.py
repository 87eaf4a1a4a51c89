"""Where the project's shipped files live (configs, scenario files, schemas)."""

from __future__ import annotations

import os
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def config_dir() -> Path:
    """The ``config/`` folder: ``$APF_MAV_CONFIG_DIR`` if set, else the checkout's."""
    env = os.environ.get("APF_MAV_CONFIG_DIR")
    if env:
        return Path(env)
    return _PACKAGE.parent / "config"


def scenarios_dir() -> Path:
    return config_dir() / "scenarios"


def schemas_dir() -> Path:
    return _PACKAGE / "schemas"
