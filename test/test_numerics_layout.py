"""numerics/ stays split by concern (issue 20): no module over 700 lines, no class over 600,
no function over 100, and no reads or writes of an underscore attribute that another
module of numerics/ defines (values cross modules as arguments or named structures).

Checked with ``ast`` on the source, so that the limits hold as the code changes."""
import ast
from pathlib import Path

import pytest

NUMERICS = Path(__file__).resolve().parent.parent / "crane_brake_sim" / "numerics"
MODULES = sorted(NUMERICS.rglob("*.py"))
MAX_MODULE_LINES, MAX_CLASS_LINES, MAX_FUNCTION_LINES = 700, 600, 100


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


def _span(node) -> int:
    """Lines of a class or function from its first decorator to its last line."""
    first = min([node.lineno] + [d.lineno for d in node.decorator_list])
    return node.end_lineno - first + 1


def _defined_underscore_attributes(tree: ast.Module) -> set:
    """The underscore attributes a module defines: assigned on self / cls / an instance
    (``x._a = ...``), named in a class body (methods, class attributes, __slots__)."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            names.add(node.attr)
        elif isinstance(node, ast.ClassDef):
            for item in node.body:
                if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    names.add(item.name)
                elif isinstance(item, (ast.Assign, ast.AnnAssign)):
                    targets = item.targets if isinstance(item, ast.Assign) else [item.target]
                    names.update(t.id for t in targets if isinstance(t, ast.Name))
                    if any(isinstance(t, ast.Name) and t.id == "__slots__" for t in targets) \
                            and isinstance(item.value, (ast.Tuple, ast.List)):
                        names.update(e.value for e in item.value.elts
                                     if isinstance(e, ast.Constant))
        elif isinstance(node, ast.Call) and getattr(node.func, "id", "") == "setattr" \
                and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant):
            names.add(node.args[1].value)
    return {n for n in names if isinstance(n, str) and n.startswith("_")
            and not n.startswith("__")}


def test_the_module_list_is_numerics():
    assert NUMERICS.is_dir() and len(MODULES) > 10


@pytest.mark.parametrize("path", MODULES, ids=[str(p.relative_to(NUMERICS)) for p in MODULES])
def test_modules_classes_and_functions_within_the_size_limits(path):
    lines = len(path.read_text().splitlines())
    assert lines <= MAX_MODULE_LINES, f"{path.name}: {lines} lines > {MAX_MODULE_LINES}"
    too_long = []
    for node in ast.walk(_tree(path)):
        if isinstance(node, ast.ClassDef) and _span(node) > MAX_CLASS_LINES:
            too_long.append(f"class {node.name}: {_span(node)} lines > {MAX_CLASS_LINES}")
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) \
                and _span(node) > MAX_FUNCTION_LINES:
            too_long.append(f"{node.name}: {_span(node)} lines > {MAX_FUNCTION_LINES}")
    assert not too_long, f"{path.name}: " + "; ".join(too_long)


def test_no_module_touches_underscore_attributes_that_only_another_defines():
    """An ``obj._name`` read or written in a module that does not define ``_name`` itself
    (on self, in a class body) while another module of numerics/ does: that is reaching
    into another module's object. (Attributes of foreign libraries, e.g. numba's, are
    defined in no module here and are not counted.)"""
    trees = {path: _tree(path) for path in MODULES}
    defined = {path: _defined_underscore_attributes(tree) for path, tree in trees.items()}
    everywhere = set().union(*defined.values())
    reaching = []
    for path, tree in trees.items():
        for node in ast.walk(tree):
            if not isinstance(node, ast.Attribute):
                continue
            name = node.attr
            if not name.startswith("_") or name.startswith("__") or name in defined[path]:
                continue
            if name in everywhere:
                reaching.append(f"{path.relative_to(NUMERICS)}:{node.lineno} .{name}")
    assert not reaching, "underscore attributes of another module: " + ", ".join(reaching)


def test_no_module_imports_another_modules_underscore_names():
    """``from .module import _name`` (or ``module._name``) of a module of the package: a
    private name used elsewhere is not private; it gets a public name (or stays put)."""
    importing = []
    for path in MODULES:
        for node in ast.walk(_tree(path)):
            if isinstance(node, ast.ImportFrom) and (node.level or "crane_brake_sim" in
                                                     (node.module or "")):
                importing += [f"{path.relative_to(NUMERICS)}:{node.lineno} {a.name}"
                              for a in node.names
                              if a.name.startswith("_") and not a.name.startswith("__")]
    assert not importing, "private names imported from another module: " + ", ".join(importing)
