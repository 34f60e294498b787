"""The package's layers: imports only run downward, no module imports itself round a cycle,
nothing reaches into the checkout's benches/ or baselines/, and the old import paths still
work, deprecated. The Rust crate's folders under src/ follow the same rule.

Every module of krang_env is parsed (not imported) and mapped to its layer; an import of a
higher layer, lazy ones inside functions included, is a failure. A new top-level module must be
given its layer here.
"""

from __future__ import annotations

import ast
import importlib
import pickle
import re
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "krang_env"

#: Lowest first. A module may import its own layer and those below it.
LAYERS = ("core", "envs", "control", "learned", "integrations", "evaluation", "training", "facade", "studies", "cli")

#: Top-level modules of the package, by layer; the folders name their own layer.
TOP_LEVEL = {
    "_core": "core",
    "_moved": "core",
    "arguments": "core",
    "checks": "core",
    "extras": "core",
    "outputs": "core",
    "seeds": "core",
    "locking": "core",
    "multisection": "core",
    "policy_loop": "core",
    "demo": "cli",
    "cli": "cli",
}

#: Each old import path and its new home (the deprecated aliases; nothing may import them).
MOVED = {
    "krang_env.registration": "krang_env.envs.registration",
    "krang_env.rendering": "krang_env.envs.rendering",
    "krang_env.gymnasium_compat": "krang_env.envs.gymnasium_compat",
    "krang_env.policies": "krang_env.control.policies",
    "krang_env.rollouts": "krang_env.control.rollouts",
    "krang_env.settling": "krang_env.control.settling",
    "krang_env.tune": "krang_env.control.tune",
    "krang_env.residual": "krang_env.learned.residual",
    "krang_env.model_files": "krang_env.learned.model_files",
    "krang_env.sb3": "krang_env.integrations.sb3",
    "krang_env.rllib": "krang_env.integrations.rllib",
    "krang_env.ray_cluster": "krang_env.integrations.ray_cluster",
    "krang_env.scenarios": "krang_env.evaluation.scenarios",
    "krang_env.comparison": "krang_env.studies.comparison",
    "krang_env.reproduce": "krang_env.studies.reproduce",
}

#: A string that names a path into the checkout: "benches", "baselines/x.py", "../benches/".
CHECKOUT_PATH = re.compile(r"^(\.\./)*(benches|baselines)(/|$)")


def is_alias(module: str) -> bool:
    return any(module == old or module.startswith(old + ".") for old in MOVED)


def layer(module: str) -> str:
    """The layer of a module of krang_env (its dotted name)."""
    parts = module.split(".")
    if parts[0] != "krang_env":
        raise ValueError(f"{module} is not in krang_env")
    if len(parts) == 1:
        return "facade"
    if parts[1] in LAYERS:
        return parts[1]
    if parts[1] in TOP_LEVEL:
        return TOP_LEVEL[parts[1]]
    raise AssertionError(f"{module} has no layer: add it to a layer's folder or to TOP_LEVEL")


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(module: str, source: str, modules: set[str], packages: set[str]) -> list[tuple[str, int]]:
    """The krang_env modules that ``module`` imports anywhere (a lazy import in a function and
    one under TYPE_CHECKING included), with the line; ``from pkg import sub`` counts as
    importing ``pkg.sub`` when that is a module."""
    found = []
    base = module if module in packages else module.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base.rsplit(".", node.level - 1)[0] if node.level > 1 else base
                target = f"{anchor}.{node.module}" if node.module else anchor
            else:
                target = node.module or ""
            subs = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in modules]
            found += [(s, node.lineno) for s in subs]
            if len(subs) < len(node.names):
                found.append((target, node.lineno))
    return [(t, line) for t, line in found if t == "krang_env" or t.startswith("krang_env.")]


def checkout_paths(source: str) -> list[int]:
    """Lines of string constants (not docstrings) that name a path into benches/ or baselines/."""
    tree = ast.parse(source)
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docstrings.add(id(body[0].value))
    return [
        node.lineno
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and id(node) not in docstrings
        and CHECKOUT_PATH.search(node.value)
    ]


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def violations(sources: dict[str, str], packages: set[str]) -> list[str]:
    """Every breach of the layering among ``sources`` (module name -> source)."""
    problems = []
    modules = set(sources) | {"krang_env._core"}
    graph: dict[str, set[str]] = {}
    for module, source in sorted(sources.items()):
        if is_alias(module):
            continue  # the deprecated aliases forward upward by design
        own = LAYERS.index(layer(module))
        for target, line in imports(module, source, modules, packages):
            if is_alias(target):
                problems.append(f"{module}:{line} imports the deprecated path {target}")
                continue
            if target != module:
                graph.setdefault(module, set()).add(target)
            if LAYERS.index(layer(target)) > own:
                problems.append(f"{module}:{line} ({layer(module)}) imports {target} ({layer(target)}), a higher layer")
        problems += [f"{module}:{line} names a path into the checkout" for line in checkout_paths(source)]
    packages_graph: dict[str, set[str]] = {}
    for module, targets in graph.items():
        for target in targets:
            a, b = (".".join(m.split(".")[:2]) for m in (module, target))
            if a != b:
                packages_graph.setdefault(a, set()).add(b)
    problems += [f"import cycle between modules: {' <-> '.join(c)}" for c in cycles(graph)]
    problems += [f"import cycle between packages: {' <-> '.join(c)}" for c in cycles(packages_graph)]
    return problems


def package_sources() -> tuple[dict[str, str], set[str]]:
    sources, packages = {}, set()
    for path in sorted(PACKAGE.rglob("*.py")):
        name = module_name(path, PACKAGE)
        sources[name] = path.read_text(encoding="utf-8")
        if path.name == "__init__.py":
            packages.add(name)
    return sources, packages


def test_every_module_has_a_layer_and_imports_only_downward():
    sources, packages = package_sources()
    assert len(sources) > 50 and "krang_env.control.policies" in sources
    assert violations(sources, packages) == []


def test_the_check_catches_an_upward_import_a_cycle_an_alias_and_a_checkout_path():
    """A tampered package: each breach is reported, and a clean one is not."""
    packages = {"krang_env", "krang_env.envs", "krang_env.control", "krang_env.evaluation"}
    clean = {
        "krang_env": "from krang_env.envs import balance\n",
        "krang_env.envs": "",
        "krang_env.envs.balance": "from krang_env.checks import check_seed\n",
        "krang_env.checks": "",
        "krang_env.control": "",
        "krang_env.control.policies": "from krang_env.envs import balance\n",
        "krang_env.evaluation": "",
        "krang_env.evaluation.harness": "def f():\n    from . import on_ray\n",
        "krang_env.evaluation.on_ray": "",
    }
    assert violations(clean, packages) == []

    lazy_upward = "def f():\n    from krang_env.control.policies import LQRPolicy\n"
    upward = dict(clean, **{"krang_env.envs.balance": lazy_upward})
    assert any("a higher layer" in p for p in violations(upward, packages))
    cycle = dict(clean, **{"krang_env.evaluation.on_ray": "from krang_env.evaluation.harness import f\n"})
    assert any("cycle between modules" in p and "on_ray" in p for p in violations(cycle, packages))
    alias = dict(clean, **{"krang_env.control.policies": "from krang_env.settling import settling_time\n"})
    assert any("deprecated path krang_env.settling" in p for p in violations(alias, packages))
    path = dict(clean, **{"krang_env.control.policies": 'x = Path(__file__).parent / "benches" / "bench.py"\n'})
    assert any("path into the checkout" in p for p in violations(path, packages))
    assert checkout_paths('"""See baselines/train_sb3.py."""\nmessage = "run python benches/bench.py"\n') == []
    with pytest.raises(AssertionError, match="has no layer"):
        violations(dict(clean, **{"krang_env.stray": ""}), packages)


def _fresh_import(name: str):
    """Import ``name`` anew (with its alias parents), so that its import-time warning fires."""
    for loaded in [m for m in sys.modules if is_alias(m)]:
        del sys.modules[loaded]
    return importlib.import_module(name)


def _alias_modules() -> list[tuple[str, str]]:
    """Every old module (those of old packages included) and its new home."""
    pairs = []
    for path in sorted(PACKAGE.rglob("*.py")):
        name = module_name(path, PACKAGE)
        if is_alias(name) and path.name != "__main__.py":
            old = next(o for o in MOVED if name == o or name.startswith(o + "."))
            pairs.append((name, MOVED[old] + name[len(old) :]))
    return pairs


@pytest.mark.parametrize("old, new", _alias_modules(), ids=lambda v: v)
def test_each_old_path_imports_with_a_warning_naming_the_new_one(old, new):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        alias = _fresh_import(old)
    messages = [str(w.message) for w in caught if w.category is DeprecationWarning]
    assert f"{old} is deprecated; import {new} instead" in messages
    assert alias.__name__ == old and hasattr(importlib.import_module("krang_env"), "LQRPolicy")
    with pytest.raises(AttributeError, match="has no attribute"):
        alias.no_such_name  # noqa: B018


def test_old_paths_forward_the_same_objects():
    from krang_env.control import kalman, policies, settling
    from krang_env.evaluation import scenarios
    from krang_env.learned import LearnedPolicy, load

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        old_policies = _fresh_import("krang_env.policies")
        old_settling = _fresh_import("krang_env.settling")
        old_scenarios = _fresh_import("krang_env.scenarios")
        namespace: dict = {}
        exec("from krang_env.policies import *", namespace)
    assert old_policies.LQRPolicy is policies.LQRPolicy and old_policies.MPCPolicy is policies.MPCPolicy
    assert old_policies.KalmanObservationFilter is kalman.KalmanObservationFilter
    assert old_policies.load is load and old_policies.LearnedPolicy is LearnedPolicy
    assert {"LQRPolicy", "load", "KalmanObservationFilter"} <= set(namespace)
    assert old_settling.settling_time is settling.settling_time
    assert old_scenarios.get("nominal") == scenarios.get("nominal")


def test_the_package_no_longer_offers_load_from_the_reference_controllers():
    from krang_env.control import policies

    assert not hasattr(policies, "load") and not hasattr(policies, "LearnedPolicy")


def test_a_pickle_made_under_an_old_path_still_loads():
    from krang_env.control.policies import LQRPolicy

    policy = LQRPolicy()
    made_before = pickle.dumps(policy, protocol=0).replace(b"krang_env.control.policies", b"krang_env.policies")
    assert b"krang_env.policies\nLQRPolicy" in made_before
    with pytest.warns(DeprecationWarning, match="krang_env.policies is deprecated"):
        for loaded in [m for m in sys.modules if is_alias(m)]:
            del sys.modules[loaded]
        restored = pickle.loads(made_before)
    assert type(restored) is LQRPolicy
    obs = np.array([[0.1, 0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(restored.predict(obs)[0], policy.predict(obs)[0])


def test_an_old_path_used_inside_the_package_is_an_error():
    """The aliases' warnings point at their importer, so the project's filter
    ``error::DeprecationWarning:krang_env.*`` stops the package itself from using them."""
    for loaded in [m for m in sys.modules if is_alias(m)]:
        del sys.modules[loaded]
    with warnings.catch_warnings():
        warnings.filterwarnings("error", category=DeprecationWarning, module=r"krang_env\.")
        with pytest.raises(DeprecationWarning, match="krang_env.settling is deprecated"):
            exec("import krang_env.settling", {"__name__": "krang_env.fake_module"})


# ---------------------------------------------------------------------------------------------
# The Rust crate: the same rule over src/'s folders

SRC = PACKAGE.parent / "src"

#: The crate's layers, lowest first (src/lib.rs says what each holds). A module may use its
#: own layer and those below it; its `#[cfg(test)]` tests may use any, since they check a
#: module through the whole stack.
RUST_LAYERS = ("runtime", "plant", "kernel", "sim", "control", "env", "python")

RUST_PATH = re.compile(r"\bcrate::([a-z_]+)")


def rust_layer_findings(src: Path) -> list[str]:
    """Each upward `crate::` path outside tests, and each module not in a layer's folder."""
    findings = []
    for path in sorted(src.rglob("*.rs")):
        rel = path.relative_to(src)
        if rel.parts == ("lib.rs",):
            continue
        if len(rel.parts) == 1 or rel.parts[0] not in RUST_LAYERS:
            findings.append(f"src/{rel.as_posix()} is in no layer's folder")
            continue
        own = RUST_LAYERS.index(rel.parts[0])
        code = path.read_text(encoding="utf-8").split("#[cfg(test)]", 1)[0]
        # Comments may point anywhere (a doc link up is no dependency); the code may not.
        code = "\n".join(line.split("//", 1)[0] for line in code.splitlines())
        for target in sorted(set(RUST_PATH.findall(code))):
            if target in RUST_LAYERS and RUST_LAYERS.index(target) > own:
                findings.append(f"src/{rel.as_posix()} ({rel.parts[0]}) uses crate::{target}, a higher layer")
    return findings


def test_every_rust_module_is_in_a_layer_and_uses_only_downward():
    assert sorted(p.name for p in SRC.iterdir() if p.is_dir()) == sorted(RUST_LAYERS)
    assert rust_layer_findings(SRC) == []


def test_the_rust_check_catches_an_upward_path_and_a_flat_module(tmp_path):
    (tmp_path / "lib.rs").write_text("pub mod plant;\n")
    (tmp_path / "plant").mkdir()
    (tmp_path / "plant" / "dynamics.rs").write_text(
        "use crate::runtime::error::Result;\n"
        "/// Unlike [`crate::env::batch::Batch`], ...\n"
        "fn f() { crate::sim::integrate::step(); }\n"
        "#[cfg(test)]\nmod tests { use crate::env::batch::Batch; }\n"
    )
    (tmp_path / "alloc.rs").write_text("")
    assert rust_layer_findings(tmp_path) == [
        "src/alloc.rs is in no layer's folder",
        "src/plant/dynamics.rs (plant) uses crate::sim, a higher layer",
    ]


# ---------------------------------------------------------------------------------------------
# File length: one job per file, and a long file says why it is one

#: Lines beyond which a file states at its top why it is one file (a Rust file counts the
#: lines before its tests).
LONG_FILE = 400

WHY = re.compile(r"^(#|//) Why one long file: ", re.M)


def long_files_without_a_reason(files: list[Path]) -> list[str]:
    findings = []
    for path in files:
        text = path.read_text(encoding="utf-8")
        code = text.split("\n#[cfg(test)]", 1)[0] if path.suffix == ".rs" else text
        lines = code.count("\n")
        top = "\n".join(text.splitlines()[:60])
        if lines > LONG_FILE and not WHY.search(top):
            findings.append(f"{path.name}: {lines} lines and no 'Why one long file:' comment at its top")
    return findings


def test_every_long_file_of_the_package_and_the_crate_says_why_at_its_top():
    files = sorted([*PACKAGE.rglob("*.py"), *PACKAGE.rglob("*.pyi"), *SRC.rglob("*.rs")])
    assert len(files) > 100
    assert long_files_without_a_reason(files) == []


def test_the_length_check_catches_a_long_file_and_reads_rust_without_its_tests(tmp_path):
    body = "x = 1\n" * (LONG_FILE + 1)
    (tmp_path / "long.py").write_text('"""Doc."""\n' + body)
    (tmp_path / "explained.py").write_text('"""Doc."""\n\n# Why one long file: a reason.\n' + body)
    (tmp_path / "tested.rs").write_text("//! Doc.\n" + "fn f() {}\n" * 10 + "#[cfg(test)]\n" + "// t\n" * 500)
    assert long_files_without_a_reason(sorted(tmp_path.iterdir())) == [
        f"long.py: {LONG_FILE + 2} lines and no 'Why one long file:' comment at its top"
    ]


def test_every_entry_of_the_slow_list_names_a_test_that_exists():
    """A renamed test would otherwise drop silently into the fast subset."""
    tests = PACKAGE.parent / "tests"
    lines = (tests / "slow_tests.txt").read_text(encoding="utf-8").splitlines()
    entries = [line.strip() for line in lines if line.strip() and not line.startswith("#")]
    assert len(entries) > 50
    missing = []
    for entry in entries:
        file, _, name = entry.partition("::")
        path = next(tests.rglob(file), None)
        if path is None or (name != "*" and not re.search(rf"^def {re.escape(name)}\(", path.read_text(), re.M)):
            missing.append(entry)
    assert missing == []
