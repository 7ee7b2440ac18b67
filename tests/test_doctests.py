"""The examples in the docstrings of coordfit's modules run as written.

The modules are imported by their installed names (``coordfit.engine.fit``, not a path
under the source tree), so each example runs against the one copy of the package the
rest of the suite uses."""
import doctest
import importlib
import io
import pkgutil

import pytest

from helpers import package_folders

PACKAGES = tuple(package_folders())


def module_names():
    """Every module of the installed namespace, found by walking each top folder."""
    names = []
    for name in PACKAGES:
        package = importlib.import_module(name)
        names.append(name)
        names += [info.name for info in pkgutil.walk_packages(package.__path__, name + ".")]
    return sorted(set(names) - {"coordfit.__main__"})


def examples_of(name):
    module = importlib.import_module(name)
    return [t for t in doctest.DocTestFinder().find(module, name) if t.examples]


def test_the_walk_finds_every_layer_and_their_examples():
    names = module_names()
    assert {"coordfit.engine.fit", "coordfit.engine.site.pipeline",
            "coordfit.excel_addin.jobs", "coordfit.excel_addin.frontends.cli",
            "coordfit.excel_addin.files.report",
            "coordfit.excel_addin.present.layout"} <= set(names)
    assert sum(len(examples_of(n)) for n in names) > 100


@pytest.mark.parametrize("name", module_names())
def test_docstring_examples(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # an example that writes a file writes it here
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    report = io.StringIO()
    for test in examples_of(name):
        runner.run(test, out=report.write)
    assert runner.failures == 0, report.getvalue()
