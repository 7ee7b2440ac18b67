"""openpyxl's private modules and names are imported in one module only,
``excel_addin/files/openpyxl_compat.py``, which checks on import that they are still
there; every other module takes them from it."""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMPAT = Path("excel_addin/files/openpyxl_compat.py")


def _type_checking_nodes(tree: ast.AST) -> set:
    """The nodes under ``if TYPE_CHECKING:`` (imports for the type checker alone, which
    never run)."""
    inside = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            for child in node.body:
                inside.update(id(n) for n in ast.walk(child))
    return inside


def _private_imports(path: Path) -> list[str]:
    """The openpyxl imports of a module that reach a private module or name at run time
    (an import for the type checker alone is not one)."""
    found = []
    tree = ast.parse(path.read_text(encoding="utf-8"))
    typing_only = _type_checking_nodes(tree)
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("openpyxl"):
            parts = node.module.split(".")
            names = [a.name for a in node.names]
            if any(p.startswith("_") for p in parts) or any(n.startswith("_") for n in names):
                found.append(f"from {node.module} import {', '.join(names)}")
        elif isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name.startswith("openpyxl") and
                      any(p.startswith("_") for p in a.name.split("."))]
    return found


def test_only_the_compat_module_imports_openpyxls_private_parts():
    offenders = {}
    for path in sorted((ROOT / "excel_addin").rglob("*.py")) + sorted(
            (ROOT / "engine").rglob("*.py")):
        rel = path.relative_to(ROOT)
        if rel == COMPAT:
            continue
        imports = _private_imports(path)
        if imports:
            offenders[str(rel)] = imports
    assert offenders == {}


def test_the_check_finds_a_private_import(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("from openpyxl.worksheet._write_only import WriteOnlyWorksheet\n"
                      "from openpyxl.cell import _CellSetValue\nimport openpyxl.xml._x\n"
                      "from openpyxl.cell import Cell\nif TYPE_CHECKING:\n"
                      "    from openpyxl.cell import _CellSetValue as V\n")
    assert _private_imports(module) == [
        "from openpyxl.worksheet._write_only import WriteOnlyWorksheet",
        "from openpyxl.cell import _CellSetValue", "openpyxl.xml._x"]
    assert COMPAT.name in {p.name for p in (ROOT / "excel_addin" / "files").iterdir()}
