"""The report as a client sees it: charts read from their XML, print set-up, and the PDF
of a 200-point job with outliers and check points, and of a free-matching job."""
import re
import shutil
import subprocess
import zipfile
from xml.etree import ElementTree

import numpy as np
import pytest
from click.testing import CliRunner
from openpyxl import load_workbook

from coordfit import engine
from coordfit.engine.rotations import opk_deg_to_matrix
from coordfit.excel_addin.files import pdf as pdf_module
from coordfit.excel_addin.frontends.cli import main

NS = {"c": "http://schemas.openxmlformats.org/drawingml/2006/chart",
      "a": "http://schemas.openxmlformats.org/drawingml/2006/main",
      "xdr": "http://schemas.openxmlformats.org/drawingml/2006/spreadsheetDrawing",
      "s": "http://schemas.openxmlformats.org/spreadsheetml/2006/main"}
HAVE_OFFICE = shutil.which("soffice") is not None and shutil.which("pdfinfo") is not None
BLUNDERS = {17: (0.05, 0, 0), 88: (0, -0.04, 0.01), 151: (0.03, 0.03, -0.02)}
CHECKS = (8, 58, 108, 158)  # Use = N in the measured table


def run(*args):
    result = CliRunner().invoke(main, [str(a) for a in args])
    return result.exit_code, result.stdout, result.stderr


def write_points(path, names, coords):
    with open(path, "w") as f:
        f.write("name,x,y,z\n")
        for n, xyz in zip(names, np.asarray(coords).tolist()):
            f.write(n + "," + ",".join(repr(v) for v in xyz) + "\n")


def job_200(folder, *, free=False):
    """200 points at UTM size, 2 mm noise, three blunders, four check points."""
    rng = np.random.default_rng(7)
    P = rng.uniform(-150, 150, (200, 3)) * [1, 1, 0.1] + [4.52e5, 5.41e6, 120.0]
    T = engine.SimilarityTransform(1.0, opk_deg_to_matrix(0.002, -0.001, 37.5),
                                   [250.0, -310.0, 4.0], kind="rigid")
    Q = T(P) + rng.normal(0, 0.002, P.shape)
    for k, bias in BLUNDERS.items():
        Q[k] += bias
    names = [f"P{k:03d}" for k in range(200)]
    write_points(folder / "m.csv", [f"M{k:03d}" for k in range(200)] if free else names, P)
    write_points(folder / "r.csv", names, Q)
    job = folder / "job.xlsx"
    options = ["--model", "rigid", "--tolerance", "0.02", "--units", "m", "--project", "Hall 3",
               "--operator", "A. Surveyor"] + (["--match", "free"] if free else [])
    assert run("template", job, "--measured", folder / "m.csv", "--reference",
               folder / "r.csv", *options)[0] == 0
    if not free:
        wb = load_workbook(job)
        for k in CHECKS:
            wb["Measured"].cell(row=k + 2, column=5, value="N")
        wb.save(job)
    return job


def chart_parts(report):
    """(title, chart XML root, (width, height) in EMU) of every chart of the Charts sheet."""
    z = zipfile.ZipFile(report)
    sheets = {s.get("name"): i + 1 for i, s in enumerate(
        ElementTree.fromstring(z.read("xl/workbook.xml")).find("s:sheets", NS))}
    rels = z.read(f"xl/worksheets/_rels/sheet{sheets['Charts']}.xml.rels").decode()
    drawing = re.search(r'Target="/?(?:\.\./)?(?:xl/)?(drawings/drawing\d+\.xml)"', rels).group(1)
    drawing_xml = ElementTree.fromstring(z.read(f"xl/{drawing}"))
    drawing_rels = z.read(f"xl/drawings/_rels/{drawing.split('/')[1]}.rels").decode()
    targets = dict(re.findall(r'Id="(\w+)"[^>]*Target="/?(?:\.\./)?(?:xl/)?(charts/chart\d+'
                              r'\.xml)"', drawing_rels) or
                   [(b, a) for a, b in re.findall(r'Target="/?(?:\.\./)?(?:xl/)?(charts/chart\d+'
                                                  r'\.xml)"[^>]*Id="(\w+)"', drawing_rels)])
    out = []
    for anchor in drawing_xml:
        ext = anchor.find("xdr:ext", NS)
        rid = anchor.find(".//c:chart", NS).get(
            "{http://schemas.openxmlformats.org/officeDocument/2006/relationships}id")
        root = ElementTree.fromstring(z.read(f"xl/{targets[rid]}"))
        title = "".join(t.text for t in root.find("c:chart/c:title", NS).iter(f"{{{NS['a']}}}t"))
        out.append((title, root, (int(ext.get("cx")), int(ext.get("cy")))))
    return out


def flagged_points(report):
    rows = list(load_workbook(report)["Residuals"].iter_rows(min_row=2, values_only=True))
    return [r[1] for r in rows if r[8] == "yes"]


def test_plan_view_is_to_scale_and_names_every_flagged_point(tmp_path):
    job = job_200(tmp_path)
    code, out, err = run("report", job)
    assert code == 0, err
    report = tmp_path / "job_report.xlsx"
    flagged = flagged_points(report)
    assert sorted(flagged) == ["P017", "P088", "P151"]  # the three blunders, nothing else
    charts = {title: (root, size) for title, root, size in chart_parts(report)}
    plan_title = next(t for t in charts if t.startswith("Plan-view residuals"))
    assert re.match(r"Plan-view residuals \(arrow = [\d.]+ m, vectors x \d+\)", plan_title)
    root, (cx, cy) = charts[plan_title]
    # the scatter chart names its x axis first, then its y axis
    x_id, y_id = (a.get("val") for a in root.findall(".//c:scatterChart/c:axId", NS))
    axes = {ax.find("c:axId", NS).get("val"): ax for ax in root.iter(f"{{{NS['c']}}}valAx")}
    span = {key: float(axes[i].find("c:scaling/c:max", NS).get("val"))
            - float(axes[i].find("c:scaling/c:min", NS).get("val"))
            for key, i in (("b", x_id), ("l", y_id))}
    layout = root.find("c:chart/c:plotArea/c:layout/c:manualLayout", NS)
    w, h = (float(layout.find(f"c:{k}", NS).get("val")) for k in ("w", "h"))
    assert layout.find("c:layoutTarget", NS).get("val") == "inner"
    per_x, per_y = span["b"] / (w * cx), span["l"] / (h * cy)
    assert per_x == pytest.approx(per_y, rel=1e-9)  # a metre is as long across as up
    series = root.findall(".//c:ser", NS)
    names = [s.find("c:tx/c:v", NS).text for s in series if s.find("c:tx/c:v", NS) is not None]
    for name in flagged:  # each flagged point: its own series, labelled with its name
        ser = next(s for s in series if s.find("c:tx/c:v", NS) is not None
                   and s.find("c:tx/c:v", NS).text == name)
        assert ser.find("c:dLbls/c:showSerName", NS).get("val") == "1"
    assert "Check points" in names and any(n.startswith("scale arrow") for n in names)
    # dS and dZ: the flagged bars carry their point's name
    for prefix in ("Residual length dS", "Height residual dZ"):
        root = next(r for t, (r, _) in charts.items() if t.startswith(prefix))
        ser = [s for s in root.findall(".//c:barChart/c:ser", NS)
               if s.find("c:dLbls", NS) is not None]
        assert len(ser) == 1 and ser[0].find("c:dLbls/c:showCatName", NS).get("val") == "1"
    ds_root = next(r for t, (r, _) in charts.items() if t.startswith("Residual length dS"))
    assert ds_root.find(".//c:lineChart/c:ser/c:tx/c:v", NS).text == "Tolerance"
    hist = next(r for t, (r, _) in charts.items() if t.startswith("Histogram of dS"))
    assert hist.find(".//c:barChart/c:grouping", NS).get("val") == "stacked"
    counts = [float(v.text) for v in hist.findall(".//c:ser/c:val//c:v", NS)]
    assert counts == [] or sum(counts) == 196  # values are cached only by Excel


def test_print_setup_of_every_sheet(tmp_path):
    job = job_200(tmp_path)
    assert run("report", job)[0] == 0
    wb = load_workbook(tmp_path / "job_report.xlsx")
    for ws in wb.worksheets:
        assert ws.page_setup.fitToWidth == 1 and ws.sheet_properties.pageSetUpPr.fitToPage
        assert ws.oddFooter.right.text == "page &P of &N"
        assert ws.oddHeader.left.text == "Hall 3 / A. Surveyor"
        assert ws.oddHeader.center.text == "job.xlsx"
        if ws.title not in ("Summary", "Charts"):  # the header row on every page
            assert ws.print_title_rows == "$1:$1", ws.title
    assert wb["Residuals"].page_setup.fitToHeight == 0  # as many pages as its rows need
    assert wb["Charts"].page_setup.orientation == "landscape"
    summary = {r[0]: r[1] for r in wb["Summary"].iter_rows(values_only=True) if r[0]}
    assert summary["Project"] == "Hall 3" and summary["Operator"] == "A. Surveyor"
    # no header wider than its column (nothing clipped, no ###)
    for ws in (wb["Residuals"], wb["Transformed"], wb["Matching"]):
        for cell in ws[1]:
            if cell.value:
                width = ws.column_dimensions[cell.column_letter].width
                assert width >= len(str(cell.value)), (ws.title, cell.value)


def test_cells_keep_their_formats_styles_and_merges(tmp_path):
    """What the streamed writer gives each cell: the column's number format on numbers,
    the header style, the PROJ string merged and wrapped over B:F, frozen header rows,
    the dS colour scale and the outlier highlight."""
    job = job_200(tmp_path)
    assert run("report", job)[0] == 0
    wb = load_workbook(tmp_path / "job_report.xlsx")
    res = wb["Residuals"]
    header = res["A1"]
    assert header.value == "Measured" and header.font.b
    assert header.fill.fgColor.rgb.endswith("DDEBF7") and header.alignment.horizontal == "center"
    assert res["D2"].number_format == "0.0000" and res["H2"].number_format == "0.00"
    assert isinstance(res["D2"].value, float) and res["A2"].number_format == "General"
    assert not res["A2"].font.b and res.freeze_panes == "A2"
    rules = {str(rng.sqref): [r.type for r in rules]
             for rng, rules in res.conditional_formatting._cf_rules.items()}
    assert rules == {"G2:G197": ["colorScale"], "A2:I197": ["expression"]}  # 196 common
    summary = wb["Summary"]
    row = next(c.row for c in summary["A"] if c.value == "PROJ string")
    texts = [c.row for c in summary["A"] if str(c.value or "").startswith(
        ("Reason: ", "Verdict note"))]
    assert texts  # the verdict's reasons and notes, wrapped as the PROJ string is
    assert sorted(str(r) for r in summary.merged_cells.ranges) == sorted(
        f"B{r}:F{r}" for r in [*texts, row])
    assert summary["A2"].value == "Verdict"
    assert summary["B2"].fill.fgColor.rgb.endswith(("FFC7CE", "C6EFCE"))
    assert summary.cell(row, 2).alignment.wrap_text
    assert summary.cell(row, 2).value.startswith("+proj=")
    assert summary.row_dimensions[row].height >= 30
    transformed = wb["Transformed"]
    assert transformed["B2"].number_format == "0.0000"
    assert isinstance(transformed["P2"].value, float) and transformed["P2"].number_format == "0.0"


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_OFFICE, reason="LibreOffice (soffice) and poppler-utils needed")
def test_200_point_report_prints_in_at_most_8_pages(tmp_path):
    job = job_200(tmp_path)
    code, out, err = run("report", job, "--pdf")
    assert code == 0, err
    pdf = tmp_path / "job_report.pdf"
    assert out.endswith(f"wrote {tmp_path / 'job_report.xlsx'} and {pdf}\n")
    info = subprocess.run(["pdfinfo", str(pdf)], capture_output=True, text=True, check=True)
    pages = int(re.search(r"Pages:\s+(\d+)", info.stdout).group(1))
    assert 3 <= pages <= 8
    text = subprocess.run(["pdftotext", "-layout", str(pdf), "-"], capture_output=True,
                          text=True, check=True).stdout
    assert "Plan-view residuals" in text and "Histogram of dS" in text
    assert "Check points (not in the fit)" in text and f"page {pages} of {pages}" in text
    assert "Transformed" not in text.split("\f")[0]  # the data sheets stay in the workbook
    subprocess.run(["pdftoppm", "-png", "-r", "40", str(pdf), str(tmp_path / "page")],
                   check=True)
    assert len(list(tmp_path.glob("page-*.png"))) == pages


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_OFFICE, reason="LibreOffice (soffice) and poppler-utils needed")
def test_free_matching_job_prints_its_matching(tmp_path):
    job = job_200(tmp_path, free=True)
    code, out, err = run("report", job, "--pdf")
    assert code == 0, err
    text = subprocess.run(["pdftotext", "-layout", str(tmp_path / "job_report.pdf"), "-"],
                          capture_output=True, text=True, check=True).stdout
    assert "Unmatched measured" in text and "free" in text  # how the pairs were found
    charts = chart_parts(tmp_path / "job_report.xlsx")
    assert len(charts) == 4


def test_pdf_without_libreoffice_is_a_clear_failure(tmp_path, monkeypatch):
    job = job_200(tmp_path)
    monkeypatch.setattr(pdf_module, "soffice_path", lambda: None)
    code, out, err = run("report", job, "--pdf")
    assert code == 5
    assert err == ("coordfit: error: job_report.pdf: the PDF needs LibreOffice (soffice), "
                   "which is not installed: install it (e.g. apt install libreoffice-calc), "
                   "or print the report workbook from Excel\n")
    assert (tmp_path / "job_report.xlsx").exists() and not (tmp_path / "job_report.pdf").exists()
