"""The layers of ARCHITECTURE.md, enforced: what each module may import, that the engine
runs without the spreadsheet side, and that a setting declared once reaches every front end."""
import ast
import json
import re
import subprocess
import sys
import textwrap

import pytest

from helpers import ROOT, package_folders

SPREADSHEET_SIDE = ("openpyxl", "xlwings", "click", "tqdm", "coordfit.excel_addin")
# each source folder and the installed package it is (setup.py maps them)
FOLDERS = {folder: package for package, folder in package_folders().items()}
ADDIN = "coordfit.excel_addin"
# the front ends, each a group of modules: the command line, the Excel functions, the live script
FRONT_ENDS = {"cli": "cli", "lite": "cli", "udfs": "functions", "udf_core": "functions",
              "range_values": "functions", "live": "live"}
# a front end may reach another only to package it: lite lists the functions and the
# script it writes into xlwings Lite's main.py
PACKAGES = {("lite", "udfs"), ("lite", "live")}
# the Excel side must load fast and work without the openpyxl writers
NO_OPENPYXL = {"udfs", "udf_core", "range_values", "live"}
# the application's modules that run a job (read, match, fit): files/ writes and reads
# what it is given and imports none of them
RUNS_A_JOB = ("jobs", "site_job", "batch", "dask_batch", "reports")


def module_name(path, root=ROOT):
    """The installed name of a source file: engine/fit.py is coordfit.engine.fit."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    parts[0] = FOLDERS[parts[0]]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path, root=ROOT):
    """Every module name imported by a file, relative imports resolved."""
    me = module_name(path, root)
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # from .x import y / from . import x
                base = me.split(".") if path.name == "__init__.py" else me.split(".")[:-1]
                base = ".".join(base[:len(base) - node.level + 1])
                module = f"{base}.{node.module}" if node.module else base
                found |= {module} if node.module else set()
                found |= {f"{module}.{a.name}" for a in node.names}
            else:
                found.add(node.module)
                found |= {f"{node.module}.{a.name}" for a in node.names}
    return found


def module_files(package):
    return sorted((ROOT / package).rglob("*.py"))


def test_the_layers_are_folders():
    """The application's modules sit at the top of excel_addin/; the front ends, the
    files written and read, and the presentation each have a folder."""
    folders = {p.parent.name for p in module_files("excel_addin")}
    assert folders == {"excel_addin", "frontends", "files", "present"}
    front = {p.stem for p in (ROOT / "excel_addin" / "frontends").glob("*.py")} - {"__init__"}
    assert front == FRONT_ENDS.keys()


@pytest.mark.parametrize("path", module_files("engine"), ids=lambda p: p.name)
def test_engine_imports_no_spreadsheet_or_cli_library(path):
    bad = {m for m in imports_of(path) if m.split(".")[0] in SPREADSHEET_SIDE
           or m.startswith(ADDIN)}
    assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def layer(name):
    """frontends, files, present or application, for a module of coordfit.excel_addin."""
    part = name.removeprefix(ADDIN + ".").split(".")[0]
    return part if part in ("frontends", "files", "present") else "application"


def layer_violations(path, root=ROOT):
    """What a module of excel_addin/ imports across the layers: front ends over the
    application, which uses files and present; present, the layouts as plain data,
    reads and writes no file; files, the readers and writers, run no job; a front end
    imports no other; the Excel side no openpyxl."""
    me, found = module_name(path, root), []
    mine = {m for m in imports_of(path, root) if m.startswith(ADDIN + ".")}
    ends = {m.split(".")[3] for m in mine if layer(m) == "frontends" and m.count(".") >= 3}
    if layer(me) == "frontends":
        stem = path.stem
        crossing = {m for m in ends - {stem}
                    if FRONT_ENDS.get(m) != FRONT_ENDS.get(stem) and (stem, m) not in PACKAGES}
        found += [f"front end {stem} imports front end(s) {sorted(crossing)}"] * bool(crossing)
    elif ends:  # the application layer serves the front ends and imports none of them
        found.append(f"{me} imports front end(s) {sorted(ends)}")
    files = {m for m in mine if layer(m) == "files"}
    if layer(me) == "present" and files:
        found.append(f"{me} lays out only; it imports {sorted(files)}")
    runs = {m for m in mine if m.removeprefix(ADDIN + ".").split(".")[0] in RUNS_A_JOB}
    if layer(me) == "files" and runs:
        found.append(f"{me} reads and writes only; it imports what runs a job: {sorted(runs)}")
    heavy = {m for m in imports_of(path, root) if m.split(".")[0] == "openpyxl"} | files | {
        m for m in mine if m.startswith(ADDIN + ".batch")}
    if path.stem in NO_OPENPYXL and heavy:
        found.append(f"{path.stem} imports the openpyxl side: {sorted(heavy)}")
    return found


@pytest.mark.parametrize("path", module_files("excel_addin"), ids=lambda p: p.stem)
def test_each_layer_imports_only_the_ones_below(path):
    assert layer_violations(path) == []


def test_the_layer_check_can_fail(tmp_path):
    """A presentation module that reads a workbook, a function module that imports the
    command line, the application importing the live script, the live script openpyxl,
    a writer that fits its book, and one that imports the site job (the batch's Job, which
    runs nothing, it may import)."""
    cases = {"present/look.py": "from ..files import workbook_io\n",
             "frontends/udfs.py": "from coordfit.excel_addin.frontends import cli\n",
             "jobs.py": "from .frontends.live import run\n",
             "frontends/live.py": "import openpyxl\n",
             "files/report.py": "def make():\n    from ..jobs import fit_book\n",
             "files/pdf.py": "from .. import batch_job, site_job\n"}
    for name, code in cases.items():
        (tmp_path / "excel_addin" / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / "excel_addin" / name).write_text(code)
    found = [v for name in cases for v in layer_violations(tmp_path / "excel_addin" / name,
                                                             tmp_path)]
    assert found == [
        f"{ADDIN}.present.look lays out only; it imports ['{ADDIN}.files', "
        f"'{ADDIN}.files.workbook_io']",
        "front end udfs imports front end(s) ['cli']",
        f"{ADDIN}.jobs imports front end(s) ['live']",
        "live imports the openpyxl side: ['openpyxl']",
        f"{ADDIN}.files.report reads and writes only; it imports what runs a job: "
        f"['{ADDIN}.jobs', '{ADDIN}.jobs.fit_book']",
        f"{ADDIN}.files.pdf reads and writes only; it imports what runs a job: "
        f"['{ADDIN}.site_job']"]


# --- the project's own modules, imported relatively inside it ---------------------------
OWN_PACKAGES = ("coordfit.engine", "coordfit.excel_addin")


def absolute_own_imports(text):
    """The import statements of a module's ``text`` that name one of the project's own
    modules by its installed name (``from coordfit.engine.fit import fit``, ``import
    coordfit.excel_addin.jobs``, ``from coordfit import engine``), as ``line: statement``;
    anywhere in the module, function-local and ``if TYPE_CHECKING`` imports included."""
    found = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        if any(n == p or n.startswith(p + ".") for n in names for p in OWN_PACKAGES):
            found.append(f"{node.lineno}: {ast.unparse(node)}")
    return found


@pytest.mark.parametrize("path", module_files("engine") + module_files("excel_addin"),
                         ids=lambda p: p.relative_to(ROOT).as_posix())
def test_the_own_modules_are_imported_relatively(path):
    """Inside engine/ and excel_addin/ every import of the project's own modules is
    relative (``from ..jobs import run_job``, ``from ...engine.fit import fit``), so that it
    names its file in the tree; ``coordfit.*`` is for users, examples, tests and docs."""
    assert absolute_own_imports(path.read_text(encoding="utf-8")) == []


def test_the_relative_import_check_can_fail():
    """Absolute imports of the own modules at the top, in a function, under
    ``TYPE_CHECKING`` and of the package itself are found; relative ones, third-party
    ones and a module named in a string are not."""
    text = textwrap.dedent("""
        from typing import TYPE_CHECKING

        import numpy
        from coordfit.engine.fit import fit
        from ..jobs import run_job
        from coordfit import engine

        if TYPE_CHECKING:
            from coordfit.excel_addin.batch import Job


        def report():
            \"\"\"See :mod:`coordfit.excel_addin.files.report`.\"\"\"
            import coordfit.excel_addin.files.report
            from ...engine import result
    """)
    assert absolute_own_imports(text) == [
        "5: from coordfit.engine.fit import fit", "7: from coordfit import engine",
        "10: from coordfit.excel_addin.batch import Job",
        "15: import coordfit.excel_addin.files.report"]


def test_engine_fits_without_the_spreadsheet_libraries():
    code = textwrap.dedent("""
        import sys
        for name in ("openpyxl", "xlwings", "click", "tqdm"):
            sys.modules[name] = None  # importing it now fails
        import numpy as np; from coordfit import engine
        p = np.random.default_rng(0).uniform(0, 10, (6, 3))
        r = engine.fit(engine.PointSet.from_array(p), engine.PointSet.from_array(p + 1.0))
        print(round(r.transform.translation[0], 9), r.proj_string()[:13])
    """)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["1.0", "+proj=helmert"]


def test_a_fit_by_name_loads_neither_scipy_stats_nor_scipy_spatial():
    """The cold start (an Excel function's first call, a command): importing scipy.stats or
    scipy.spatial costs more than the rest of the engine. The quantiles come from
    scipy.special; matching by distances and rotation conversions load them when used."""
    code = textwrap.dedent("""
        import sys
        import numpy as np; from coordfit import engine
        loaded = [m for m in ("scipy.stats", "scipy.spatial") if m in sys.modules]
        p = np.random.default_rng(0).uniform(0, 10, (6, 3))
        names = [str(k) for k in range(6)]
        r = engine.fit(engine.PointSet.from_array(p, names),
                       engine.PointSet.from_array(p + 1.0, names), model="similarity")
        loaded += [m for m in ("scipy.stats", "scipy.spatial") if m in sys.modules]
        print(r.n_common, r.dof, repr(r.point_critical), *loaded)
    """)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=ROOT)
    assert done.returncode == 0, done.stderr
    n, dof, critical, *loaded = done.stdout.split()
    assert (n, dof, loaded) == ("6", "11", [])
    # the same critical value as scipy.stats gives (F of the B-method's point test)
    from scipy import stats

    lam = (stats.norm.isf(0.0005) + stats.norm.ppf(0.8)) ** 2
    level = stats.chi2.sf(stats.ncx2.ppf(0.2, 3, lam), 3)
    assert float(critical) == pytest.approx(stats.f.isf(level, 3, 8), rel=1e-12)


def test_engine_messages_name_no_command_line_flag():
    """No string of the engine but its docstrings (documentation, not messages) names a
    flag: the front ends phrase the engine's hints in their own words."""
    flag = "--"
    for path in module_files("engine"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                      if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef))
                      and n.body and isinstance(n.body[0], ast.Expr)
                      and isinstance(n.body[0].value, ast.Constant)}
        for node in ast.walk(tree):
            if id(node) in docstrings:
                continue
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                words = [w for w in node.value.split() if re.match(flag + r"[a-z][a-z-]+", w)]
                assert not words, f"{path.name}: {node.value!r}"


def test_a_setting_declared_once_reaches_every_front_end(tmp_path):
    """The walkthrough of ARCHITECTURE.md: one Setting added to the schema appears in the
    template's Settings sheet, as a command-line option, in the functions' settings range
    and on the report's Summary."""
    code = textwrap.dedent(f"""
        import json, sys
        import coordfit.excel_addin.settings as schema
        dummy = schema.Setting("site_code", "text", "", "Code of the site (a test setting)",
                               flag="--site-code")
        schema.SETTINGS = schema.SETTINGS + (dummy,)
        schema.BY_NAME["site_code"] = dummy
        from click.testing import CliRunner
        from openpyxl import load_workbook
        from coordfit.excel_addin.frontends.cli import main
        from coordfit.excel_addin.frontends.udf_core import job_settings
        folder = {str(tmp_path)!r}
        out = {{}}
        runner = CliRunner()
        out["help"] = "--site-code" in runner.invoke(main, ["report", "--help"]).stdout
        r = runner.invoke(main, ["template", folder + "/job.xlsx", "--example",
                                 "--force"])
        sheet = load_workbook(folder + "/job.xlsx")["Settings"]
        out["template"] = [row[0] for row in sheet.iter_rows(values_only=True)][-1]
        r = runner.invoke(main, ["report", folder + "/job.xlsx", "--site-code", "HALL-3",
                                 "-o", folder + "/r.xlsx"])
        out["report_exit"] = r.exit_code
        summary = {{row[0]: row[1] for row in load_workbook(folder + "/r.xlsx")["Summary"]
                   .iter_rows(values_only=True) if row[0]}}
        out["report"] = summary.get("site_code")
        out["function"] = job_settings([["Setting", "Value"], ["site_code", "B7"]])["site_code"]
        print(json.dumps(out))
    """)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=ROOT)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out == {"help": True, "template": "site_code", "report_exit": 0,
                   "report": "HALL-3", "function": "B7"}


# the engine's libraries besides the standard library; pyproj for every CRS and projection,
# in the site calibration only
ENGINE_LIBRARIES = {"numpy", "scipy", "pyproj", "coordfit"}
PYPROJ_PACKAGE = "engine/site"


@pytest.mark.parametrize("path", module_files("engine"), ids=lambda p: p.name)
def test_engine_imports_only_numpy_scipy_and_pyproj(path):
    roots = {m.split(".")[0] for m in imports_of(path)}
    third_party = {m for m in roots if m not in sys.stdlib_module_names}
    assert third_party <= ENGINE_LIBRARIES, f"{path.relative_to(ROOT)} imports {third_party}"
    if "pyproj" in roots:
        assert PYPROJ_PACKAGE in path.relative_to(ROOT).as_posix(), \
            f"{path.relative_to(ROOT)} imports pyproj outside {PYPROJ_PACKAGE}"


def test_a_plain_fit_does_not_load_pyproj():
    """pyproj (and its database) loads only for a site calibration."""
    code = textwrap.dedent("""
        import sys
        import numpy as np; from coordfit import engine
        a = engine.PointSet.from_array(np.eye(3) * 10, names="abc")
        engine.fit(a, a, model="rigid")
        print("pyproj" in sys.modules)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=True).stdout.strip()
    assert out == "False"


# --- import cycles and function-local imports -------------------------------------------
FIRST_PARTY = ("coordfit", "engine", "excel_addin")
# The function-local imports of a first-party module that load something slow or optional
# only when it is used; any other import sits at the top of its module.
LAZY_IMPORTS = {
    ("coordfit.engine.matching", "coordfit.engine.matching.free"):
        "free matching needs scipy.spatial, most of the engine's import time",
    ("coordfit.engine.frames", "coordfit.engine.site.crs"):
        "PROJ (pyproj) converts the tables of a fit between CRSs only",
    ("coordfit.engine.params", "coordfit.engine.site.frames"):
        "PROJ (pyproj) runs a stored fit between CRSs only",
    ("coordfit.excel_addin.jobs", "coordfit.engine.site.frames"):
        "PROJ (pyproj) loads for a 3D job between CRSs only",
    ("coordfit.engine.params", "coordfit.engine.site.pipeline"):
        "the site calibration (engine.site, PROJ through pyproj) loads for a site file only",
    ("coordfit.excel_addin.site_job", "coordfit.engine.site"):
        "the site calibration (engine.site, PROJ through pyproj) loads for model site only",
    ("coordfit.excel_addin.site_job", "coordfit.engine.site.fit"):
        "the site calibration (engine.site, PROJ through pyproj) loads for model site only",
    ("coordfit.excel_addin.frontends.udf_core", "coordfit.engine.site.pipeline"):
        "the site calibration (engine.site, PROJ through pyproj) loads for a site table only",
    ("coordfit.excel_addin.frontends.udf_core", "coordfit.engine.site.trimble"):
        "the site calibration (engine.site, PROJ through pyproj) loads for a .dc/.cal file only",
    ("coordfit.excel_addin.frontends.cli", "coordfit.engine.site.trimble"):
        "the site calibration (engine.site, PROJ through pyproj) loads for a .dc/.cal file only",
    ("coordfit.excel_addin.files.pointio", "coordfit.engine.site.trimble"):
        "the site calibration (engine.site, PROJ through pyproj) loads for a .dc/.cal file only",
    ("coordfit.excel_addin.frontends.cli", "coordfit.engine.site.trimble_export"):
        "the site calibration (engine.site, PROJ through pyproj) loads for a .dc/.cal file only",
    ("coordfit.excel_addin.files.pointio", "coordfit.excel_addin.files.workbook_io"):
        "point files are read without openpyxl; it loads when a workbook is given",
    ("coordfit.excel_addin.frontends.cli", "coordfit.excel_addin.files.template"):
        "a command loads the openpyxl writers it runs (the command line starts without them)",
    ("coordfit.excel_addin.frontends.cli", "coordfit.excel_addin.files.importing"):
        "a command loads the openpyxl writers it runs (the command line starts without them)",
    ("coordfit.excel_addin.frontends.cli", "coordfit.excel_addin.reports"):
        "a command loads the openpyxl writers it runs (the command line starts without them)",
    ("coordfit.excel_addin.frontends.cli", "coordfit.excel_addin.batch"):
        "a command loads the openpyxl writers it runs (the batch also tqdm)",
    ("coordfit.excel_addin.frontends.cli", "coordfit.excel_addin.frontends.lite"):
        "the lite command packages the functions and the script, which import xlwings",
    ("coordfit.excel_addin.frontends.lite", "coordfit.excel_addin.frontends.udfs"):
        "the functions import xlwings, loaded only when the Lite files are written",
    ("coordfit.excel_addin.frontends.lite", "coordfit.excel_addin.frontends.live"):
        "the live script imports xlwings, loaded only when the Lite files are written",
}


def first_party_modules(root, packages=FIRST_PARTY):
    return {module_name(p, root): p for package in packages
            for p in sorted((root / package).rglob("*.py"))}


def imported_modules(node, me, is_package, modules):
    """The first-party modules an import statement in module ``me`` names: ``from a
    import b`` names ``a.b`` when that is a module, else ``a``."""
    if isinstance(node, ast.Import):
        return {a.name for a in node.names if a.name.split(".")[0] == "coordfit"}
    if node.level:
        base = me.split(".") if is_package else me.split(".")[:-1]
        base = base[:len(base) - node.level + 1]
        module = ".".join(base + ([node.module] if node.module else []))
    else:
        module = node.module or ""
        if module.split(".")[0] != "coordfit":
            return set()
    return {f"{module}.{a.name}" if f"{module}.{a.name}" in modules else module
            for a in node.names}


def is_type_checking(test):
    """``if TYPE_CHECKING`` or ``if typing.TYPE_CHECKING``."""
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING"
            or isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def module_level_imports(tree, *, annotations=False):
    """Import statements run when the module loads (in its body, or in an ``if`` or
    ``try`` there; not under ``if TYPE_CHECKING``, unless ``annotations``)."""
    def walk(body):
        for node in body:
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                yield node
            elif isinstance(node, ast.If):
                if annotations or not is_type_checking(node.test):
                    yield from walk(node.body)
                    yield from walk(node.orelse)
            elif isinstance(node, ast.Try):
                yield from walk(node.body)
                for handler in node.handlers:
                    yield from walk(handler.body)
                yield from walk(node.orelse)
                yield from walk(node.finalbody)
    return list(walk(tree.body))


def imports_a_reader_sees(tree):
    """The module-level imports with those only for annotations (``if TYPE_CHECKING``):
    a circle through a type is still a circle to whoever reads the imports."""
    return module_level_imports(tree, annotations=True)


def function_local_imports(tree):
    """Import statements inside functions (each once, however deeply nested)."""
    found = {}
    for function in ast.walk(tree):
        if isinstance(function, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(function):
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    found.setdefault(id(node), node)
    return list(found.values())


def import_graph(root, packages=FIRST_PARTY, which=module_level_imports):
    modules = first_party_modules(root, packages)
    graph = {}
    for me, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        graph[me] = {m for node in which(tree)
                     for m in imported_modules(node, me, path.name == "__init__.py", modules)
                     if m != me and m in modules}
    return graph


def cycles(graph):
    """The import circles of ``graph``: its strongly connected components of more than
    one module (Tarjan's algorithm, iterative)."""
    index, low, on_stack, stack, found = {}, {}, set(), [], []
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, successors = work[-1]
            for nxt in successors:
                if nxt not in index:
                    index[nxt] = low[nxt] = len(index)
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(graph[nxt]))))
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        found.append(sorted(component))
    return found


def test_the_modules_import_each_other_in_no_circle():
    """No circle, counting the imports for annotations too (``if TYPE_CHECKING``)."""
    graph = import_graph(ROOT, which=imports_a_reader_sees)
    assert len(graph) > 60
    assert "coordfit.engine.statistical_tests" in graph["coordfit.engine.fit"]
    # an import for annotations only is an edge of the graph
    assert "coordfit.excel_addin.batch_job" in graph[
        "coordfit.excel_addin.present.summary_layout"]
    assert cycles(graph) == []


def test_the_circle_finder_finds_a_circle(tmp_path):
    """The check above can fail: two modules of a package that import each other (one
    through ``from . import``) and a third outside the circle."""
    package = tmp_path / "engine"
    package.mkdir()
    (package / "__init__.py").write_text("from .a import x\n")
    (package / "a.py").write_text("from .b import y\nx = 1\n")
    (package / "b.py").write_text("import numpy\nif True:\n    from . import a\ny = 2\n")
    (package / "c.py").write_text("from coordfit.engine.a import x\n"
                                  "from typing import TYPE_CHECKING\n"
                                  "if TYPE_CHECKING:\n    from coordfit.engine import b\n")
    graph = import_graph(tmp_path, packages=("engine",))
    e = "coordfit.engine"
    assert graph == {e: {f"{e}.a"}, f"{e}.a": {f"{e}.b"}, f"{e}.b": {f"{e}.a"},
                     f"{e}.c": {f"{e}.a"}}
    assert cycles(graph) == [[f"{e}.a", f"{e}.b"]]


def test_the_circle_finder_finds_a_circle_through_annotations(tmp_path):
    """The check above can fail on a circle closed by an import for annotations only
    (``if TYPE_CHECKING`` and ``if typing.TYPE_CHECKING``), which does not run."""
    package = tmp_path / "excel_addin"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "batch.py").write_text("from .dask_batch import run\nJob = object\n")
    (package / "dask_batch.py").write_text("from typing import TYPE_CHECKING\n"
                                           "if TYPE_CHECKING:\n    from .batch import Job\n"
                                           "from .summary import row\nrun = 1\n")
    (package / "summary.py").write_text("import typing\nif typing.TYPE_CHECKING:\n"
                                        "    from coordfit.excel_addin.batch import Job\n"
                                        "row = 2\n")
    a = "coordfit.excel_addin"
    running = import_graph(tmp_path, packages=("excel_addin",))
    assert cycles(running) == []
    read = import_graph(tmp_path, packages=("excel_addin",), which=imports_a_reader_sees)
    assert read == {a: set(), f"{a}.batch": {f"{a}.dask_batch"},
                    f"{a}.dask_batch": {f"{a}.batch", f"{a}.summary"},
                    f"{a}.summary": {f"{a}.batch"}}
    assert cycles(read) == [[f"{a}.batch", f"{a}.dask_batch", f"{a}.summary"]]


def test_no_function_local_import_but_the_lazy_ones():
    """A first-party module is imported inside a function only to load something slow or
    optional when it is used (LAZY_IMPORTS, each with its reason), never to dodge an
    import circle; and every entry of LAZY_IMPORTS is still needed."""
    local = import_graph(ROOT, which=function_local_imports)
    found = {(me, m) for me, names in local.items() for m in names}
    assert found - LAZY_IMPORTS.keys() == set()
    assert LAZY_IMPORTS.keys() - found == set()
