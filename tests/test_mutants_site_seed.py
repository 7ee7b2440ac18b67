"""The seed of a site calibration's free matching reaches the RANSAC search: the number of
samples it draws (its note) depends on it when only half the points are common."""
import numpy as np
from test_mutants_site import lat_lon_h, tables

from coordfit.engine.points import PointSet
from coordfit.engine.site import fit_site
from coordfit.engine.site.fit import site_pairs


def half_common():
    """30 GNSS points; the grid holds 15 of them under other names and 15 points moved
    by up to 900 m."""
    lat, lon, h = lat_lon_h(n=30)
    gnss, grid = tables(lat, lon, h)
    extra = grid.coords[:15].copy()
    extra[:, :2] += np.random.default_rng(9).uniform(-900.0, 900.0, (15, 2))
    other = PointSet.from_array(np.vstack([grid.coords[15:], extra]),
                                names=[f"A{k}" for k in range(30)])
    return gnss, other


def free_note(notes):
    (note,) = [n for n in notes if n.startswith("free matching: tolerance")]
    return note


def test_the_seed_given_is_the_one_free_matching_draws_with():
    gnss, other = half_common()
    site = dict(crs="EPSG:4937", projection="EPSG:25832", match="free")
    by_seed = {s: free_note(site_pairs(gnss, other, seed=s, **site).notes) for s in range(4)}
    assert len(set(by_seed.values())) > 1, "the job must tell the seeds apart"
    for s in (1, 3):
        assert free_note(fit_site(gnss, other, seed=s, **site).notes) == by_seed[s]
    assert free_note(fit_site(gnss, other, **site).notes) == by_seed[0]
    assert free_note(site_pairs(gnss, other, **site).notes) == by_seed[0]
    # every seed finds the same 15 common points
    pairs = {tuple(site_pairs(gnss, other, seed=s, **site).source_index) for s in range(4)}
    assert pairs == {tuple(range(15, 30))}
