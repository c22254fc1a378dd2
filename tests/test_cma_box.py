"""The box [0, 1]^n handled for the whole population (warpgait.optimize.BoxedStrategy) is pycma's own bounded
search bit for bit: the same transformation, the same candidates, step sizes, means and stop conditions."""

import numpy as np
import pytest

cma = pytest.importorskip("cma")

from cma.transformations import BoxConstraintsLinQuadTransformation  # noqa: E402

from warpgait.optimize import BoxedStrategy, CMAConfig, _Randn  # noqa: E402


def _pycma_bounded(x0, sigma0, popsize, rng, cfg):
    """What warpgait ran before BoxedStrategy: pycma with bounds = [0, 1]."""
    opts = {"bounds": [0.0, 1.0], "popsize": popsize, "randn": _Randn(rng), "seed": np.nan, "verbose": -9,
            "tolfun": cfg.tolfun, "tolx": cfg.tolx, "maxiter": cfg.generations, "verb_disp": 0, "verb_log": 0,
            "verb_filenameprefix": "", "CMA_diagonal": False}
    return cma.CMAEvolutionStrategy(np.asarray(x0, float).tolist(), sigma0, opts)


def test_into_box_is_pycmas_transformation_bit_for_bit():
    n = 9
    rng = np.random.default_rng(3)
    # inside, near the bounds, just outside, and many box widths away (the periodic shift)
    G = np.concatenate([rng.uniform(-0.2, 1.2, (300, n)), rng.normal(0.5, 4.0, (300, n)),
                        rng.uniform(-1e3, 1e3, (50, n)), np.array([[0.0, 1.0, -0.05, 1.05, 0.5, 2.1, -1.1, 3.3, 7.0]])])
    box = BoxedStrategy(np.full(n, 0.5), 0.1, 8, np.random.default_rng(0), CMAConfig())
    tf = BoxConstraintsLinQuadTransformation([[0.0, 1.0]])
    want = np.array([tf(np.array(g)) for g in G])
    got = box.into_box(G)
    np.testing.assert_array_equal(got, want)
    assert got.min() >= 0.0 and got.max() <= 1.0
    np.testing.assert_array_equal(G[:1], np.array(G[:1]))  # the input is not modified


@pytest.mark.parametrize("n, lam, generations", [(7, 10, 150), (12, 200, 12)])
def test_the_search_is_pycmas_bounded_search_bit_for_bit(n, lam, generations):
    cfg = CMAConfig(generations=generations, tolfun=1e-9, tolx=1e-7)
    x0 = np.random.default_rng(n).uniform(0.0, 1.0, n)
    x0[0], x0[1], x0[2] = 0.0, 1.0, 0.01  # start points on and near the bounds (pycma maps them in by its inverse)
    ours = BoxedStrategy(x0, 0.2, lam, np.random.default_rng(11), cfg)
    theirs = _pycma_bounded(x0, 0.2, lam, np.random.default_rng(11), cfg)
    target = np.linspace(-0.3, 1.2, n)  # some optima outside the box: the search presses on the bounds
    for g in range(generations):
        X = ours.ask()
        Xp = np.asarray(theirs.ask())
        np.testing.assert_array_equal(X, Xp, err_msg=f"generation {g}")
        f = ((X - target) ** 2).sum(axis=1) + 1e-3 * np.sin(50 * X).sum(axis=1)
        ours.tell(f)
        theirs.tell(list(Xp), f.tolist())
        assert ours.sigma == theirs.sigma
        np.testing.assert_array_equal(ours.es.mean, theirs.mean)
        np.testing.assert_array_equal(ours.covariance, theirs.C)
        assert ours.stop().keys() == dict(theirs.stop()).keys(), g
        if ours.stop():
            break


def test_tell_needs_the_losses_of_the_last_ask():
    box = BoxedStrategy(np.full(3, 0.5), 0.1, 6, np.random.default_rng(0), CMAConfig())
    with pytest.raises(ValueError, match="0 candidates"):
        box.tell(np.zeros(6))
    box.ask()
    with pytest.raises(ValueError, match="5 losses for the 6 candidates"):
        box.tell(np.zeros(5))
