"""The package's import graph keeps its architecture (read from the source, nothing imported).

Every ``import`` statement of every module counts, at module level or inside a function (a
deferred import is still a dependency), except those under ``if TYPE_CHECKING:``. The rules:

* no circles among the package's modules;
* the core has no ROS: ``model/``, ``numerics/``, ``sensors/``, ``recording/``, ``runtime/`` and
  ``studies/`` import neither rclpy (nor any ROS message or client package) nor ``ros/``;
* ``studies/`` does not import ``cli/`` (progress and messages reach it as callbacks);
* nothing below ``cli/`` imports ``cli/``, and only ``testing/`` and ``cli/`` import ``ros/``
  besides ``ros/`` itself.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = "crane_brake_sim"
ROOT = Path(__file__).resolve().parents[1] / PACKAGE

# top-level names of ROS 2 packages (rclpy, client libraries, message and index packages)
ROS_TOP_LEVEL = {"rclpy", "rcl_interfaces", "std_msgs", "std_srvs", "sensor_msgs",
                 "geometry_msgs", "diagnostic_msgs", "builtin_interfaces", "rosgraph_msgs",
                 "ament_index_python", "launch", "launch_ros", "rosidl_runtime_py"}
# ament_index_python only finds the installed share/ folder (config files), no ROS graph
ALLOWED_ROS_IN_CORE = {"ament_index_python"}
NO_ROS = ("model", "numerics", "sensors", "recording", "runtime", "studies")
NO_CLI = ("model", "numerics", "sensors", "recording", "runtime", "studies", "ros", "testing")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _import_nodes(tree: ast.AST):
    """Every Import/ImportFrom of ``tree`` outside ``if TYPE_CHECKING:`` blocks."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend(node.orelse)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def _resolve(module: str, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    is_package = MODULES[module].name == "__init__.py"
    base = module.split(".")
    base = base[:len(base) - node.level + (1 if is_package else 0)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(module: str) -> set[str]:
    """Fully qualified names ``module`` imports (a package's submodule where ``from package
    import name`` names one)."""
    tree = ast.parse(MODULES[module].read_text(), str(MODULES[module]))
    out = set()
    for node in _import_nodes(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
            continue
        target = _resolve(module, node)
        out.add(target)
        out.update(f"{target}.{alias.name}" for alias in node.names
                   if f"{target}.{alias.name}" in MODULES)
    return out


GRAPH = {m: {t for t in imports_of(m) if t in MODULES and t != m} for m in MODULES}


def _external_top_levels(module: str) -> set[str]:
    return {t.split(".")[0] for t in imports_of(module)}


def _in(module: str, folders) -> bool:
    parts = module.split(".")
    return len(parts) > 1 and parts[1] in folders


def strongly_connected(graph) -> list[list[str]]:
    """Tarjan's algorithm (iterative): the components of more than one module."""
    index, low, on_stack, stack, out, counter = {}, {}, set(), [], [], [0]
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            for child in children:
                if child not in index:
                    index[child] = low[child] = counter[0]
                    counter[0] += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        out.append(sorted(component))
    return out


def test_the_graph_is_read():
    # the reader itself: known edges are found, deferred and relative imports included
    assert f"{PACKAGE}.model.parameters" in GRAPH[f"{PACKAGE}.model.crane"]
    assert f"{PACKAGE}.model.faults" in GRAPH[f"{PACKAGE}.model.parameters"]  # in a function
    assert f"{PACKAGE}.studies.points" in GRAPH[f"{PACKAGE}.studies.engine"]  # from . import
    assert "rclpy" in _external_top_levels(f"{PACKAGE}.ros.node")


def test_tarjan_finds_a_circle():
    assert strongly_connected({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [
        ["a", "b", "c"]]
    assert strongly_connected({"a": {"b"}, "b": set()}) == []


def test_no_import_circles():
    circles = strongly_connected(GRAPH)
    assert not circles, "import circles: " + "; ".join(" <-> ".join(c) for c in circles)


@pytest.mark.parametrize("folder", NO_ROS)
def test_core_imports_no_ros(folder):
    offenders = {}
    for module in MODULES:
        if not _in(module, (folder,)):
            continue
        ros = (_external_top_levels(module) & ROS_TOP_LEVEL) - ALLOWED_ROS_IN_CORE
        ros |= {t for t in GRAPH[module] if _in(t, ("ros", "testing"))}
        if ros:
            offenders[module] = sorted(ros)
    assert not offenders, f"{folder}/ imports ROS: {offenders}"


def test_only_the_front_ends_import_cli():
    offenders = {m: sorted(t for t in GRAPH[m] if _in(t, ("cli",)))
                 for m in MODULES if _in(m, NO_CLI)}
    offenders = {m: t for m, t in offenders.items() if t}
    assert not offenders, f"imports of cli/ from below it: {offenders}"


def test_package_import_is_light():
    # `import crane_brake_sim` (done by the pytest11 plugin in every pytest run of the
    # environment) imports nothing: no numpy, no rclpy, no environment or allocator changes
    assert GRAPH[PACKAGE] == set()
    assert _external_top_levels(PACKAGE) <= {"__future__"}
    # (what the pytest plugin loads: test_plugin_import.py, in a real pytest run)
