"""The ``coordfit`` command line.

Exit codes: 0 done; 2 bad input; 3 the geometry cannot give the asked model;
4 matching found no solution. Messages go to stderr without a traceback
(set ``COORDFIT_DEBUG=1`` to see one).

Examples
--------
::

    coordfit fit examples/seed1_measured.csv examples/seed1_reference.csv --model rigid
    coordfit fit measured.csv design.csv --json > fit.json
    coordfit apply more_points.csv --params fit.json --out transformed.csv
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import click
import numpy as np

import engine
from engine.errors import CoordfitError, InputError

from .safe_write import write_text_atomically
from .textreport import format_number, summary_lines

MODEL_CHOICES = click.Choice(list(engine.MODELS))
METHOD_CHOICES = click.Choice(list(engine.METHODS))


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(engine.__version__, prog_name="coordfit")
def main():
    """coordfit: rigorous 3D coordinate transformations between two point tables."""


@main.command("fit")
@click.argument("source", type=click.Path(dir_okay=False))
@click.argument("target", type=click.Path(dir_okay=False))
@click.option("--model", type=MODEL_CHOICES, default="similarity", show_default=True,
              help="rigid (6), similarity (7, Helmert), affine (12), translation (3), "
                   "helmert2d (4, plane; heights pass through).")
@click.option("--method", type=METHOD_CHOICES, default="svd", show_default=True,
              help="Estimator; statistics always come from the rigorous model.")
@click.option("--match", "match_mode", type=click.Choice(list(engine.MATCH_MODES)),
              default="name", show_default=True,
              help="How common points are found: equal names; distance matching from known "
                   "pairs (equal names plus --known); free matching without names.")
@click.option("--known", multiple=True, metavar="MEASURED=REFERENCE",
              help="A known pair for --match distance (repeatable).")
@click.option("--tolerance", type=float, default=None,
              help="Matching tolerance in coordinate units (default: automatic).")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of free matching's random sampling.")
@click.option("--ignore-case", is_flag=True, help="Match names trimmed and case-insensitively.")
@click.option("--convention", type=click.Choice(["position_vector", "coordinate_frame"]),
              default="position_vector", show_default=True, help="Helmert angle signs.")
@click.option("--fixed-scale", type=float, default=None,
              help="Hold the similarity scale at this value.")
@click.option("--lock", "locked", default="",
              help="Comma-separated parameters held at zero, e.g. rx,ry for rotation about Z only.")
@click.option("--no-weights", is_flag=True, help="Ignore sigma/weight columns.")
@click.option("--outlier-threshold", type=float, default=3.0, show_default=True,
              help="Flag points whose standardized residual exceeds this.")
@click.option("--decimals", type=click.IntRange(0, 12), default=4, show_default=True,
              help="Decimals of coordinates and residuals in the table.")
@click.option("--units", default="", help="Label of the coordinate unit in the table, e.g. mm or m.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of the table.")
@click.option("--apply", "apply_path", type=click.Path(dir_okay=False), default=None,
              help="Also transform the points of this file with the fitted parameters.")
@click.option("--out", "out_path", type=click.Path(dir_okay=False), default=None,
              help="With --apply: write the transformed points to this CSV file.")
@click.option("--force", is_flag=True, help="Overwrite an existing --out file.")
def fit_command(source, target, model, method, match_mode, known, tolerance, seed, ignore_case,
                convention, fixed_scale, locked,
                no_weights, outlier_threshold, decimals, units, as_json, apply_path, out_path, force):
    """Fit the transformation from SOURCE (measured) to TARGET (reference) points.

    Files: CSV or TXT, one point per line as name, x, y, z [, sigma]; header
    optional; comma, semicolon (decimal comma allowed), tab or space separated.
    Or a coordfit workbook: its Measured table as SOURCE, its Reference table as
    TARGET (the same workbook may be given for both).
    """
    def run():
        src = load_points(source, "Measured")
        dst = load_points(target, "Reference")
        result = engine.fit(src, dst, model=model, method=method, match=match_mode,
                            known=_known_pairs(known), tolerance=tolerance, seed=seed,
                            ignore_case=ignore_case, fixed_scale=fixed_scale,
                            locked=[p for p in locked.split(",") if p.strip()],
                            use_weights=not no_weights, convention=convention,
                            outlier_threshold=outlier_threshold)
        applied = load_points(apply_path, "Measured") if apply_path else None
        moved = result.transform.apply(applied.coords) if applied is not None else None
        if out_path and applied is None:
            raise InputError("--out goes with --apply POINTS.csv")
        if out_path:
            write_points_csv(out_path, applied.names, moved, force=force, decimals=decimals + 2)
        if as_json:
            data = result.to_dict()
            if applied is not None:
                data["applied"] = [{"name": n, "x": x, "y": y, "z": z}
                                   for n, (x, y, z) in zip(applied.names, moved.tolist())]
            click.echo(json.dumps(data, indent=1))
            return
        for line in summary_lines(result, source_label=src.label, target_label=dst.label,
                                  decimals=decimals, units=units):
            click.echo(line)
        if applied is not None and not out_path:
            click.echo("")
            click.echo(f"transformed points of {applied.label}:")
            click.echo(points_csv_text(applied.names, moved, decimals + 2), nl=False)
        elif out_path:
            click.echo(f"\nwrote {len(applied)} transformed points to {out_path}")

    _guarded(run)


@main.command("apply")
@click.argument("points", type=click.Path(dir_okay=False))
@click.option("--params", "params_path", required=True, type=click.Path(dir_okay=False),
              help="JSON written by 'coordfit fit --json'.")
@click.option("--inverse", is_flag=True, help="Transform from the reference back to the measured system.")
@click.option("--out", "out_path", type=click.Path(dir_okay=False), default=None,
              help="Write the CSV here instead of standard output.")
@click.option("--force", is_flag=True, help="Overwrite an existing --out file.")
@click.option("--decimals", type=click.IntRange(0, 12), default=6, show_default=True)
def apply_command(points, params_path, inverse, out_path, force, decimals):
    """Transform POINTS with stored parameters."""
    def run():
        pts = load_points(points, "Measured")
        transform = engine.transform_from_dict(_read_params(params_path))
        if inverse:
            transform = transform.inverse()
        moved = transform.apply(pts.coords)
        if out_path:
            write_points_csv(out_path, pts.names, moved, force=force, decimals=decimals)
        else:
            click.echo(points_csv_text(pts.names, moved, decimals), nl=False)

    _guarded(run)


@main.command("template")
@click.argument("path", type=click.Path(dir_okay=False))
@click.option("--example", is_flag=True, help="Fill in the first paper's Table 1.")
@click.option("--force", is_flag=True, help="Overwrite an existing file.")
def template_command(path, example, force):
    """Write a fresh coordfit workbook template to PATH."""
    def run():
        from .template import build_template
        from .workbook_io import save_workbook

        save_workbook(build_template(example=example), path, force=force)
        click.echo(f"wrote {path}")

    _guarded(run)


@main.command("report")
@click.argument("workbook", type=click.Path(dir_okay=False))
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Report file (default: WORKBOOK_report.xlsx beside the input).")
@click.option("--force", is_flag=True, help="Overwrite an existing report.")
def report_command(workbook, output, force):
    """Fit the points of a template WORKBOOK and write a report workbook.

    The input workbook is only read, never changed.
    """
    def run():
        from .report import make_report

        out, result = make_report(workbook, output, force=force)
        for line in summary_lines(result, source_label="Measured", target_label="Reference"):
            click.echo(line)
        click.echo(f"\nwrote {out}")

    _guarded(run)


@main.command("batch")
@click.argument("inputs", nargs=-1, required=True)
@click.option("-o", "--outdir", required=True, type=click.Path(file_okay=False),
              help="Folder for the reports and summary.xlsx / summary.csv.")
@click.option("--model", type=MODEL_CHOICES, default=None,
              help="For CSV pairs: the model (workbooks use their Settings sheet).")
@click.option("--method", type=METHOD_CHOICES, default=None, help="For CSV pairs: the solver.")
@click.option("--match", "match_mode", type=click.Choice(list(engine.MATCH_MODES)), default=None,
              help="For CSV pairs: the matching mode.")
@click.option("--force", is_flag=True, help="Overwrite existing reports.")
def batch_command(inputs, outdir, model, method, match_mode, force):
    """Write one report per input and a summary of them all.

    INPUTS are template workbooks, or pairs of point files written as
    MEASURED.csv,REFERENCE.csv. A bad input is reported in the summary and
    does not stop the others.
    """
    def run():
        from .batch import default_settings, run_batch, write_summary

        settings = default_settings(model=model, solver=method, matching=match_mode)
        rows = run_batch(inputs, outdir, settings=settings, force=force)
        xlsx, csv_path = write_summary(rows, outdir)
        failed = [r for r in rows if r["status"] != "ok"]
        click.echo(f"{len(rows) - len(failed)} of {len(rows)} inputs done; summary: {xlsx}, "
                   f"{csv_path}")
        for r in failed:
            click.echo(f"  {r['input']}: {r['message']}", err=True)
        if failed and len(failed) == len(rows):
            sys.exit(max(int(r["status"].split()[-1]) for r in failed))

    _guarded(run)


@main.command("lite")
@click.option("--outdir", type=click.Path(file_okay=False), default=None,
              help="Write main.py and requirements.txt here instead of printing them.")
@click.option("--force", is_flag=True, help="Overwrite existing files.")
def lite_command(outdir, force):
    """Print (or write) the main.py and requirements.txt to paste into xlwings Lite."""
    def run():
        from .lite import lite_files

        files = lite_files()
        if outdir is None:
            for name, text in files.items():
                click.echo(f"# ---- {name} ----")
                click.echo(text, nl=False)
            return
        out = Path(outdir)
        out.mkdir(parents=True, exist_ok=True)
        for name, text in files.items():
            target = out / name
            if target.exists() and not force:
                raise InputError("the file exists already: add --force", source=str(target))
            target.write_text(text, encoding="utf-8")
            click.echo(f"wrote {target}")

    _guarded(run)


@main.command("demo")
@click.option("--outdir", type=click.Path(file_okay=False), default="out", show_default=True)
def demo_command(outdir):
    """Build the example workbook (first paper's Table 1) and its report, print the summary."""
    def run():
        from .report import make_report
        from .template import build_template
        from .workbook_io import read_input, save_workbook

        out = Path(outdir)
        out.mkdir(parents=True, exist_ok=True)
        book = out / "example.xlsx"
        save_workbook(build_template(example=True), book, force=True)
        report, result = make_report(book, out / "example_report.xlsx", force=True)
        data = read_input(book)
        click.echo("Example: Li et al. (2015), Table 1, 8 points in mm, rigid model.")
        for method in ("rodrigues", "iterative"):
            res = engine.fit(data.measured, data.reference, model="rigid", method=method)
            extra = f" after {res.iterations} rounds" if method == "iterative" else ""
            click.echo(f"  {method:<9} RMS {format_number(res.rms, 4)}{extra}")
        click.echo("")
        for line in summary_lines(result, source_label="Measured", target_label="Reference",
                                  units="mm"):
            click.echo(line)
        click.echo(f"\nwrote {book} and {report}")

    _guarded(run)


# ---------------------------------------------------------------------- helpers
def load_points(path, table: str) -> engine.PointSet:
    """Points of a CSV/TXT file, or of a template workbook's ``table`` (all its rows
    marked for use)."""
    if Path(path).suffix.lower() in (".xlsx", ".xlsm", ".xls"):
        from .workbook_io import read_input

        book = read_input(path)
        return book.measured if table == "Measured" else book.reference
    return engine.read_points(path)


def _known_pairs(items) -> list[tuple[str, str]]:
    pairs = []
    for item in items:
        a, sep, b = item.partition("=")
        if not sep or not a.strip() or not b.strip():
            raise InputError(f"--known {item}: write a known pair as MEASURED=REFERENCE")
        pairs.append((a.strip(), b.strip()))
    return pairs


def _read_params(path) -> dict:
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except FileNotFoundError:
        raise InputError("parameter file not found: check the path", source=path) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON (line {exc.lineno}): use the output of "
                         "'coordfit fit --json'", source=path) from None


def points_csv_text(names, coords: np.ndarray, decimals: int) -> str:
    """``name,x,y,z`` lines with a header."""
    rows = ["name,x,y,z"]
    rows += [f"{n},{x:.{decimals}f},{y:.{decimals}f},{z:.{decimals}f}"
             for n, (x, y, z) in zip(names, coords)]
    return "\n".join(rows) + "\n"


def write_points_csv(path, names, coords, *, force: bool, decimals: int) -> None:
    """Write ``name,x,y,z`` atomically; refuse to replace a file unless ``force``."""
    write_text_atomically(path, points_csv_text(names, coords, decimals), force=force)


def _guarded(run) -> None:
    """Run a command body; turn coordfit errors into a message and exit code."""
    try:
        run()
    except CoordfitError as exc:
        click.echo(f"coordfit: error: {exc}", err=True)
        sys.exit(exc.exit_code)
    except Exception as exc:  # pragma: no cover - last line of defence
        if os.environ.get("COORDFIT_DEBUG"):
            raise
        click.echo(f"coordfit: internal error: {type(exc).__name__}: {exc} "
                   "(set COORDFIT_DEBUG=1 for details and please report it)", err=True)
        sys.exit(1)


if __name__ == "__main__":  # pragma: no cover
    main()
