"""Issue 11: no import cycles among apf_mav and sitl (``tools/import_cycles.py``), and the
checker finds one when there is one."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[2]


def _checker() -> ModuleType:
    spec = importlib.util.spec_from_file_location("import_cycles", ROOT / "tools" /
                                                  "import_cycles.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_project_has_no_import_cycles() -> None:
    ic = _checker()
    edges = ic.graph(ROOT)
    assert len(edges) > 150 and "apf_mav.companion.tick" in edges
    assert ic.cycles(edges) == []


def test_a_function_level_import_back_is_a_cycle_but_a_type_checking_one_is_not(
        tmp_path: Path) -> None:
    ic = _checker()
    pkg = tmp_path / "sitl"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from sitl.b import B\n")
    (pkg / "b.py").write_text("B = 1\n\ndef f():\n    from sitl import a\n    return a\n")
    (pkg / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                              "    from sitl.d import D\n")
    (pkg / "d.py").write_text("from sitl.c import TYPE_CHECKING\n")
    assert ic.cycles(ic.graph(tmp_path)) == [["sitl.a", "sitl.b"]]
