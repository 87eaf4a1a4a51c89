"""Where the project's shipped files live: package data found through ``importlib.resources``.

Everything the commands read by name is installed with the package (``pip install .``
puts it in site-packages, next to the code), so every command works from any directory
without a source checkout::

    apf_mav/data/config/      companion.toml, sitl.toml, router.toml, the deployment
                              examples, zenoh-secure-example.toml, apf-mav.service
    apf_mav/data/scenarios/   the paper's scenario files (``apf-mav scenario run NAME``)
    apf_mav/data/demo/        multi-vehicle demo scenarios (``apf-mav demo --scenario``)
    apf_mav/schemas/          the track message's JSON Schema

A user reaches the shipped configs with ``apf-mav config list|show|path NAME`` (copy one
to ``/etc/apf-mav/`` and edit it there); nothing is read from the current directory
unless a path is given.
"""

from __future__ import annotations

import atexit
import functools
from contextlib import ExitStack
from importlib import resources
from pathlib import Path

_extracted = ExitStack()  # only used when the package is imported from a zip
atexit.register(_extracted.close)


class DataFileError(LookupError):
    """A shipped file asked for by a name that is not shipped; the message lists the names."""


@functools.cache
def package_root() -> Path:
    """The installed ``apf_mav`` package folder, as a real file-system path."""
    ref = resources.files("apf_mav")
    return ref if isinstance(ref, Path) else _extracted.enter_context(resources.as_file(ref))


def data_dir() -> Path:
    return package_root() / "data"


def config_dir() -> Path:
    """The shipped configs (``apf_mav/data/config``)."""
    return data_dir() / "config"


def scenarios_dir() -> Path:
    """The shipped scenario files (``apf_mav/data/scenarios``)."""
    return data_dir() / "scenarios"


def demo_scenarios_dir() -> Path:
    """The multi-vehicle demo scenarios (``apf_mav/data/demo``)."""
    return data_dir() / "demo"


def schemas_dir() -> Path:
    return package_root() / "schemas"


def names_in(folder: Path, suffix: str = ".toml") -> list[str]:
    """The names (file stems) of the ``suffix`` files in ``folder``, sorted."""
    return sorted(p.stem for p in folder.glob(f"*{suffix}")) if folder.is_dir() else []


def shipped_config_files() -> list[str]:
    """The file names of the shipped configs (``companion.toml``, ``apf-mav.service``...)."""
    folder = config_dir()
    return sorted(p.name for p in folder.iterdir() if p.is_file()) if folder.is_dir() else []


def shipped_config(name: str) -> Path:
    """A shipped config by file name, with or without ``.toml`` (``companion``,
    ``apf-mav.service``).

    Raises
    ------
    DataFileError
        No such shipped file; the message lists the names there are.
    """
    files = shipped_config_files()
    for cand in (name, f"{name}.toml"):
        if cand in files:
            return config_dir() / cand
    raise DataFileError(f"no shipped config {name!r}; shipped: {', '.join(files) or '(none)'}")
