"""One input of a batch and the report it is to write: what the batch plans, the dask
tasks run and the summary's rows name.

Examples
--------
>>> from pathlib import Path
>>> job = Job("job.xlsx", "job.xlsx", None, Path("out/job_report.xlsx"))
>>> job.output.name, job.skip_reason, job.fresh
('job_report.xlsx', '', False)
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass
class Job:
    """One input of a batch and the report it is to write.

    Attributes
    ----------
    item : str
        The input as given: a workbook, or a pair ``MEASURED.csv,REFERENCE.csv``.
    first, second : str, str or None
        The workbook (``second`` None), or the measured and the reference point file.
    output : Path or None
        The report's path; None for an input that is skipped.
    skip_reason : str
        Why the input is skipped (blank when it is not).
    fresh : bool
        The output did not exist when the batch was planned.
    """

    item: str
    first: str
    second: str | None
    output: Path | None          # None: skipped
    skip_reason: str = ""
    fresh: bool = False          # the output did not exist when the batch was planned
