"""The functions' fit cache: a recalculation on unchanged ranges returns the cached fit
without reading the tables again; a changed cell, another option or a cleared cache
reads them anew."""
import pytest

from coordfit.excel_addin.frontends import udf_core

M = [["Name", "X", "Y", "Z"]] + [[f"p{k}", float(k), float(k * k % 7), float(k % 3)]
                                 for k in range(1, 9)]


def _reference(rows, dx=10.0):
    return [rows[0]] + [[r[0], r[1] + dx, r[2] - 0.5 * dx, r[3] + 0.1] for r in rows[1:]]


@pytest.fixture
def reads(monkeypatch):
    """The number of tables the functions have read."""
    count = {"tables": 0}
    real = udf_core.read_table

    def counted(*args, **kwargs):
        count["tables"] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(udf_core, "read_table", counted)
    udf_core._cached_fit.cache_clear()
    yield count
    udf_core._cached_fit.cache_clear()


def test_a_recalculation_on_the_same_ranges_does_not_read_the_tables(reads):
    R = _reference(M)
    first = udf_core.rms(M, R)
    assert reads["tables"] == 2
    # the same contents in new lists (Excel passes each recalculation its own values)
    again = udf_core.rms([list(r) for r in M], [list(r) for r in R])
    table = udf_core.fit_table([list(r) for r in M], R)
    assert reads["tables"] == 2 and again == first
    assert dict((row[0], row[1]) for row in table)["rms"] == first


def test_a_changed_cell_or_option_reads_the_tables_anew(reads):
    R = _reference(M)
    udf_core.rms(M, R)
    changed = [list(r) for r in R]
    changed[3][1] += 0.001
    udf_core.rms(M, changed)
    assert reads["tables"] == 4
    udf_core.rms(M, R, model="translation")
    assert reads["tables"] == 6
    udf_core.rms(M, R)
    assert reads["tables"] == 6  # the first fit is still kept
    udf_core._cached_fit.cache_clear()
    udf_core.rms(M, R)
    assert reads["tables"] == 8


def test_the_cache_keeps_its_size_and_drops_the_oldest(reads, monkeypatch):
    monkeypatch.setattr(udf_core._cached_fit, "size", 2)
    for dx in (1.0, 2.0, 3.0):
        udf_core.rms(M, _reference(M, dx))
    assert reads["tables"] == 6
    udf_core.rms(M, _reference(M, 3.0))
    assert reads["tables"] == 6
    udf_core.rms(M, _reference(M, 1.0))  # dropped: read again
    assert reads["tables"] == 8


def test_a_failure_is_not_kept(reads):
    bad = [list(r) for r in M]
    bad[2][1] = "x"
    with pytest.raises(udf_core.ExcelFunctionError):
        udf_core.rms(bad, _reference(M))
    with pytest.raises(udf_core.ExcelFunctionError):
        udf_core.rms(bad, _reference(M))
    assert reads["tables"] == 2  # the measured table read (and refused) twice
