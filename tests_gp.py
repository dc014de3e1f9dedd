"""Tests of gp.py (issue 4; SPEC.md §7): the posterior against a naive dense GP written here
independently, noise and duplicate handling, the UCB gradient, the acquisition maximiser,
BO against random search on standard test functions, and determinism.

    python -m pytest tests_gp.py -q
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: 6× faster on a busy 2-core machine

import numpy as np
import pytest
from scipy.spatial.distance import cdist

import gp


### A naive dense GP (explicit inverse), independent of gp.py

def naive_matern52(A, B, length_scale=0.2):
    r = cdist(A, B)
    return (1 + np.sqrt(5) * r / length_scale + 5 * r ** 2 / (3 * length_scale ** 2)) \
        * np.exp(-np.sqrt(5) * r / length_scale)


def naive_posterior(X, y, noise, Xs):
    """De-standardised posterior mean and standard deviation, textbook formulas."""
    mean, std = y.mean(), y.std()
    std = std if std > 0 else 1.0
    K_inv = np.linalg.inv(naive_matern52(X, X) + np.diag(noise))
    Ks = naive_matern52(Xs, X)
    mu = Ks @ K_inv @ ((y - mean) / std)
    var = 1.0 - np.einsum("ij,jk,ik->i", Ks, K_inv, Ks)
    return mean + std * mu, std * np.sqrt(np.maximum(var, 0.0))


def naive_ucb(X, y, noise, Xs, kappa=3.0):
    """Standardised UCB (the de-standardised one is a positive affine map of it)."""
    mean, std = y.mean(), y.std()
    std = std if std > 0 else 1.0
    mu, sigma = naive_posterior(X, y, noise, Xs)
    return (mu - mean) / std + kappa * sigma / std


def told(dim, X, y, noise, seed=0):
    bo = gp.BayesianOptimizer(dim, np.random.default_rng(seed))
    for x_i, y_i, noise_i in zip(X, y, noise):
        bo.tell(x_i, y_i, noise_i)
    return bo


def random_problem(rng, dim, n):
    """Random inputs, targets with an offset and a scale, own and inherited noise mixed."""
    X = rng.random((n, dim))
    y = 5.0 + 3.0 * np.sin(3 * X).sum(1) + rng.normal(0, 0.5, n)
    noise = rng.choice([gp.OWN_NOISE, gp.INHERITED_NOISE], size=n)
    return X, y, noise


### Posterior

@pytest.mark.parametrize("dim, n", [(1, 1), (2, 8), (3, 20), (6, 30), (30, 60)])
def test_posterior_equals_naive_dense(dim, n):
    rng = np.random.default_rng(dim * 100 + n)
    X, y, noise = random_problem(rng, dim, n)
    Xs = np.concatenate([rng.random((200, dim)), X + rng.normal(0, 0.05, X.shape)])
    mu, sigma = told(dim, X, y, noise).predict(Xs)
    mu_ref, sigma_ref = naive_posterior(X, y, noise, Xs)
    np.testing.assert_allclose(mu, mu_ref, rtol=0, atol=1e-8)
    np.testing.assert_allclose(sigma, sigma_ref, rtol=0, atol=1e-8)


def test_single_point_standardisation_uses_unit_scale():
    bo = told(3, [[0.2, 0.4, 0.6]], [7.5], [gp.OWN_NOISE])
    mu, sigma = bo.predict([[0.2, 0.4, 0.6], [0.9, 0.9, 0.9]])
    assert mu[0] == pytest.approx(7.5, abs=1e-8)           # interpolated, prior mean 7.5 - 0
    assert sigma[1] == pytest.approx(np.sqrt(1 - naive_matern52([[0.2, 0.4, 0.6]], [[0.9] * 3])[0, 0] ** 2
                                             / (1 + gp.OWN_NOISE)), abs=1e-8)


def test_empty_optimizer_predicts_prior_and_asks_uniform():
    bo = gp.BayesianOptimizer(4, np.random.default_rng(3))
    mu, sigma = bo.predict(np.zeros((2, 4)))
    assert np.all(mu == 0) and np.all(sigma == 1)
    np.testing.assert_array_equal(bo.ask(), np.random.default_rng(3).random(4))


def test_noisy_points_move_the_posterior_less():
    rng = np.random.default_rng(1)
    X, y, _ = random_problem(rng, 4, 15)
    noise = np.full(15, gp.OWN_NOISE)
    x_new, y_new = rng.random(4), y.max() + 5.0
    before = told(4, X, y, noise).predict([x_new])[0][0]
    moved = {}
    for label, noise_new in (("own", gp.OWN_NOISE), ("inherited", gp.INHERITED_NOISE)):
        bo = told(4, np.vstack([X, x_new]), np.append(y, y_new), np.append(noise, noise_new))
        mu, sigma = bo.predict([x_new])
        moved[label] = (abs(mu[0] - before), sigma[0])
    assert moved["inherited"][0] < 0.8 * moved["own"][0]     # mean pulled less towards y_new
    assert moved["inherited"][1] > 10 * moved["own"][1]      # and less certain there
    assert moved["own"][0] == pytest.approx(abs(y_new - before), rel=1e-6)


def test_exact_points_are_interpolated():
    rng = np.random.default_rng(2)
    X, y, _ = random_problem(rng, 5, 25)
    mu, sigma = told(5, X, y, np.full(25, gp.OWN_NOISE)).predict(X)
    np.testing.assert_allclose(mu, y, rtol=0, atol=1e-6 * np.ptp(y))
    assert np.all(sigma < 1e-4 * np.std(y))


### Duplicates and near-duplicates (K + diag(1e-10) nearly singular)

def check_usable(bo, dim):
    x = bo.ask()
    assert x.shape == (dim,) and np.all((0 <= x) & (x <= 1))
    mu, sigma = bo.predict(np.random.default_rng(0).random((50, dim)))
    assert np.all(np.isfinite(mu)) and np.all(np.isfinite(sigma))


def test_exact_duplicates_of_own_points():
    rng = np.random.default_rng(4)
    X, y, _ = random_problem(rng, 6, 10)
    X_dup, y_dup = np.vstack([X, X[:3], X[:3]]), np.append(y, np.tile(y[:3], 2))
    bo = told(6, X_dup, y_dup, np.full(len(y_dup), gp.OWN_NOISE))
    check_usable(bo, 6)
    mu, sigma = bo.predict(X)
    np.testing.assert_allclose(mu, y, rtol=0, atol=1e-6 * np.ptp(y))
    # the same point evaluated twice with different values: the mean passes through their average
    bo = told(6, np.vstack([X, X[0]]), np.append(y, y[0] + 1.0), np.full(11, gp.OWN_NOISE))
    check_usable(bo, 6)
    assert bo.predict(X[:1])[0][0] == pytest.approx(y[0] + 0.5, abs=1e-5)


def test_near_duplicates_and_noise_zero_use_jitter():
    rng = np.random.default_rng(5)
    X, y, _ = random_problem(rng, 3, 8)
    X_near = np.vstack([X, X[0] + 1e-9, X[0] - 1e-9])
    y_near = np.append(y, [y[0], y[0]])
    bo = told(3, X_near, y_near, np.full(10, gp.OWN_NOISE))
    check_usable(bo, 3)
    assert bo.predict(X[:1])[0][0] == pytest.approx(y[0], abs=1e-5 * np.ptp(y))
    bo = told(3, np.vstack([X, X[:2]]), np.append(y, y[:2]), np.zeros(10))   # singular K
    check_usable(bo, 3)
    assert bo.posterior().jitter > 0
    np.testing.assert_allclose(bo.predict(X)[0], y, rtol=0, atol=1e-4 * np.ptp(y))


def test_own_point_coinciding_with_an_inherited_one():
    rng = np.random.default_rng(6)
    X, y, _ = random_problem(rng, 9, 30)
    inherited_noise = np.full(30, gp.INHERITED_NOISE)
    y_own = y[:5] + rng.normal(0, 2.0, 5)                     # the offspring re-evaluated 5 of them
    X_all, y_all = np.vstack([X, X[:5]]), np.append(y, y_own)
    bo = told(9, X_all, y_all, np.append(inherited_noise, np.full(5, gp.OWN_NOISE)))
    check_usable(bo, 9)
    np.testing.assert_allclose(bo.predict(X[:5])[0], y_own, rtol=0, atol=1e-6 * np.ptp(y_all))


### Acquisition

def test_ucb_gradient_matches_finite_differences():
    rng = np.random.default_rng(7)
    for dim, n in ((1, 3), (4, 12), (30, 60)):
        X, y, noise = random_problem(rng, dim, n)
        post = told(dim, X, y, noise).posterior()
        Xs = np.clip(X[:4] + rng.normal(0, 0.1, (min(4, n), dim)), 0, 1)
        _, gradient = gp.ucb_with_gradient(post, Xs)
        h = 1e-6
        for j in range(dim):
            step = np.zeros(dim)
            step[j] = h
            numeric = (gp.ucb_with_gradient(post, Xs + step)[0]
                       - gp.ucb_with_gradient(post, Xs - step)[0]) / (2 * h)
            np.testing.assert_allclose(gradient[:, j], numeric, rtol=1e-5, atol=1e-6)


@pytest.mark.slow
def test_maximiser_beats_best_of_10000_random_points():
    # The posterior is checked against the naive GP above; here the maximiser is checked on the
    # UCB it maximises (the naive explicit inverse loses ~1e-6 on ill-conditioned draws).
    rng = np.random.default_rng(8)
    for trial in range(50):
        dim = int(rng.choice([1, 2, 3, 6, 12, 30]))
        X, y, noise = random_problem(rng, dim, int(rng.integers(1, 61)))
        bo = told(dim, X, y, noise, seed=trial)
        x = bo.ask()
        best_random = gp.ucb(bo.posterior(), rng.random((10_000, dim))).max()
        assert gp.ucb(bo.posterior(), x[None, :])[0] >= best_random - 1e-9, (trial, dim, len(y))


### Optimisation on standard test functions rescaled to [0, 1]^D

def branin(u):
    """Negated Branin on [0, 1]² rescaled from [−5, 10] × [0, 15] (maximum −0.397887)."""
    x1, x2 = 15 * u[0] - 5, 15 * u[1]
    b, c, t = 5.1 / (4 * np.pi ** 2), 5 / np.pi, 1 / (8 * np.pi)
    return -((x2 - b * x1 ** 2 + c * x1 - 6) ** 2 + 10 * (1 - t) * np.cos(x1) + 10)


HARTMANN6_A = np.array([[10, 3, 17, 3.5, 1.7, 8], [0.05, 10, 17, 0.1, 8, 14],
                        [3, 3.5, 1.7, 10, 17, 8], [17, 8, 0.05, 10, 0.1, 14]])
HARTMANN6_P = 1e-4 * np.array([[1312, 1696, 5569, 124, 8283, 5886], [2329, 4135, 8307, 3736, 1004, 9991],
                               [2348, 1451, 3522, 2883, 3047, 6650], [4047, 8828, 8732, 5743, 1091, 381]])


def hartmann6(u):
    """Negated Hartmann-6 on [0, 1]^6 (maximum 3.32237)."""
    alpha = np.array([1.0, 1.2, 3.0, 3.2])
    return float(alpha @ np.exp(-(HARTMANN6_A * (u - HARTMANN6_P) ** 2).sum(1)))


def bo_best(objective, dim, seed, budget=30):
    bo = gp.BayesianOptimizer(dim, np.random.default_rng(seed))
    best = -np.inf
    for _ in range(budget):
        x = bo.ask()
        y = objective(x)
        bo.tell(x, y)
        best = max(best, y)
    return best


@pytest.mark.slow
@pytest.mark.parametrize("objective, dim", [(branin, 2), (hartmann6, 6)])
def test_bo_beats_random_search(objective, dim):
    seeds = range(20)
    bo = [bo_best(objective, dim, seed) for seed in seeds]
    random = [max(objective(x) for x in np.random.default_rng(1000 + seed).random((30, dim)))
              for seed in seeds]
    assert np.median(bo) > np.median(random)


def test_same_seed_same_asks():
    def asks(seed):
        rng = np.random.default_rng(99)
        bo = gp.BayesianOptimizer(6, np.random.default_rng(seed))
        for _ in range(10):
            x = rng.random(6)
            bo.tell(x, hartmann6(x), gp.INHERITED_NOISE)
        xs = []
        for _ in range(8):
            xs.append(bo.ask())
            bo.tell(xs[-1], hartmann6(xs[-1]))
        return np.array(xs)
    np.testing.assert_array_equal(asks(1), asks(1))
    assert not np.array_equal(asks(1), asks(2))
