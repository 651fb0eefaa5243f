"""The import-cycle counter (scripts/import_cycles.py) checked on tiny packages written for the test."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("import_cycles", ROOT / "scripts" / "import_cycles.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


cycles_of = _script()


def write_package(root: Path, name: str, modules: dict[str, str]) -> str:
    """Write package `name` under `root` with `modules` (module name -> source); return its name."""
    package = root / name
    package.mkdir()
    (package / "__init__.py").write_text('"""A package written by a test."""\n')
    for module, source in modules.items():
        (package / f"{module}.py").write_text(source)
    return name


@pytest.fixture
def packages(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def test_two_modules_importing_each_other_are_one_cycle(packages: Path, capsys) -> None:
    name = write_package(
        packages,
        "cyclic_pkg",
        {
            "a": "from cyclic_pkg import b\n",
            "b": "def late():\n    from cyclic_pkg import a  # inside a function: still an import\n",
            "c": "from cyclic_pkg import a\n",  # imports into the cycle, is not part of it
        },
    )
    assert cycles_of.import_cycles(name) == [["cyclic_pkg.a", "cyclic_pkg.b"]]
    assert cycles_of.main([name]) == 1
    out = capsys.readouterr().out
    assert "cycle 1 (2 modules): cyclic_pkg.a, cyclic_pkg.b" in out
    assert "cyclic_pkg.a -> cyclic_pkg.b -> cyclic_pkg.a" in out
    assert "cyclic_pkg.b:2:" in out and "1 import cycle(s)" in out


def test_type_checking_imports_and_longer_loops_count(packages: Path) -> None:
    name = write_package(
        packages,
        "typed_pkg",
        {
            "a": "from typed_pkg import b\n",
            "b": "from typed_pkg import c\n",
            "c": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from typed_pkg import a\n",
            "d": "from typed_pkg import e\n",
            "e": "import typed_pkg.d\n",
        },
    )
    assert cycles_of.import_cycles(name) == [
        ["typed_pkg.a", "typed_pkg.b", "typed_pkg.c"],
        ["typed_pkg.d", "typed_pkg.e"],
    ]


def test_an_acyclic_package_has_no_cycle(packages: Path, capsys) -> None:
    name = write_package(
        packages,
        "layered_pkg",
        {
            "ground": "VALUE = 1\n",
            "middle": "from layered_pkg.ground import VALUE\n",
            "top": "from layered_pkg import ground, middle\n\ndef f():\n    from layered_pkg import middle\n",
        },
    )
    assert cycles_of.import_cycles(name) == []
    assert cycles_of.main([name]) == 0
    assert "0 import cycle(s) among layered_pkg's modules" in capsys.readouterr().out


def test_strongly_connected_components_match_a_brute_force_reachability() -> None:
    edges = {
        "a": ["b"],
        "b": ["c", "d"],
        "c": ["a"],
        "d": ["e"],
        "e": ["d", "f"],
        "f": [],
        "g": ["g"],  # a self-import is no cycle between modules
        "h": ["a"],
    }
    found = sorted(sorted(c) for c in cycles_of._strongly_connected(edges) if len(c) > 1)

    def reach(start: str) -> set[str]:
        seen, todo = set(), [start]
        while todo:
            for nxt in edges[todo.pop()]:
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        return seen

    groups = {frozenset(m for m in edges if m == n or (m in reach(n) and n in reach(m))) for n in edges}
    assert found == sorted(sorted(g) for g in groups if len(g) > 1) == [["a", "b", "c"], ["d", "e"]]
