"""The mutation tool's --check applies mutmut's diffs to a copy of the sources
(mutation/run_mutants.py's apply_diff), as mutmut shows them."""
import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("run_mutants", ROOT / "mutation" / "run_mutants.py")
run_mutants = importlib.util.module_from_spec(spec)
spec.loader.exec_module(run_mutants)

SOURCE = '''class Geometry:
    def arms(self, lat, lon):
        """The lever arms north and
            east, metres."""
        rho, nu = self.radii
        lat = np.asarray(lat, dtype=float)
        return rho * lat, nu * lon


def bound(value, limit):
    return value if abs(value) > limit else repr(value)


def refuse(path):
    if path:
        raise InputError(f"setting geoid is {path!r}",
                         hint=(("geoid", None),))
'''

# a method as mutmut shows it: dedented by the class's indent, the docstring's
# continuation line as it was
METHOD_DIFF = '''--- pkg/geometry.py
+++ pkg/geometry.py
@@ -1,6 +1,6 @@
 def arms(self, lat, lon):
     """The lever arms north and
         east, metres."""
     rho, nu = self.radii
-    lat = np.asarray(lat, dtype=float)
+    lat = np.asarray(lat, dtype=None)
     return rho * lat, nu * lon'''


def write(tmp_path, text=SOURCE):
    path = tmp_path / "pkg" / "geometry.py"
    path.parent.mkdir()
    path.write_text(text, encoding="utf-8")
    return path


def test_a_methods_mutant_is_applied_at_the_classs_indent(tmp_path):
    path = write(tmp_path)
    applied = run_mutants.apply_diff(tmp_path, METHOD_DIFF)
    assert applied == (path, SOURCE)
    assert path.read_text(encoding="utf-8") == SOURCE.replace(
        "        lat = np.asarray(lat, dtype=float)", "        lat = np.asarray(lat, dtype=None)")


def test_a_module_functions_mutant_is_applied_as_shown(tmp_path):
    path = write(tmp_path)
    diff = ('--- pkg/geometry.py\n+++ pkg/geometry.py\n@@ -1,2 +1,1 @@\n'
            ' def bound(value, limit):\n'
            '-    return value if abs(value) > limit else repr(value)\n'
            '+    return value if abs(value) >= limit else repr(value)')
    assert run_mutants.apply_diff(tmp_path, diff) == (path, SOURCE)
    assert path.read_text(encoding="utf-8") == SOURCE.replace("abs(value) > limit",
                                                              "abs(value) >= limit")


def test_a_change_not_found_once_is_not_applied(tmp_path):
    path = write(tmp_path, SOURCE + "\n\n" + SOURCE.split("\n\n\n")[1] + "\n")  # bound twice
    diff = ('--- pkg/geometry.py\n+++ pkg/geometry.py\n@@ -1,2 +1,2 @@\n'
            ' def bound(value, limit):\n'
            '-    return value if abs(value) > limit else repr(value)\n'
            '+    return value if abs(value) >= limit else repr(value)')
    before = path.read_text(encoding="utf-8")
    assert run_mutants.apply_diff(tmp_path, diff) is None
    assert run_mutants.apply_diff(tmp_path, diff.replace("> limit", "< limit")) is None
    assert path.read_text(encoding="utf-8") == before


def test_two_lines_made_one_keep_the_indent_of_the_first(tmp_path):
    path = write(tmp_path)
    diff = ('--- pkg/geometry.py\n+++ pkg/geometry.py\n@@ -1,4 +1,3 @@\n'
            ' def refuse(path):\n'
            '     if path:\n'
            '-        raise InputError(f"setting geoid is {path!r}",\n'
            '-                         hint=(("geoid", None),))\n'
            '+        raise InputError(hint=(("geoid", None),))')
    assert run_mutants.apply_diff(tmp_path, diff) == (path, SOURCE)
    assert path.read_text(encoding="utf-8") == SOURCE.replace(
        'InputError(f"setting geoid is {path!r}",\n                         hint=',
        "InputError(hint=")
