"""Package-level promises: the curated namespace, and a core that imports no simulator."""

import ast
import pathlib
import subprocess
import sys

import coreach

SRC = pathlib.Path(coreach.__file__).parent
CORE = ["ds", "predict", "workspace", "learn"]
CORE_FILES = ["planner.py", "state.py", "so3.py", "harness.py", "exceptions.py", "_validate.py"]
SIMULATORS = {"mujoco", "mink"}


def test_every_public_name_resolves() -> None:
    for name in coreach.__all__:
        assert getattr(coreach, name) is not None, name


def test_core_modules_import_no_simulator_statically() -> None:
    files = [f for pkg in CORE for f in (SRC / pkg).rglob("*.py")] + [SRC / f for f in CORE_FILES]
    for path in files:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert name.split(".")[0] not in SIMULATORS, f"{path.name} imports {name}"


def test_importing_the_core_loads_no_simulator() -> None:
    code = (
        "import sys, coreach, coreach.planner, coreach.predict, coreach.workspace, coreach.harness;"
        "coreach.InterceptPlanner; coreach.ObjectTracker;"
        "print(sorted(m for m in ('mujoco', 'mink') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
