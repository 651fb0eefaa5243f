"""The package's public names all resolve, and importing it registers PotholeWorld-v0."""

import subprocess
import sys

import gymnasium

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


def test_submodules_are_not_shadowed_by_same_named_functions():
    code = ("from pastel_lite import evolve, viper; import types; "
            "print(isinstance(evolve, types.ModuleType), isinstance(viper, types.ModuleType))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "True"]
    assert set(pl.__all__).isdisjoint({"evolve", "viper"})
