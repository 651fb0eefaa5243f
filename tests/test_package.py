"""The package's public names all resolve, and importing it registers PotholeWorld-v0."""

import subprocess
import sys

import gymnasium
import pytest

import pastel_lite as pl


def test_every_public_name_resolves():
    missing = [name for name in pl.__all__ if not hasattr(pl, name)]
    assert not missing, f"__all__ names that do not resolve: {missing}"


def test_unknown_attribute_is_an_attribute_error():
    try:
        pl.no_such_thing  # noqa: B018
    except AttributeError as error:
        assert "no_such_thing" in str(error)
    else:
        raise AssertionError("expected AttributeError")


def test_import_registers_pothole_world_and_stays_light():
    assert "PotholeWorld-v0" in gymnasium.registry
    code = "import sys, pastel_lite; print('sklearn' in sys.modules, 'ipywidgets' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"], "heavy modules load on first use only"


@pytest.mark.integration
def test_submodules_are_not_shadowed_by_same_named_functions():
    code = (
        "from pastel_lite import evolve, viper; import types; "
        "print(isinstance(evolve, types.ModuleType), isinstance(viper, types.ModuleType))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "True"]
    assert set(pl.__all__).isdisjoint({"evolve", "viper"})


def test_type_checkers_see_every_lazy_name_from_its_module():
    """The `if TYPE_CHECKING:` imports in __init__.py are exactly the lazy exports, module by module."""
    import ast
    from pathlib import Path

    tree = ast.parse(Path(pl.__file__).read_text(encoding="utf-8"))
    block = next(
        node
        for node in tree.body
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"
    )
    seen: dict[str, set[str]] = {}
    for node in block.body:
        assert isinstance(node, ast.ImportFrom) and node.module.startswith("pastel_lite.")
        seen.setdefault(node.module.removeprefix("pastel_lite."), set()).update(a.name for a in node.names)
    assert seen == {module: set(names) for module, names in pl._LAZY.items()}


def test_version_has_one_source():
    """pyproject.toml reads the version from pastel_lite.__version__ instead of repeating it."""
    import re
    from pathlib import Path

    pyproject = Path(pl.__file__).resolve().parents[1] / "pyproject.toml"
    if not pyproject.is_file():  # an installed wheel: the metadata must agree instead
        from importlib import metadata

        assert metadata.version("pastel-lite") == pl.__version__
        return
    text = pyproject.read_text(encoding="utf-8")
    assert 'dynamic = ["version"]' in text and 'attr = "pastel_lite.__version__"' in text
    assert not re.search(r'^version\s*=\s*"', text, flags=re.M), "a second, static version in pyproject.toml"
