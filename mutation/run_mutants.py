"""Mutation testing of the formulas users rely on, with mutmut (``make mutants``).

mutmut imports the mutated code under the module names that the file paths give, but
the source folders here are installed under other names (``engine/`` is
``coordfit.engine``, as setup.py maps them). So the run takes place in a staging copy,
``build/mutation/``, laid out as the installed package: ``coordfit/engine/``,
``coordfit/excel_addin/``, ... beside copies of the tests and of everything they read
from the project root. mutmut's own cache lives there, so a second run only runs the
mutants of functions that changed.

After the run the report ``mutation/REPORT.md`` is written: every surviving mutant is
either judged equivalent in ``mutation/equivalent/*.toml`` (with the reason) or listed as
not yet killed. The score counts killed mutants among the non-equivalent ones.

Examples
--------
``python mutation/run_mutants.py`` stages, runs and reports;
``python mutation/run_mutants.py --report-only`` rewrites the report from the last run.
"""
from __future__ import annotations  # run with Python 3.11 or newer (tomllib)

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]
STAGE = ROOT / "build" / "mutation"
EQUIVALENT = ROOT / "mutation" / "equivalent"  # one TOML file per module group
REPORT = ROOT / "mutation" / "REPORT.md"
PLANTED = ROOT / "mutation" / "planted.toml"

# installed package -> source folder, as setup.py maps them
PACKAGE_FOLDERS = {"engine": "engine", "excel_addin": "excel_addin", "examples": "examples"}

# the modules whose formulas and checks users rely on
SCOPE = [
    "coordfit/engine/stats.py",
    "coordfit/engine/statistical_tests.py",
    "coordfit/engine/quantiles.py",
    "coordfit/engine/precision.py",
    "coordfit/engine/robust.py",
    "coordfit/engine/checkpoints.py",
    "coordfit/engine/units.py",
    "coordfit/engine/exports.py",
    "coordfit/engine/site/*",
    "coordfit/engine/matching/*",
    "coordfit/excel_addin/verdicts.py",
    "coordfit/excel_addin/present/escaping.py",
    "coordfit/excel_addin/files/safe_write.py",
]

# copied beside the package: the tests read examples/, setup.py, the template, the
# source folders (the layer tests) and this script (its own tests) relative to the
# project root
ALSO_COPY = ["examples", "templates", "setup.py", "README.md", "ARCHITECTURE.md", "Makefile",
             "engine", "excel_addin", "bench", ".ci", "mutation"]

# survivors of a mutant status that counts as killed
KILLED = {"killed", "timeout", "segfault", "caught by type check"}


def copy_tree(source: Path, target: Path) -> None:
    """Copy ``source`` to ``target``, keeping times, removing what the source no longer has."""
    if source.is_file():
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(source, target)
        return
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(source, target, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))


def mutmut_settings() -> str:
    """The staging pyproject.toml: the project's pytest options and mutmut's."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    pytest_options = project["tool"]["pytest"]["ini_options"]

    def toml_list(items: list[str]) -> str:
        return "[" + ", ".join(f'"{item}"' for item in items) + "]"

    return "\n".join([
        "[tool.pytest.ini_options]",
        f"testpaths = {toml_list(pytest_options['testpaths'])}",
        f"markers = {toml_list(pytest_options['markers'])}",
        "",
        "[tool.mutmut]",
        'source_paths = ["coordfit"]',
        f"only_mutate = {toml_list(SCOPE)}",
        f"also_copy = {toml_list(ALSO_COPY)}",
        # the fast suite; the slow tests (kill -9, clusters, LibreOffice) kill no formula.
        # The stats run (which tests reach which function) runs in one process: under
        # pytest-xdist the mapping kept the tests of 26 of the 76 test files, so the
        # mutants ran without the tests that kill them
        'pytest_add_cli_args = ["-m", "not slow", "-p", "no:cacheprovider"]',
        "",
    ])


def stage(target: Path = STAGE, source: Path = ROOT) -> None:
    """Lay out ``target`` as the installed package, beside the tests, from the tree at
    ``source`` (the work tree, or an export of a commit)."""
    target.mkdir(parents=True, exist_ok=True)
    package = target / "coordfit"
    package.mkdir(exist_ok=True)
    for name in ("__init__.py", "__main__.py"):
        copy_tree(source / "coordfit" / name, package / name)
    for package_name, folder in PACKAGE_FOLDERS.items():
        copy_tree(source / folder, package / package_name)
    for name in ["tests", *ALSO_COPY]:
        copy_tree(source / name, target / name)
    (target / "pyproject.toml").write_text(mutmut_settings(), encoding="utf-8")


def exported_commit(ref: str) -> Path:
    """The tree of commit ``ref`` (``git archive``), without the work tree's edits."""
    export = ROOT / "build" / "mutation-commit"
    shutil.rmtree(export, ignore_errors=True)
    export.mkdir(parents=True)
    archive = subprocess.run(["git", "archive", "--format=tar", ref], cwd=ROOT,
                             capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(export)], input=archive, check=True)
    return export


def run_planted() -> int:
    """Plant each bug of mutation/planted.toml alone in a staging copy and run its tests;
    returns the number of bugs that no test caught."""
    bugs = tomllib.loads(PLANTED.read_text(encoding="utf-8"))["bug"]
    target = ROOT / "build" / "planted"
    stage(target)
    env = dict(os.environ, PYTHONPATH=str(target), PYTHONDONTWRITEBYTECODE="1")
    probe = "import coordfit.engine; print(coordfit.engine.__file__)"
    where = subprocess.run([sys.executable, "-c", probe], cwd=target, env=env,
                           capture_output=True, text=True).stdout.strip()
    if not Path(where).is_relative_to(target):
        print(f"the staging copy is not imported ({where})", file=sys.stderr)
        return len(bugs)
    missed = 0
    for bug in bugs:
        path = target / "coordfit" / bug["file"]
        original = path.read_text(encoding="utf-8")
        if original.count(bug["find"]) != 1:
            print(f"{bug['name']}: the text to replace is not found once in {bug['file']}")
            missed += 1
            continue
        path.write_text(original.replace(bug["find"], bug["replace"]), encoding="utf-8")
        try:
            code = subprocess.call([sys.executable, "-m", "pytest", "-q", "-x",
                                    "-p", "no:cacheprovider", *bug["tests"]], cwd=target,
                                   env=env, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL)
        finally:
            path.write_text(original, encoding="utf-8")
        caught = code == 1  # 1: tests failed; anything else is no verdict
        missed += not caught
        print(f"{'caught' if caught else 'MISSED'}  {bug['name']} (pytest exit {code})")
    return missed


def apply_diff(root: Path, diff: str) -> tuple[Path, str] | None:
    """Apply a mutant's diff (``mutmut show``) to the copy under ``root``; returns the
    file and its original text, or None when the change is not found once.

    mutmut shows a method without its class's indent but leaves the continuation lines
    of its docstring as they were, so the diff's lines are found by their text without
    leading white space, and each ``+`` line takes the indent of the ``-`` line beside it
    in the file, shifted as in the diff."""
    lines = diff.splitlines()
    target = next((line[4:].strip() for line in lines if line.startswith("+++ ")), None)
    hunk = next((k for k, line in enumerate(lines) if line.startswith("@@")), None)
    if target is None or hunk is None:
        return None
    body = [line for line in lines[hunk:] if not line.startswith("@@")]
    path = root / target
    original = path.read_text(encoding="utf-8")
    text = original.split("\n")
    old = [line[1:] for line in body if not line.startswith("+")]
    key = [line.strip() for line in old]
    starts = [i for i in range(len(text) - len(key) + 1)
              if [line.strip() for line in text[i:i + len(key)]] == key]
    if len(starts) != 1:
        return None

    def indent(line: str) -> int:
        return len(line) - len(line.lstrip())

    result, at, shift = text[:starts[0]], starts[0], 0
    for line in body:
        sign, content = line[:1], line[1:]
        if sign == "+":
            result.append(" " * max(0, indent(content) + shift) + content.strip()
                          if content.strip() else "")
            continue
        shift = indent(text[at]) - indent(content)  # the file's indent of this line
        if sign != "-":
            result.append(text[at])
        at += 1
    path.write_text("\n".join(result + text[at:]), encoding="utf-8")
    return path, original


def check_mutants(names: list[str], tests: list[str]) -> int:
    """Apply each named mutant of the last run to a staging copy of today's sources and
    run ``tests`` against it (``--check``); returns how many no test killed."""
    target = ROOT / "build" / f"check-{os.getpid()}"
    stage(target)
    env = dict(os.environ, PYTHONPATH=str(target), PYTHONDONTWRITEBYTECODE="1")
    alive = 0
    try:
        for name in names:
            applied = apply_diff(target, mutant_diff(name))
            if applied is None:
                print(f"NOT APPLIED  {name}: its change is not found in today's source")
                alive += 1
                continue
            path, original = applied
            try:
                code = subprocess.call([sys.executable, "-m", "pytest", "-q", "-x",
                                        "-p", "no:cacheprovider", *tests], cwd=target,
                                       env=env, stdout=subprocess.DEVNULL,
                                       stderr=subprocess.DEVNULL)
            finally:
                path.write_text(original, encoding="utf-8")
            alive += code != 1
            print(f"{'killed' if code == 1 else 'ALIVE'}  {name} (pytest exit {code})")
    finally:
        shutil.rmtree(target, ignore_errors=True)
    return alive


def run_mutmut(max_children: int, names: list[str] | None = None) -> int:
    """``mutmut run`` in the staging copy (only the mutants ``names``, if given, which it
    then tests again whatever their last result); its exit code."""
    mutmut = Path(sys.executable).with_name("mutmut")
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    return subprocess.call([str(mutmut), "run", "--max-children", str(max_children),
                            *(names or [])], cwd=STAGE, env=env)


def survivors(statuses: dict[str, str]) -> list[str]:
    """The mutants of the last run that were tested and not killed."""
    return sorted(name for name, status in statuses.items()
                  if status not in KILLED and status != "not checked")


def mutant_statuses() -> dict[str, str]:
    """Every mutant of the last run and its status (``mutmut results --all true``)."""
    mutmut = Path(sys.executable).with_name("mutmut")
    out = subprocess.run([str(mutmut), "results", "--all", "true"], cwd=STAGE,
                         capture_output=True, text=True, check=True).stdout
    statuses = {}
    for line in out.splitlines():
        name, sep, status = line.strip().rpartition(": ")
        if sep and "__mutmut_" in name:
            statuses[name] = status
    return statuses


def mutant_diff(name: str) -> str:
    """The mutant's change as a unified diff (``mutmut show``)."""
    mutmut = Path(sys.executable).with_name("mutmut")
    return subprocess.run([str(mutmut), "show", name], cwd=STAGE, capture_output=True,
                          text=True).stdout.strip()


DIFFS_SCRIPT = """
import json, sys
from mutmut.mutation.diff_apply import get_diff_for_mutant
print(json.dumps({name: get_diff_for_mutant(name) for name in json.load(sys.stdin)}))
"""


def mutant_diffs(names: list[str]) -> dict[str, str]:
    """The diffs of many mutants at once (one process, instead of ``mutmut show`` each)."""
    out = subprocess.run([sys.executable, "-c", DIFFS_SCRIPT], cwd=STAGE, text=True,
                         input=json.dumps(names), capture_output=True, check=True).stdout
    return json.loads(out)


def changed_lines(diff: str) -> list[str]:
    """The ``-`` and ``+`` lines of a diff, without the file headers."""
    return [line for line in diff.splitlines()
            if re.match(r"^[-+](?![-+]{2})", line)]


def module_of(name: str) -> str:
    """The module of a mutant's name (``coordfit.engine.stats.x_adjust__mutmut_3``)."""
    return re.split(r"\.x[_ǁ]", name, maxsplit=1)[0]


def write_report(statuses: dict[str, str]) -> tuple[int, int, int]:
    """Write mutation/REPORT.md; returns (killed, equivalent, not killed).

    Mutants a stopped run did not reach ("not checked") are counted apart: they are
    neither killed nor survivors."""
    judged: dict[str, dict] = {}
    for part in sorted(EQUIVALENT.glob("*.toml")):
        judged.update(tomllib.loads(part.read_text(encoding="utf-8")).get("mutant", {}))
    checked = {name: status for name, status in statuses.items() if status != "not checked"}
    survivors = sorted(name for name, status in checked.items() if status not in KILLED)
    diffs = mutant_diffs(survivors)
    equivalent, open_rows = {}, []
    for name in survivors:
        diff = changed_lines(diffs[name])
        entry = judged.get(name)
        if entry and entry.get("change") == [line.strip() for line in diff]:
            equivalent[name] = (diff, entry["reason"])
        else:
            open_rows.append((name, diff, checked[name]))
    killed = sum(1 for status in checked.values() if status in KILLED)
    lines = [
        "# Mutation testing report",
        "",
        "Written by `make mutants` (mutmut over the modules in `mutation/run_mutants.py`'s",
        "SCOPE, against the fast test suite). A survivor is either judged equivalent in",
        "`mutation/equivalent/*.toml`, with the reason, or listed below as not yet killed.",
        "Mutants that the run did not reach are counted as not checked.",
        "",
        "| module | mutants | not checked | killed | equivalent | not killed | score |",
        "|---|---|---|---|---|---|---|",
    ]
    modules = sorted({module_of(name) for name in statuses})
    for module in [*modules, "all"]:
        names = [n for n in statuses if module in ("all", module_of(n))]
        done = [n for n in names if n in checked]
        k = sum(1 for n in done if checked[n] in KILLED)
        e = sum(1 for n in done if n in equivalent)
        left = len(done) - k - e
        score = f"{100 * k / (k + left):.1f} %" if k + left else "-"
        label = f"**{module}**" if module == "all" else f"`{module}`"
        lines.append(f"| {label} | {len(names)} | {len(names) - len(done)} | {k} | {e} | "
                     f"{left} | {score} |")
    lines += ["", "The score counts killed mutants among the checked, non-equivalent ones.",
              "", "## Not killed", ""]
    for name, diff, status in open_rows:
        lines += [f"### `{name}` ({status})", "", "```diff", *diff, "```", ""]
    if not open_rows:
        lines += ["None.", ""]
    lines += ["## Equivalent", ""]
    for name, (diff, reason) in equivalent.items():
        lines += [f"### `{name}`", "", reason, "", "```diff", *diff, "```", ""]
    REPORT.write_text("\n".join(lines), encoding="utf-8")
    return killed, len(equivalent), len(open_rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--report-only", action="store_true",
                        help="rewrite the report from the last run")
    parser.add_argument("--planted", action="store_true",
                        help="plant the bugs of mutation/planted.toml one at a time instead")
    parser.add_argument("--check", nargs="+", metavar="MUTANT",
                        help="apply these mutants of the last run to today's sources and run "
                             "the tests of --tests against each")
    parser.add_argument("--tests", nargs="+", default=["tests"],
                        help="the tests --check runs (default: all of tests/)")
    parser.add_argument("--commit", metavar="REF",
                        help="mutate the tree of this commit (e.g. HEAD) instead of the work "
                             "tree with its edits")
    parser.add_argument("--rerun-survivors", action="store_true",
                        help="test the survivors of the last run again (a test added since "
                             "may kill them; mutmut only tests again what the tests it knows "
                             "of cover)")
    parser.add_argument("--remap", action="store_true",
                        help="collect again which tests reach which function (mutmut's "
                             "stats), keeping the verdicts; needed when the mapping was "
                             "collected incompletely")
    parser.add_argument("--max-children", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args(argv)
    if args.check:
        return 1 if check_mutants(args.check, args.tests) else 0
    if args.planted:
        return 1 if run_planted() else 0
    if not args.report_only:
        if args.rerun_survivors and not (STAGE / "mutants").is_dir():
            print("no run to take the survivors of: run without --rerun-survivors first",
                  file=sys.stderr)
            return 2
        names = survivors(mutant_statuses()) if args.rerun_survivors else None
        if names == []:
            print("no survivors to test again")
            return 0
        stage(source=exported_commit(args.commit) if args.commit else ROOT)
        if args.remap:
            (STAGE / "mutants" / "mutmut-stats.json").unlink(missing_ok=True)
        code = run_mutmut(args.max_children, names)
        if code:
            print(f"mutmut run ended with exit code {code}", file=sys.stderr)
            return code
    killed, equivalent, open_count = write_report(mutant_statuses())
    print(f"killed {killed}, equivalent {equivalent}, not killed {open_count}: "
          f"see {REPORT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
