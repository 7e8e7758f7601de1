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


def _private_uses_of_other_packages(tree: ast.AST) -> list[str]:
    """``mod._name`` or ``from mod._x import y`` where ``mod`` is not coreach (dunders allowed)."""
    imported: set[str] = set()
    found: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] != "coreach":
                    imported.add(a.asname or a.name.split(".")[0])
                    if any(p.startswith("_") and not p.startswith("__") for p in a.name.split(".")):
                        found.append(a.name)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.split(".")[0] == "coreach":
                continue
            parts = node.module.split(".") + [a.name for a in node.names]
            if any(p.startswith("_") and not p.startswith("__") for p in parts):
                found.append(".".join(parts))
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in imported
            and node.attr.startswith("_")
            and not node.attr.startswith("__")
        ):
            found.append(f"{node.value.id}.{node.attr}")
    return found


def test_the_private_scan_finds_a_private_attribute_and_import() -> None:
    tree = ast.parse("import argparse\nfrom numpy._core import x\ndef f(s: argparse._SubParsersAction): ...")
    assert sorted(_private_uses_of_other_packages(tree)) == ["argparse._SubParsersAction", "numpy._core.x"]
    assert _private_uses_of_other_packages(ast.parse("import os\nos.__name__\nself._x = 1")) == []


def test_no_module_uses_a_private_name_of_another_package() -> None:
    for path in sorted(SRC.rglob("*.py")):
        found = _private_uses_of_other_packages(ast.parse(path.read_text()))
        assert not found, f"{path.relative_to(SRC)} uses private names of other packages: {found}"


def _private_attributes_of_other_objects(tree: ast.AST) -> list[str]:
    """``x._name`` where ``x`` is not ``self`` or ``cls``, except on an object its own class
    made with ``cls.__new__(cls)`` / ``Name.__new__(Name)`` in the same function (a classmethod
    constructor, a copy), which is that class's own code."""
    found = []
    for func in ast.walk(tree):
        if not isinstance(func, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        own = {"self", "cls"}
        for node in ast.walk(func):
            if (
                isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)
                and isinstance(node.value, ast.Call) and isinstance(node.value.func, ast.Attribute)
                and node.value.func.attr == "__new__"
            ):
                own.add(node.targets[0].id)
        for node in ast.walk(func):
            if (
                isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                and not (isinstance(node.value, ast.Name) and node.value.id in own)
            ):
                found.append(f"{node.lineno}: {ast.unparse(node)}")
    return found


def test_the_object_scan_finds_another_objects_private_field() -> None:
    code = (
        "def f(loop):\n    loop._fresh = True\n    self_like = loop\n"
        "def g(cls):\n    out = cls.__new__(cls)\n    out._bind()\n    return cls._x\n"
    )
    assert _private_attributes_of_other_objects(ast.parse(code)) == ["2: loop._fresh"]


def test_no_class_reads_or_writes_another_objects_private_fields() -> None:
    """Issue 12: nothing outside a class touches its private fields (each object's state is
    its own; a stage that needs another's value gets a public method or property)."""
    for path in sorted(SRC.rglob("*.py")):
        found = _private_attributes_of_other_objects(ast.parse(path.read_text()))
        assert not found, f"{path.relative_to(SRC)} touches other objects' private fields: {found}"
