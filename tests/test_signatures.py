"""No public function or method in probe/ takes more than MAX_PARAMETERS parameters: a longer list is an option
object (a frozen dataclass such as UmapOptions) or a Runtime waiting to be written."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_PARAMETERS = 8  # self and cls not counted; *args and **kwargs count one each


def parameter_count(fn: ast.FunctionDef | ast.AsyncFunctionDef, method: bool) -> int:
    """Parameters of ``fn`` as a caller sees them: positional, keyword-only, *args and **kwargs (one each);
    a method's first one (self or cls) left out, a staticmethod's kept."""
    a = fn.args
    n = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs) + (a.vararg is not None) + (a.kwarg is not None)
    static = any(isinstance(d, ast.Name) and d.id == "staticmethod" for d in fn.decorator_list)
    if method and not static and (a.posonlyargs or a.args):
        n -= 1
    return n


def public_functions(tree: ast.Module):
    """(qualified name, parameter count) of every public module-level function and every public method of a public
    class (nested classes too); closures inside functions are not an API and are left out."""
    def walk(node, prefix: str, in_class: bool):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.ClassDef) and not child.name.startswith("_"):
                yield from walk(child, f"{prefix}{child.name}.", True)
            elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) and not child.name.startswith("_"):
                yield f"{prefix}{child.name}", parameter_count(child, in_class)

    yield from walk(tree, "", False)


def over_the_limit() -> dict[str, int]:
    """``{"path::name": parameters}`` of every public function in probe/ above MAX_PARAMETERS."""
    found = {}
    for path in sorted((ROOT / "probe").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        for name, n in public_functions(ast.parse(path.read_text(encoding="utf-8"), filename=rel)):
            if n > MAX_PARAMETERS:
                found[f"{rel}::{name}"] = n
    return found


def test_counting_rules():
    """self/cls are not counted, a staticmethod's first parameter is, *args and **kwargs count one each, and
    private names and closures are not public."""
    tree = ast.parse(
        "def f(a, b=1, *args, c, **kw):\n    def inner(x, y, z, u, v, w, p, q, r): pass\n"
        "def _private(a, b, c, d, e, f, g, h, i): pass\n"
        "class C:\n    def m(self, a): pass\n    @classmethod\n    def k(cls, a, b): pass\n"
        "    @staticmethod\n    def s(a, b, c): pass\n    def _hidden(self, *a): pass\n"
        "class _D:\n    def m(self, a, b, c, d, e, f, g, h, i): pass\n")
    assert dict(public_functions(tree)) == {"f": 5, "C.m": 1, "C.k": 2, "C.s": 3}


def test_no_public_function_takes_more_than_eight_parameters():
    """Every public function and method of probe/ takes at most MAX_PARAMETERS parameters."""
    found = over_the_limit()
    assert not found, ("public functions over the limit of "
                       f"{MAX_PARAMETERS} parameters (make an option object or pass a Runtime): {found}")
