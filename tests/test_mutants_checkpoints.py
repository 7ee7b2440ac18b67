"""Check points: which points are paired, their residuals, dS, dH and dV, the local frame,
the points kept out alone and the note; every expected value is written out here."""
import numpy as np
import pytest

from coordfit.engine.checkpoints import (
    CheckPoints,
    check_pairs,
    check_points,
    kept_out_alone,
    paired_check_points,
)
from coordfit.engine.frames import LocalFrame, enu_rotation
from coordfit.engine.points import PointSet
from coordfit.engine.transform import Transform

SHIFT = Transform(np.eye(3), [1.0, 2.0, 3.0])


def points(names, coords=None):
    coords = np.arange(3 * len(names), dtype=float).reshape(-1, 3) if coords is None \
        else np.asarray(coords, dtype=float)
    return PointSet.from_array(coords, names=list(names))


def pick(ps, names):
    return ps.subset([ps.names.index(n) for n in names])


def test_check_pairs_are_the_names_in_both_tables_not_used_in_both_fits():
    """A point left out of either fit but named in both tables is a check point; a point
    used in both is not, and neither is a name only one table has."""
    src = points(["a", "b", "c", "d", "e"])
    dst = points(["e", "x", "d", "c", "b", "a"])
    si, ti = check_pairs(src, dst, pick(src, ["a", "b", "c"]), pick(dst, ["a", "c", "d"]))
    # b: not used in the reference; d: not used in the measured; e: in neither fit
    assert si.tolist() == [1, 3, 4]
    assert ti.tolist() == [4, 2, 0]


def test_check_pairs_with_every_point_used_are_empty():
    src = points(["a", "b"])
    si, ti = check_pairs(src, src, src, src)
    assert si.tolist() == [] and ti.tolist() == []


def test_check_pairs_ignoring_case_pair_trimmed_case_folded_names():
    """With ``ignore_case`` " A" and "a" are one point; without it they are not."""
    src = points(["A ", "b", "C"])
    dst = points(["a", "B", "c"])
    used_s, used_t = pick(src, ["b"]), pick(dst, ["B"])
    si, ti = check_pairs(src, dst, used_s, used_t, ignore_case=True)
    assert si.tolist() == [0, 2] and ti.tolist() == [0, 2]
    si, ti = check_pairs(src, dst, used_s, used_t)
    assert si.tolist() == [] and ti.tolist() == []


def test_check_pairs_of_reference_names_equal_ignoring_case_take_the_last():
    """Two reference points equal once case is ignored: the check point pairs with the
    later one."""
    src = points(["p", "q", "r"])
    dst = points(["Q", "P", "q", "R"])
    si, ti = check_pairs(src, dst, pick(src, ["p", "r"]), pick(dst, ["P", "R"]),
                         ignore_case=True)
    assert si.tolist() == [1] and ti.tolist() == [2]
    # the used reference points are found by their keys too
    si, ti = check_pairs(src, dst, src, pick(dst, ["P", "R"]), ignore_case=True)
    assert si.tolist() == [1] and ti.tolist() == [2]


def test_check_pairs_among_repeated_reference_keys_keep_the_last_row_and_skip_the_unknown():
    """Repeated reference keys: a check point may pair with the very last reference row,
    and a measured name the reference lacks pairs with nothing."""
    src = points(["p", "q", "r", "x"])
    dst = points(["Q", "P", "q", "R"])
    si, ti = check_pairs(src, dst, src, pick(dst, ["P"]), ignore_case=True)
    assert si.tolist() == [1, 2] and ti.tolist() == [2, 3]


def test_check_pairs_ignoring_case_find_used_points_by_their_keys():
    """A point used in both fits under names that differ only in case is no check point."""
    src = points(["A", "b"])
    dst = points(["a", "B"])
    si, ti = check_pairs(src, dst, pick(src, ["A"]), pick(dst, ["a", "B"]), ignore_case=True)
    assert si.tolist() == [1] and ti.tolist() == [1]


def test_check_points_residuals_are_reference_minus_the_moved_points():
    """dS is the 3-D length, dH the horizontal one, dV the height residual, and the
    reference coordinates and both tables' names are kept, in measured order."""
    src = points(["a", "b", "c", "d"], [[0, 0, 0], [10, 0, 0], [0, 10, 0], [5, 5, 5]])
    dst = points(["d", "c", "b", "a"],
                 [[6 + 3, 7 + 4, 8 + 12], [1, 12, 3], [11, 2, 3], [1, 2, 3]])
    cp = check_points(SHIFT, src, dst, pick(src, ["a", "b", "c"]), dst)
    assert cp.source_names == ("d",) and cp.target_names == ("d",)
    np.testing.assert_array_equal(cp.residuals, [[3.0, 4.0, 12.0]])
    assert cp.ds.tolist() == [13.0]
    assert cp.dh.tolist() == [5.0]
    assert cp.dv.tolist() == [12.0]
    assert cp.enu is None and cp.local is None
    np.testing.assert_array_equal(cp.target_coords, [[9.0, 11.0, 20.0]])
    assert len(cp) == 1
    assert cp.rms == 13.0


def test_check_points_pair_names_exactly_unless_case_is_ignored():
    """By default "A" and "a" are two points (no check point); with ``ignore_case`` they
    are one, and its residual is found."""
    src = points(["A", "b"], [[0, 0, 0], [1, 1, 1]])
    dst = points(["a", "b"], [[1, 2, 3 + 0.5], [2, 3, 4]])
    used_s, used_t = pick(src, ["b"]), pick(dst, ["b"])
    plain = check_points(SHIFT, src, dst, used_s, used_t)
    assert len(plain) == 0
    assert plain.alone_source == ("A",) and plain.alone_target == ("a",)
    folded = check_points(SHIFT, src, dst, used_s, used_t, ignore_case=True)
    assert folded.source_names == ("A",) and folded.target_names == ("a",)
    np.testing.assert_allclose(folded.residuals, [[0.0, 0.0, 0.5]])
    assert folded.alone_source == () and folded.alone_target == ()


def test_check_points_of_a_plane_model_leave_dz_unjudged():
    """``dims=2``: dZ is NaN and dS is the horizontal length."""
    src = points(["a", "b"], [[0, 0, 0], [1, 1, 1]])
    dst = points(["a", "b"], [[1, 2, 3], [1 + 1 + 3, 1 + 2 + 4, 50]])
    cp = check_points(SHIFT, src, dst, pick(src, ["a"]), dst, dims=2)
    assert cp.residuals[0, :2].tolist() == [3.0, 4.0] and np.isnan(cp.residuals[0, 2])
    assert cp.ds.tolist() == [5.0] and cp.dh.tolist() == [5.0]


def test_check_points_name_the_points_kept_out_alone():
    """Points kept out of the fit whose name the other table lacks are listed per
    table; a kept-out point with a partner is a check point instead."""
    src = points(["a", "b", "c", "m1", "m2"])
    dst = points(["a", "b", "c", "r1"])
    cp = check_points(SHIFT, src, dst, pick(src, ["a", "b"]), pick(dst, ["a", "b", "c"]))
    assert cp.source_names == ("c",)
    assert cp.alone_source == ("m1", "m2")
    assert cp.alone_target == ("r1",)


def test_check_points_without_any_are_empty():
    src = points(["a", "b"])
    cp = check_points(SHIFT, src, src, src, src)
    assert len(cp) == 0 and cp.residuals.shape == (0, 3)
    assert cp.ds.shape == (0,) and cp.dh.shape == (0,) and cp.target_coords.shape == (0, 3)
    assert np.isnan(cp.rms)
    assert cp.notes() == []
    assert cp.alone_source == () and cp.alone_target == ()


def test_kept_out_alone_compares_keys_when_case_is_ignored():
    every = points(["A", "b", "X"])
    other = points(["a", "B"])
    assert kept_out_alone(every, pick(every, ["b"]), other) == ("A", "X")
    assert kept_out_alone(every, pick(every, ["b"]), other, ignore_case=True) == ("X",)
    # a point used in the fit is never listed, whatever the other table holds
    assert kept_out_alone(every, every, points(["z"])) == ()


def test_kept_out_alone_finds_used_points_by_their_keys():
    every = points(["a", "X"])
    assert kept_out_alone(every, points(["A "]), points(["q"]), ignore_case=True) == ("X",)


def test_kept_out_alone_finds_the_other_tables_points_by_their_keys():
    every = points(["a", "X", "b"])
    other = points([" A", "B"])
    assert kept_out_alone(every, pick(every, ["b"]), other, ignore_case=True) == ("X",)


def test_paired_check_points_are_target_minus_moved():
    """Given pairs: residual, dS in 3-D (or in the plane for ``dims=2``), dH, and the
    target coordinates."""
    moved = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    target = np.array([[4.0, 5.0, 13.0], [6.0, 8.0, 2.0]])
    cp = paired_check_points(moved, target, ["m1", "m2"], ["r1", "r2"])
    assert cp.source_names == ("m1", "m2") and cp.target_names == ("r1", "r2")
    np.testing.assert_array_equal(cp.residuals, [[3.0, 4.0, 12.0], [6.0, 8.0, 2.0]])
    np.testing.assert_allclose(cp.ds, [13.0, np.sqrt(104.0)], rtol=1e-15)
    assert cp.dh.tolist() == [5.0, 10.0]
    np.testing.assert_array_equal(cp.target_coords, target)
    plane = paired_check_points(moved, target, ["m1", "m2"], ["r1", "r2"], dims=2)
    assert plane.ds.tolist() == [5.0, 10.0] and np.isnan(plane.residuals[:, 2]).all()
    assert plane.dh.tolist() == [5.0, 10.0]


def textbook_enu(lat, lon):
    """Rows east, north, up of the local frame at (lat, lon) in geocentric axes."""
    p, q = np.radians(lat), np.radians(lon)
    return np.array([[-np.sin(q), np.cos(q), 0.0],
                     [-np.sin(p) * np.cos(q), -np.sin(p) * np.sin(q), np.cos(p)],
                     [np.cos(p) * np.cos(q), np.cos(p) * np.sin(q), np.sin(p)]])


@pytest.mark.parametrize("lat, lon", [(48.0, 9.0), (10.0, -60.0), (-33.9, 151.2)])
def test_the_frames_rotation_is_the_textbook_east_north_up(lat, lon):
    np.testing.assert_allclose(enu_rotation(lat, lon), textbook_enu(lat, lon), atol=1e-15)


def test_the_local_frame_gives_enu_residuals_dh_and_dv():
    """In a local frame the residuals are east, north, up; dH is the horizontal length
    there and dV the up component."""
    lat, lon = 48.0, 9.0
    R = textbook_enu(lat, lon)
    frame = LocalFrame(lat, lon, "GRS80", R)
    enu = np.array([[3.0, 4.0, -2.0], [0.0, 1.0, 7.0]])
    geocentric = enu @ R  # rows of R are east, north, up: v = R^T enu
    cp = paired_check_points(np.zeros((2, 3)), geocentric, ["a", "b"], ["A", "B"])
    framed = cp.in_frame(frame)
    assert framed.local is frame
    np.testing.assert_allclose(framed.enu, enu, atol=1e-12)
    np.testing.assert_allclose(framed.dh, [5.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(framed.dv, [-2.0, 7.0], atol=1e-12)
    # the residuals themselves stay geocentric, as does dS
    np.testing.assert_array_equal(framed.residuals, cp.residuals)
    np.testing.assert_array_equal(framed.ds, cp.ds)
    assert cp.in_frame(None) is cp


def test_joined_check_points_follow_each_other_in_the_first_ones_frame():
    lat, lon = 10.0, -60.0
    R = textbook_enu(lat, lon)
    frame = LocalFrame(lat, lon, "GRS80", R)
    first = paired_check_points(np.zeros((1, 3)), np.array([[3.0, 4.0, 0.0]]) @ R,
                                ["a"], ["A"]).in_frame(frame)
    first = CheckPoints(first.source_names, first.target_names, first.residuals, first.ds,
                        first.dh, first.target_coords, ("s",), ("t",), first.local)
    second = paired_check_points(np.zeros((2, 3)),
                                 np.array([[6.0, 8.0, 1.0], [0.0, 2.0, 0.0]]) @ R,
                                 ["b", "c"], ["B", "C"])
    both = first.joined(second)
    assert both.source_names == ("a", "b", "c") and both.target_names == ("A", "B", "C")
    np.testing.assert_allclose(both.residuals, np.vstack([first.residuals,
                                                          second.residuals]))
    np.testing.assert_allclose(both.dh, [5.0, 10.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(both.ds, [5.0, np.sqrt(101.0), 2.0], atol=1e-12)
    np.testing.assert_allclose(both.target_coords, np.vstack([first.target_coords,
                                                              second.target_coords]))
    assert both.alone_source == ("s",) and both.alone_target == ("t",)
    assert both.local is frame


def test_none_is_empty_of_every_kind():
    cp = CheckPoints.none()
    assert cp.source_names == () and cp.target_names == ()
    assert cp.residuals.shape == (0, 3) and cp.target_coords.shape == (0, 3)
    assert cp.ds.shape == (0,) and cp.dh.shape == (0,)
    assert cp.alone_source == () and cp.alone_target == () and cp.local is None
    assert len(cp) == 0 and cp.notes() == []
    joined = cp.joined(paired_check_points(np.zeros((1, 3)), np.ones((1, 3)), ["a"], ["A"]))
    assert joined.source_names == ("a",) and joined.residuals.tolist() == [[1.0, 1.0, 1.0]]


def test_notes_name_the_check_points_and_their_rms():
    """The note counts the check points, names them by their reference names and gives
    the RMS of dS to six significant digits."""
    cp = paired_check_points(np.zeros((2, 3)), np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0]]),
                             ["a", "b"], ["A", "B"])
    assert cp.rms == pytest.approx(np.sqrt(13.0), rel=1e-15)
    assert cp.notes() == ["2 check point(s) left out of the fit (Use = N), in both tables: "
                          "A, B; RMS dS 3.60555"]


def test_paired_check_points_are_float64_whatever_the_inputs_type():
    """Integer lists and long-double arrays alike give float64 residuals and target
    coordinates (a plane model's NaN needs a float array)."""
    cp = paired_check_points([[1, 1, 1]], [[4, 5, 13]], ["m"], ["r"], dims=2)
    assert cp.residuals.dtype == np.float64 and cp.target_coords.dtype == np.float64
    assert cp.target_coords.tolist() == [[4.0, 5.0, 13.0]]
    assert cp.ds.tolist() == [5.0]
    long = np.array([[1.0, 2.0, 3.0]], dtype=np.longdouble)
    for moved, target in ((long, np.zeros((1, 3))), (np.zeros((1, 3)), long)):
        cp = paired_check_points(moved, target, ["m"], ["r"])
        assert cp.residuals.dtype == np.float64
        assert cp.target_coords.dtype == np.float64
