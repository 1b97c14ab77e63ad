"""The package's shape: no import cycle between granjax's modules, the paper
layer apart from the library, and a public API that re-exports what the docs use."""

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import granjax

PACKAGE = Path(granjax.__file__).resolve().parent


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> set[str]:
    """granjax modules that ``path`` imports, at any depth of the file."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names if alias.name.startswith("granjax")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("granjax"):
                if node.module:  # "from .a import b": a (and b, if b is a module)
                    found.add(target)
                found |= {f"{target}.{alias.name}" for alias in node.names}
    return found


def test_no_import_cycle_between_modules():
    modules = {module_name(path): path for path in PACKAGE.rglob("*.py")}
    graph = {name: sorted(target for target in imports(path) if target in modules and target != name)
             for name, path in modules.items()}
    state, stack = {}, []

    def visit(name):
        state[name] = "open"
        stack.append(name)
        for target in graph[name]:
            if state.get(target) == "open":
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(target):] + [target]))
            if target not in state:
                visit(target)
        stack.pop()
        state[name] = "done"

    for name in sorted(graph):
        if name not in state:
            visit(name)


def test_public_api():
    for name in ("GranularGas", "StickyGas", "JaxEngine", "NativeEngine", "AutoEngine", "CollapseGuard", "Status",
                 "SaveAt", "Output", "simulate", "evolve", "initial_state", "velocity_dependent", "enable_x64"):
        assert name in granjax.__all__ and hasattr(granjax, name), name
    assert granjax.__version__ != ""


def library_modules() -> dict[str, Path]:
    """Every module of the library: granjax without its paper layer."""
    return {module_name(path): path for path in PACKAGE.rglob("*.py")
            if path.relative_to(PACKAGE).parts[0] != "paper"}


def test_the_library_imports_nothing_from_the_paper_layer():
    offenders = {name: sorted(target for target in imports(path) if target.startswith("granjax.paper"))
                 for name, path in library_modules().items()}
    assert {name: targets for name, targets in offenders.items() if targets} == {}
    # the one mention: the deprecated aliases of the modules that moved (granjax/__init__.py)
    mentions = [name for name, path in library_modules().items() if "granjax.paper." in path.read_text()
                and name != "granjax"]
    assert mentions == []
    assert set(granjax._MOVED.values()) <= {module_name(path) for path in (PACKAGE / "paper").glob("*.py")}


def test_importing_every_library_module_loads_no_paper_module():
    modules = sorted(name for name in library_modules() if not name.endswith("__main__"))
    code = ("import importlib, sys\n"
            f"for name in {modules!r}: importlib.import_module(name)\n"
            "print(sorted(name for name in sys.modules if name.startswith('granjax.paper')))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"


def test_the_moved_modules_still_import_from_granjax_with_a_warning():
    for name, target in granjax._MOVED.items():
        with pytest.warns(DeprecationWarning, match=f"granjax.{name} is {target} now"):
            assert getattr(granjax, name) is importlib.import_module(target)
    with pytest.raises(AttributeError, match="no attribute 'absent'"):
        granjax.absent


def test_renamed_names_warn_and_still_work():
    """One verb (evolve) moves a state forward; the former names keep working,
    with a DeprecationWarning, for one release."""
    granjax.enable_x64()
    state = granjax.initial_state(0, 30, 30.0, 2)
    gas = granjax.GranularGas(granjax.velocity_dependent(0.5, 0.05, 3.0), engine=granjax.JaxEngine())
    expected = granjax.granular.evolve_result(gas, state, 2.0)
    with pytest.warns(DeprecationWarning, match="evolve_result now"):
        found = granjax.granular.advance(gas, state, 2.0)
    np.testing.assert_array_equal(found.collisions, expected.collisions)
    with pytest.warns(DeprecationWarning, match="JaxEngine.evolve now"):
        found = gas.engine.advance(state, 2.0, gas)
    np.testing.assert_array_equal(found.state.position, expected.state.position)
    merged, merges = granjax.sticky.evolve(state, 2.0)
    with pytest.warns(DeprecationWarning, match="sticky.evolve now"):
        np.testing.assert_array_equal(granjax.sticky.aggregate(state, 2.0)[1], merges)
    with pytest.warns(DeprecationWarning, match="sticky.evolve_by now"):
        np.testing.assert_array_equal(granjax.sticky.step(state, 2.0)[0].position, merged.position)
    with pytest.warns(DeprecationWarning, match="state_from_arrays"):
        rebuilt = granjax.State.of_arrays(np.asarray(state.position), np.asarray(state.velocity),
                                          np.asarray(state.time), state.length)
    np.testing.assert_array_equal(rebuilt.position, state.position)
    with pytest.warns(DeprecationWarning, match="Restitution now"):
        assert granjax.restitution.VelocityDependent is granjax.restitution.Restitution
