"""openpyxl's private members go through one module, which fails loudly when they move."""
import ast

import openpyxl
import pytest
from openpyxl import Workbook, load_workbook

from coordfit.excel_addin.files import openpyxl_compat as compat

from helpers import ROOT


def test_the_installed_openpyxl_has_every_member():
    compat.check()  # also done on import; must not raise
    assert len(compat.MEMBERS) == 8


class StandInWriter:
    """A WorksheetWriter of a future openpyxl, without ``cleanup``."""

    def write_merged_cells(self):
        pass


def _stand_in_init(self, parent_workbook, title, path, shared_strings):
    self.path = path  # the part name moved to another attribute


@pytest.mark.parametrize("owner, member", [
    (StandInWriter, "cleanup"),
    (_stand_in_init, "_worksheet_path"),
])
def test_a_moved_member_fails_naming_the_openpyxl_version(monkeypatch, owner, member):
    members = [(o, m, use) if m != member else (owner, m, use)
               for o, m, use in compat.MEMBERS]
    monkeypatch.setattr(openpyxl, "__version__", "9.9.9")
    with pytest.raises(compat.OpenpyxlChanged) as caught:
        compat.check(members, openpyxl.__version__)
    message = str(caught.value)
    assert message.startswith(f"openpyxl 9.9.9 has no {owner.__qualname__}.{member} (")
    assert "openpyxl~=3.1" in message


def test_a_member_missing_on_an_instance_fails_naming_the_openpyxl_version(monkeypatch):
    class StandInSheet:  # a read-only sheet that no longer knows its part name
        pass

    monkeypatch.setattr(openpyxl, "__version__", "9.9.9")
    with pytest.raises(compat.OpenpyxlChanged,
                       match=r"^openpyxl 9\.9\.9 has no .*StandInSheet\._worksheet_path$"):
        compat.part_name(StandInSheet())


def test_the_helpers_do_what_the_members_did(tmp_path):
    wb = Workbook(write_only=True)
    ws = wb.create_sheet("S")
    compat.merge_streamed(ws, 1, 1, 1, 3)
    style = compat.column_style(ws, "0.0000")
    ws.append(["a title over three columns"])
    ws.append([compat.styled_cell(ws, 2.5, style), compat.styled_cell(ws, 3.5, style)])
    path = tmp_path / "s.xlsx"
    wb.save(path)
    back = load_workbook(path)["S"]
    assert [str(r) for r in back.merged_cells.ranges] == ["A1:C1"]
    assert back["B2"].value == 3.5 and back["B2"].number_format == "0.0000"
    read_only = load_workbook(path, read_only=True)
    assert compat.part_name(read_only["S"]) == "xl/worksheets/sheet1.xml"
    read_only.close()
    streamed = Workbook(write_only=True).create_sheet("T")
    streamed.append([1])
    streamed.close()
    stream_file = streamed._writer.out
    compat.remove_stream_file(streamed)
    assert not (tmp_path / stream_file).exists()


def test_no_other_module_touches_openpyxl_private_members():
    """Outside the compat module, no attribute of the spreadsheet side starts with one
    underscore unless it is the module's own (self._x, cls._x) or a name it defines."""
    for path in sorted((ROOT / "excel_addin").rglob("*.py")):
        if path.name == "openpyxl_compat.py":
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        own = {n.name for n in ast.walk(tree)
               if isinstance(n, (ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef))}
        own |= {t.attr for n in ast.walk(tree) if isinstance(n, (ast.Assign, ast.AnnAssign))
                for t in (n.targets if isinstance(n, ast.Assign) else [n.target])
                if isinstance(t, ast.Attribute)}
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                    and not node.attr.startswith("__") and node.attr not in own
                    and not (isinstance(node.value, ast.Name)
                             and node.value.id in ("self", "cls"))):
                pytest.fail(f"{path.relative_to(ROOT)}:{node.lineno} uses .{node.attr}")
