"""The kernel package (coreach.kernels): one layer, re-exported whole, each file self-contained,
and warmed whole by ``kernels.warm_up`` (what ``make`` runs)."""

import ast
import inspect
import re
from pathlib import Path

import pytest

from coreach import kernels

# A kernel file may import only these at module level: numba caches a compiled function against
# its own file, so a call into another file would keep running a stale copy of the callee.
ALLOWED_IMPORTS = {"__future__", "functools", "math", "numba", "numpy"}


def _dispatchers(module):  # type: ignore[no-untyped-def]
    return {
        name: obj for name, obj in vars(module).items()
        if hasattr(obj, "signatures") and getattr(obj, "py_func", None) is not None
        and obj.py_func.__module__ == module.__name__
    }


def test_every_public_kernel_is_re_exported_once() -> None:
    seen: dict[str, str] = {}
    for module in kernels.MODULES:
        for name in module.__all__:
            assert name not in seen, f"{name} in {seen.get(name)} and {module.__name__}"
            seen[name] = module.__name__
            assert getattr(kernels, name) is getattr(module, name), name
        # Every compiled public function of a submodule is in its __all__.
        public = {name for name in _dispatchers(module) if not name.startswith("_")}
        assert public <= set(module.__all__), (module.__name__, public - set(module.__all__))


@pytest.mark.parametrize("module", kernels.MODULES, ids=lambda m: m.__name__)
def test_each_kernel_file_is_self_contained(module) -> None:  # type: ignore[no-untyped-def]
    tree = ast.parse(inspect.getsource(module))
    for node in tree.body:
        if isinstance(node, ast.Import):
            roots = {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            roots = {(node.module or "").split(".")[0] if node.level == 0 else "."}
        else:
            continue
        assert roots <= ALLOWED_IMPORTS, (module.__name__, roots)
    # No compiled function imports inside its body either.
    for name, dispatcher in _dispatchers(module).items():
        body = ast.parse(inspect.getsource(dispatcher.py_func).lstrip())
        assert not any(isinstance(n, (ast.Import, ast.ImportFrom)) for n in ast.walk(body)), name


def test_warm_up_compiles_every_kernel_the_package_calls() -> None:
    """Each kernel the rest of the package calls from Python (``kernels.x(...)``,
    ``kernels.<file>.x(...)``) is compiled by ``kernels.warm_up`` (the helpers they call are
    compiled inside them)."""
    root = Path(kernels.__file__).parent.parent
    callers = "\n".join(p.read_text() for p in root.rglob("*.py") if p.parent.name != "kernels")
    called = set(re.findall(r"\bkernels(?:\.\w+)?\.(\w+)\(", callers))
    kernels.warm_up()
    cold = [
        f"{module.__name__}.{name}"
        for module in kernels.MODULES
        for name, dispatcher in _dispatchers(module).items()
        if name in called and not dispatcher.signatures
    ]
    assert len(called) > 30
    assert cold == []
