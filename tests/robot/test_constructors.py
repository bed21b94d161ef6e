"""robot/ has no import circle: DualArm's factory methods reach the builders through the registry of
`manidp.robot.constructors` (before, dual_arm imported aloha, nova2 and files, which import it)."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import manidp.robot
from manidp.robot import DualArm
from manidp.robot.constructors import construct, registered


def _robot_imports() -> dict[str, set[str]]:
    """Module -> the manidp.robot modules it imports anywhere in its body (function-level too)."""
    root = Path(manidp.robot.__file__).parent
    graph = {}
    for path in root.glob("*.py"):
        if path.stem == "__init__":
            continue
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                if node.module.startswith("manidp.robot."):
                    found.add(node.module.split(".")[2])
                elif node.module == "manidp.robot":
                    found |= {a.name for a in node.names}
            elif isinstance(node, ast.Import):
                found |= {a.name.split(".")[2] for a in node.names if a.name.startswith("manidp.robot.")}
        graph[path.stem] = found - {path.stem}
    return graph


def test_robot_modules_import_no_circle():
    graph = _robot_imports()
    assert "aloha" not in graph["dual_arm"] and "files" not in graph["dual_arm"]
    state: dict[str, int] = {}

    def visit(module: str, trail: list[str]) -> None:
        if state.get(module) == 1:
            raise AssertionError("import circle: " + " -> ".join([*trail, module]))
        if state.get(module) == 2 or module not in graph:
            return
        state[module] = 1
        for dep in sorted(graph[module]):
            visit(dep, [*trail, module])
        state[module] = 2

    for module in sorted(graph):
        visit(module, [])


def test_factory_methods_work_from_a_fresh_interpreter_importing_only_dual_arm():
    code = (
        "from manidp.robot.dual_arm import DualArm\n"
        "a, n = DualArm.named('aloha'), DualArm.nova2_xtrainer(separation=0.9)\n"
        "print(a.name, n.name, DualArm.aloha().n_arm_joints)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert out.stdout.split() == ["aloha", "nova2_xtrainer", "6"]


def test_registry_names_and_errors():
    assert {"aloha", "nova2_xtrainer", "mjcf", "urdf"} <= set(registered())
    with pytest.raises(LookupError, match="no DualArm constructor 'kuka'"):
        construct("kuka")
    with pytest.raises(ValueError, match="robot must be one of"):
        DualArm.named("kuka")
