"""The native module documents itself: every class, function, method and property of
``krang_env._core`` has a docstring and a signature at runtime, as ``help()`` shows them."""

from __future__ import annotations

import inspect

import pytest

import krang_env._core as core

PUBLIC = [name for name in core.__all__ if not name.startswith("DEFAULT_")]


@pytest.mark.parametrize("name", PUBLIC)
def test_every_binding_has_a_docstring(name):
    obj = getattr(core, name)
    assert obj.__doc__ and len(obj.__doc__.strip()) > 20, name
    if inspect.isclass(obj):
        for attr, value in vars(obj).items():
            if attr.startswith("_"):
                continue
            assert getattr(value, "__doc__", None), f"{name}.{attr}"


FUNCTIONS = [
    name for name in PUBLIC if inspect.isbuiltin(getattr(core, name)) or inspect.isfunction(getattr(core, name))
]


@pytest.mark.parametrize("name", FUNCTIONS)
def test_every_function_has_a_signature(name):
    assert len(FUNCTIONS) >= 8
    assert inspect.signature(getattr(core, name)).parameters, name


def test_params_fields_are_real_attributes():
    params = core.KrangParams(body_mass=100.0)
    for field in core.KrangParams.fields:
        # A descriptor on the class (not a fallback `__getattr__`): introspection sees it.
        assert hasattr(inspect.getattr_static(core.KrangParams, field), "__get__"), field
        assert getattr(params, field) == params.to_dict()[field]
    assert "kg" in core.KrangParams.body_mass.__doc__
    with pytest.raises(AttributeError, match="fields: wheel_mass"):
        _ = params.mass
