"""Free matching's choice among its hypotheses (coordfit.engine.matching.free
_distinct_solutions): which hypotheses count, that a repeated or a converging one hides
no later solution, and that a consensus of four pairs is refitted (against a
least-squares fit of the test's own)."""
import numpy as np
from test_mutants_matching_free_parts import _rotation, _symmetric, _umeyama

from coordfit.engine.matching.free import _distinct_solutions
from coordfit.engine.models import ModelSpec
from coordfit.engine.transform import SimilarityTransform

RIGID = ModelSpec.build("rigid")
IDENTITY = SimilarityTransform(1.0, np.eye(3), np.zeros(3))
TURN = SimilarityTransform(1.0, np.diag([-1.0, -1.0, 1.0]), np.zeros(3))


def counts(solutions):
    return [count for count, _ in solutions]


def test_a_hypothesis_at_seven_tenths_of_the_best_is_considered():
    """0.7 x 20 = 14 (exactly, in floating point): the half turn, explaining 14 in its
    sample, is refitted and found to explain 18 of the 19 points."""
    assert 0.7 * 20 == 14.0
    T = _symmetric(extra=True)
    solutions = _distinct_solutions([(14, TURN), (20, IDENTITY)], T, T, 0.05, RIGID, 20)
    assert counts(solutions) == [19, 18]
    solutions = _distinct_solutions([(13, TURN), (20, IDENTITY)], T, T, 0.05, RIGID, 20)
    assert counts(solutions) == [19]


def test_a_repeated_hypothesis_hides_no_later_solution():
    T = _symmetric()
    solutions = _distinct_solutions([(18, IDENTITY), (18, IDENTITY), (18, TURN)], T, T, 0.05,
                                    RIGID, 18)
    assert counts(solutions) == [18, 18]


def test_a_hypothesis_refined_into_a_known_solution_hides_no_later_one():
    """A turn of 1.8 degrees about z: the extreme points move 0.6 or more (beyond the
    tolerance 0.5), so it is a new hypothesis, but the points near the axis pair, and
    its refit is the identity found before; the half turn after it still counts."""
    T = _symmetric()
    tilted = SimilarityTransform(1.0, _rotation([0, 0, 1], 1.8), np.zeros(3))
    moved = np.linalg.norm(tilted(T) - T, axis=1)
    assert moved.max() > 0.6 and (moved <= 0.5).sum() >= 4
    solutions = _distinct_solutions([(18, IDENTITY), (18, tilted), (18, TURN)], T, T, 0.5,
                                    RIGID, 18)
    assert counts(solutions) == [18, 18]
    assert sorted(round(float(t.rotation[0, 0]), 6) for _, t in solutions) == [-1.0, 1.0]


def test_a_consensus_of_four_pairs_is_refitted():
    """Four common points (1 mm of noise) and a hypothesis 0.01 degrees off: the solution
    is the least-squares fit of the four pairs, not the hypothesis."""
    rng = np.random.default_rng(4)
    S = np.array([[0.0, 0.0, 0.0], [30.0, 0.0, 0.0], [0.0, 25.0, 0.0], [5.0, 5.0, 20.0]])
    R = _rotation([1, 2, 3], 30)
    T = S @ R.T + [100.0, 50.0, 10.0] + rng.normal(0.0, 0.001, (4, 3))
    rough = SimilarityTransform(1.0, R @ _rotation([0, 0, 1], 0.01), [100.0, 50.0, 10.0])
    assert np.linalg.norm(rough(S) - T, axis=1).max() < 0.05
    (count, fitted), = _distinct_solutions([(4, rough)], S, T, 0.05, RIGID, 4)
    _, R_ls, t_ls = _umeyama(S, T)
    assert count == 4
    np.testing.assert_allclose(fitted.rotation, R_ls, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fitted.translation, t_ls, rtol=0, atol=1e-7)


def test_a_hypothesis_without_a_consensus_hides_no_later_solution():
    """A hypothesis 900 units off pairs no point; the half turn after it still counts."""
    T = _symmetric()
    far = SimilarityTransform(1.0, np.eye(3), [900.0, 0.0, 0.0])
    solutions = _distinct_solutions([(18, IDENTITY), (18, far), (18, TURN)], T, T, 0.05,
                                    RIGID, 18)
    assert counts(solutions) == [18, 18]
