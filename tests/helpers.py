"""Paths and small helpers shared by the tests (import this, not conftest)."""
import ast
import io
import json
import zipfile
from pathlib import Path

from coordfit import engine

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
DATA = Path(__file__).resolve().parent / "data"


def package_folders() -> dict[str, str]:
    """Each installed package and the source folder it is built from, as setup.py maps
    them (``{"coordfit.engine": "engine", ...}``)."""
    tree = ast.parse((ROOT / "setup.py").read_text(encoding="utf-8"))
    return next(ast.literal_eval(node.value) for node in tree.body
                if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "FOLDERS")


def load_json(name):
    """A JSON file of tests/data."""
    with open(DATA / name, encoding="utf-8") as fh:
        return json.load(fh)


def published(dataset_id):
    """One published worked example of tests/data/published_datasets.json."""
    for ds in load_json("published_datasets.json")["datasets"]:
        if ds["id"] == dataset_id:
            return ds
    raise KeyError(dataset_id)


def point_sets(ds):
    """Source and target PointSets of a published dataset."""
    names = [p["name"] for p in ds["points"]]
    src = engine.PointSet.from_array([p["src"] for p in ds["points"]], names=names)
    dst = engine.PointSet.from_array([p["dst"] for p in ds["points"]], names=names)
    return src, dst


def edited_package(wb, edit) -> bytes:
    """The saved workbook ``wb`` with its parts passed through ``edit(name, data)``, which
    returns the new bytes (or None to leave the part out): the damaged, odd or macro
    workbooks that openpyxl itself would not write."""
    buffer = io.BytesIO()
    wb.save(buffer)
    out = io.BytesIO()
    with zipfile.ZipFile(buffer) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = edit(item.filename, src.read(item.filename))
            if data is not None:
                dst.writestr(item, data)
    return out.getvalue()
