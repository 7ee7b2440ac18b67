"""Every public function and class of the engine and of the application layer is typed,
and the type checker (``make lint``) holds them to it: a parameter, a return value or a
public method without an annotation is a failure here."""
import ast

import pytest

from helpers import ROOT

# the engine and the application layer (its files and presentation); the front ends'
# entry points are typed by their frameworks (click options, xlwings arguments)
TYPED = sorted([*(ROOT / "engine").rglob("*.py"), *(ROOT / "excel_addin").glob("*.py"),
                *(ROOT / "excel_addin" / "files").glob("*.py"),
                *(ROOT / "excel_addin" / "present").glob("*.py")])


def public_functions(tree):
    """Module-level functions and the methods of module-level classes that are public
    (no leading underscore; ``__init__`` and ``__call__`` count as public)."""
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            if not node.name.startswith("_"):
                yield node.name, node
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            for item in node.body:
                if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)) and (
                        not item.name.startswith("_") or item.name in ("__init__", "__call__")):
                    yield f"{node.name}.{item.name}", item


def missing_hints(function):
    """The parameters and the return value of a function that have no annotation."""
    args = function.args
    params = [*args.posonlyargs, *args.args, *args.kwonlyargs,
              *([args.vararg] if args.vararg else []), *([args.kwarg] if args.kwarg else [])]
    static = any(isinstance(d, ast.Name) and d.id == "staticmethod"
                 for d in function.decorator_list)
    if params and params[0].arg in ("self", "cls") and not static:
        params = params[1:]
    missing = [p.arg for p in params if p.annotation is None]
    if function.returns is None and function.name != "__init__":
        missing.append("return")
    return missing


@pytest.mark.parametrize("path", TYPED, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_public_functions_are_typed(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    untyped = {name: gaps for name, node in public_functions(tree)
               if (gaps := missing_hints(node))}
    assert untyped == {}, f"{path.relative_to(ROOT)}: {untyped}"


def test_the_hint_check_can_fail():
    tree = ast.parse("def f(a, b: int) -> int: ...\n"
                     "def _private(a): ...\n"
                     "class C:\n"
                     "    def __init__(self, x): ...\n"
                     "    def m(self) -> None: ...\n"
                     "    @staticmethod\n"
                     "    def s(self): ...\n")
    found = {name: missing_hints(node) for name, node in public_functions(tree)}
    assert found == {"f": ["a"], "C.__init__": ["x"], "C.m": [], "C.s": ["self", "return"]}
