"""The package layering of DESIGN: each layer imports only the layers listed before it.

`viz` depends on no other layer (plots take arrays), so every layer above the CLI may use it.
"""

import ast
from pathlib import Path

import manidp

BASE = {"errors", "utils"}
ALLOWED = {
    "errors": set(),
    "utils": {"errors"},
    "spd": BASE,
    "learning": BASE | {"spd"},
    "robot": BASE,
    "manipulability": BASE | {"spd", "robot"},
    "data": BASE | {"spd", "learning", "robot", "manipulability"},
    "sim": BASE | {"spd", "robot", "manipulability", "data"},
    "policies": BASE | {"spd", "learning", "robot", "manipulability", "data"},
    "train": BASE | {"spd", "learning", "robot", "manipulability", "data", "policies"},
    "eval": BASE | {"spd", "learning", "robot", "manipulability", "data", "sim", "policies", "viz"},
    "viz": BASE,
    "deploy": BASE | {"spd", "learning", "robot", "manipulability", "data", "policies"},
    "client": BASE | {"deploy"},
    # the benchmark's orchestration: every layer below the CLI
    "bench": BASE
    | {"spd", "learning", "robot", "manipulability", "data", "sim", "policies", "train", "eval", "viz"},
}


def _imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "manidp" and len(parts) > 1:
                found.add(parts[1])
    return found


def test_layers_import_only_lower_layers():
    root = Path(manidp.__file__).parent
    violations = []
    for path in root.rglob("*.py"):
        rel = path.relative_to(root)
        layer = rel.parts[0].removesuffix(".py")
        if layer not in ALLOWED:
            continue  # the cli package and the package root may import everything
        bad = _imports(path) - ALLOWED[layer] - {layer}
        if bad:
            violations.append(f"{rel} imports {sorted(bad)}")
    assert not violations, "\n".join(violations)
