"""The simulator's modules share only public names: a name another module imports has no leading underscore."""

import ast
from pathlib import Path

import walkaid.data.sim

SIM_DIR = Path(walkaid.data.sim.__file__).resolve().parent


def private_imports(directory: Path) -> list[str]:
    """``module: from X import _name`` for every private name a module there imports from another one."""
    found = []
    for path in sorted(directory.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom):
                found += [f"{path.name}: from {node.module} import {alias.name}" for alias in node.names
                          if alias.name.startswith("_") and not alias.name.startswith("__")]
    return found


def test_no_sim_module_imports_a_private_name_of_another():
    assert private_imports(SIM_DIR) == []
