"""The stub repeats the binding docs, and nothing else keeps them in step: every class, function,
method and property that ``krang_env/_core.pyi`` declares has there, line for line, the
docstring that the native module carries at runtime (the ``///`` comments of
``src/python/*.rs``, the one source), and the text signature the runtime reports. A change to
one side only fails here with the difference."""

from __future__ import annotations

import ast
import difflib
import inspect
from pathlib import Path
from types import ModuleType
from typing import Any, Optional

import pytest

import krang_env._core as core

STUB = Path(core.__file__).with_name("_core.pyi")

#: The descriptor types CPython gives a native class's slots (``__repr__``, ``__eq__``, ...):
#: their docstrings are CPython's own ("Return repr(self)."), not the binding's.
_SLOT_TYPES = ("wrapper_descriptor", "method-wrapper")


def _stub_signature(node: ast.FunctionDef, bound: bool) -> str:
    """The stub function's parameters as a runtime ``__text_signature__`` writes them:
    ``(a, b=None, *, c=...)``, without ``self`` or ``cls``."""
    args = node.args
    positional = args.posonlyargs + args.args
    defaults: list[Optional[ast.expr]] = [None] * (len(positional) - len(args.defaults)) + list(args.defaults)
    parts = []
    for i, (arg, default) in enumerate(zip(positional, defaults)):
        if bound and i == 0:
            continue
        parts.append(arg.arg if default is None else f"{arg.arg}={ast.unparse(default)}")
        if args.posonlyargs and arg is args.posonlyargs[-1]:
            parts.append("/")
    if args.vararg is not None:
        parts.append(f"*{args.vararg.arg}")
    elif args.kwonlyargs:
        parts.append("*")
    for arg, default in zip(args.kwonlyargs, args.kw_defaults):
        parts.append(arg.arg if default is None else f"{arg.arg}={ast.unparse(default)}")
    if args.kwarg is not None:
        parts.append(f"**{args.kwarg.arg}")
    return "(" + ", ".join(parts) + ")"


def _runtime_signature(obj: Any) -> Optional[str]:
    """The runtime's ``__text_signature__`` without ``$self``, ``$type`` or ``$cls``, written as
    :func:`_stub_signature` writes the stub's (one spelling of quotes and defaults)."""
    text = getattr(obj, "__text_signature__", None)
    if text is None:
        return None
    inner = [part.strip() for part in text.strip()[1:-1].split(",") if part.strip()]
    parameters = ", ".join(part for part in inner if not part.startswith("$"))
    function = ast.parse(f"def f({parameters}): ...").body[0]
    assert isinstance(function, ast.FunctionDef)
    return _stub_signature(function, bound=False)


def _signatures_agree(runtime: str, stub: str) -> bool:
    """Equal, or a runtime ``(**name)`` that the stub spells out as the keywords it takes
    (``KrangParams(**overrides)``: the stub lists the fields, for type checkers)."""
    if runtime == stub:
        return True
    spelled_out = stub.startswith("(*, ") and all(p.endswith("=...") for p in stub[4:-1].split(", "))
    return runtime.startswith("(**") and "," not in runtime and spelled_out


def _compare_docs(where: str, stub_doc: Optional[str], runtime_doc: Optional[str]) -> list[str]:
    stub_text = stub_doc or ""
    runtime_text = inspect.cleandoc(runtime_doc) if runtime_doc else ""
    if stub_text == runtime_text:
        return []
    diff = difflib.unified_diff(runtime_text.splitlines(), stub_text.splitlines(), "runtime", "stub", lineterm="", n=0)
    return [f"{where}: docstring differs\n" + "\n".join(diff)]


def _decorators(node: ast.FunctionDef) -> set[str]:
    return {ast.unparse(d) for d in node.decorator_list}


def _check_function(where: str, node: ast.FunctionDef, runtime: Any, bound: bool, overloaded: bool) -> list[str]:
    problems = _compare_docs(where, ast.get_docstring(node), getattr(runtime, "__doc__", None))
    runtime_signature = _runtime_signature(runtime)
    if runtime_signature is not None and not overloaded:
        stub_signature = _stub_signature(node, bound)
        if not _signatures_agree(runtime_signature, stub_signature):
            problems.append(f"{where}: signature differs: runtime {runtime_signature}, stub {stub_signature}")
    return problems


def _check_class(node: ast.ClassDef, cls: type) -> list[str]:
    problems = _compare_docs(node.name, ast.get_docstring(node), cls.__doc__)
    methods = [item for item in node.body if isinstance(item, ast.FunctionDef)]
    names = [item.name for item in methods]
    for item in methods:
        where = f"{node.name}.{item.name}"
        overloaded = names.count(item.name) > 1
        if overloaded and ast.get_docstring(item) is None:
            continue  # the overload that carries the docstring is checked
        if item.name in ("__new__", "__init__"):
            runtime_signature = _runtime_signature(cls)
            stub_signature = _stub_signature(item, bound=True)
            if runtime_signature is not None and not _signatures_agree(runtime_signature, stub_signature):
                problems.append(f"{where}: signature differs: runtime {runtime_signature}, stub {stub_signature}")
            continue
        try:
            static = inspect.getattr_static(cls, item.name)
        except AttributeError:
            problems.append(f"{where}: in the stub, not at runtime")
            continue
        if type(static).__name__ in _SLOT_TYPES:
            if ast.get_docstring(item) is not None:
                problems.append(f"{where}: a slot, whose runtime docstring is CPython's; the stub gives it one")
            continue
        decorators = _decorators(item)
        if "property" in decorators:
            problems += _compare_docs(where, ast.get_docstring(item), static.__doc__)
            continue
        runtime = getattr(cls, item.name)
        bound = "staticmethod" not in decorators
        problems += _check_function(where, item, runtime, bound, overloaded)
    return problems


def stub_mismatches(stub_text: str, module: ModuleType) -> list[str]:
    """Every difference between the stub ``stub_text`` and the runtime ``module``: a docstring
    not equal line for line (after :func:`inspect.cleandoc`), a text signature that differs,
    and a documented thing one side has and the other lacks."""
    tree = ast.parse(stub_text)
    problems: list[str] = []
    declared = set()
    functions = [node for node in tree.body if isinstance(node, ast.FunctionDef)]
    function_names = [node.name for node in functions]
    for node in tree.body:
        if not isinstance(node, (ast.ClassDef, ast.FunctionDef)):
            continue
        declared.add(node.name)
        runtime = getattr(module, node.name, None)
        if runtime is None:
            problems.append(f"{node.name}: in the stub, not at runtime")
        elif isinstance(node, ast.ClassDef):
            problems += _check_class(node, runtime)
        elif function_names.count(node.name) == 1 or ast.get_docstring(node) is not None:
            problems += _check_function(node.name, node, runtime, False, function_names.count(node.name) > 1)
    for name, value in vars(module).items():
        if (inspect.isclass(value) or callable(value)) and not name.startswith("__") and name not in declared:
            problems.append(f"{name}: at runtime, not in the stub")
    return problems


def test_the_stub_carries_the_runtime_docs_and_signatures():
    problems = stub_mismatches(STUB.read_text(encoding="utf-8"), core)
    assert not problems, "\n\n".join(problems)


def test_the_keywords_the_stub_spells_out_are_the_fields():
    tree = ast.parse(STUB.read_text(encoding="utf-8"))
    params = next(node for node in tree.body if isinstance(node, ast.ClassDef) and node.name == "KrangParams")
    for method in (item for item in params.body if isinstance(item, ast.FunctionDef)):
        if method.name in ("__new__", "replace"):
            assert [arg.arg for arg in method.args.kwonlyargs] == list(core.KrangParams.fields), method.name


def _tampered(old: str, new: str) -> str:
    text = STUB.read_text(encoding="utf-8")
    assert text.count(old) == 1, old
    return text.replace(old, new)


@pytest.mark.parametrize(
    ("old", "new", "reported"),
    [
        # One docstring line edited, in a function, a method, a property and a class.
        ("control periods, >= 1.", "control periods, >= 2.", "rollout: docstring differs"),
        ("Restores a snapshot of :meth:`get_state`.", "Restores a snapshot.", "Batch.set_state: docstring differs"),
        ("Control period ``T_s``, s.", "Control period, s.", "TaskConfig.control_period: docstring differs"),
        ("Physical parameters of Krang, SI units; immutable.", "Parameters.", "KrangParams: docstring differs"),
        # A parameter renamed, a default changed, a docstring dropped, a function added.
        ("def energy(state: ArrayLike,", "def energy(x: ArrayLike,", "energy: signature differs"),
        ("kalman: bool = False,", "kalman: bool = True,", "rollout: signature differs"),
        ('"""Restores a snapshot of :meth:`get_state`.', '"""', "Batch.set_state: docstring differs"),
        ("def energy(", "def unknown() -> None: ...\n\ndef energy(", "unknown: in the stub, not at runtime"),
    ],
)
def test_an_edit_of_one_side_only_is_reported(old, new, reported):
    problems = stub_mismatches(_tampered(old, new), core)
    assert any(problem.startswith(reported) for problem in problems), problems
    assert len(problems) == 1, problems


def test_a_runtime_function_the_stub_lacks_is_reported():
    problems = stub_mismatches(_tampered("def tilt_bound(", "def _gone("), core)
    assert "tilt_bound: at runtime, not in the stub" in problems
