"""The architecture holds: packages by layer, each importing only the layers below it.

Every import is read from the source with ``ast`` (function-level, lazy imports
included), so a shortcut taken inside a function breaks this test as surely as one
at the top of a module. Only imports under ``if TYPE_CHECKING:`` are left out: they
never run (a plant service names the vehicle type it serves that way).
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mavguide", "plant_sim")
MAX_MODULE_LINES = 500

#: Bottom to top. A module may import its own package and the packages of lower layers;
#: packages sharing a layer are siblings and must not import each other.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("mavguide", "mavguide.defaults"),
    ("mavguide.model",),
    ("mavguide.truth",),
    ("mavguide.guidance.planning", "mavguide.mavlink"),
    ("mavguide.guidance.closed_loop", "mavguide.reference", "mavguide.telemetry", "mavguide.link_proxy"),
    ("plant_sim", "mavguide.node", "mavguide.executor"),
    ("mavguide.experiment", "mavguide.demo", "mavguide.campaign"),
    ("mavguide.cli",),
    ("mavguide.__main__",),
)

#: The simulated vehicle stands beside the guidance, never on it: the model, the truth and
#: the MAVLink vocabulary are all it may use.
PLANT_MAY_IMPORT = ("mavguide", "mavguide.defaults", "mavguide.model", "mavguide.truth", "mavguide.mavlink")


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Project modules imported anywhere in ``path`` (resolved to module names we have)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    targets: set[str] = set()
    for node in _executed(tree):
        if isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            for alias in node.names:  # `from pkg import submodule` imports the submodule
                full = f"{base}.{alias.name}"
                targets.add(full if full in MODULES else base)
    return {_known(t) for t in targets if _known(t) is not None} - {name}


def _executed(tree: ast.AST):
    """Every node that can run: all of them but the bodies of ``if TYPE_CHECKING:`` (type-only imports)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and ast.unparse(child.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
                stack.extend(child.orelse)
                continue
            stack.append(child)


def _known(target: str) -> str | None:
    """The longest prefix of ``target`` that is one of our modules."""
    parts = target.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in MODULES:
            return candidate
        parts.pop()
    return None


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _layer_of(module: str) -> tuple[int, str]:
    """(layer index, package) of a module: the longest package name that contains it."""
    best = None
    for index, layer in enumerate(LAYERS):
        for package in layer:
            if module == package or module.startswith(package + "."):
                if best is None or len(package) > len(best[1]):
                    best = (index, package)
    assert best is not None, f"{module} belongs to no layer: add its package to LAYERS"
    return best


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_only_lower_layers(module):
    layer, package = _layer_of(module)
    for target in GRAPH[module]:
        target_layer, target_package = _layer_of(target)
        if target_package == package:
            continue
        assert target_layer < layer, (
            f"{module} (layer {layer}, {package}) imports {target} (layer {target_layer}, {target_package})")


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.startswith("plant_sim")))
def test_plant_imports_only_model_truth_mavlink(module):
    for target in GRAPH[module]:
        if target.startswith("plant_sim"):
            continue
        assert _layer_of(target)[1] in PLANT_MAY_IMPORT, f"{module} imports {target}"


def test_no_import_cycle():
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    stack: list[str] = []

    def visit(module: str) -> None:
        state[module] = 1
        stack.append(module)
        for target in sorted(GRAPH[module]):
            if state.get(target) == 1:
                cycle = stack[stack.index(target):] + [target]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if target not in state:
                visit(target)
        stack.pop()
        state[module] = 2

    for module in sorted(MODULES):
        if module not in state:
            visit(module)


def test_the_checker_sees_lazy_and_relative_imports(tmp_path):
    """The reader itself: a function-level import and a relative one are both found."""
    source = tmp_path / "probe.py"
    source.write_text("def f():\n    from mavguide.cli import main\n    from .physics import G0\n")
    found = _imports("mavguide.model.probe", source)
    assert found == {"mavguide.cli.main", "mavguide.model.physics"}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_module_over_500_lines(module):
    lines = len(MODULES[module].read_text().splitlines())
    assert lines <= MAX_MODULE_LINES, f"{module} has {lines} lines"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.count(".") == 1 and
                                          (ROOT / m.replace(".", "/") / "__init__.py").exists()))
def test_packages_declare_their_public_names(module):
    tree = ast.parse(MODULES[module].read_text())
    names = {t.id for node in tree.body if isinstance(node, ast.Assign) for t in node.targets
             if isinstance(t, ast.Name)}
    assert "__all__" in names, f"{module}/__init__.py has no __all__"
