"""Gaussian-process surrogate and UCB acquisition for controller learning (SPEC.md §7; paper:
Controller optimization).

A robot learns its controller parameters x ∈ [0, 1]^D with an ask/tell loop:

    bo = BayesianOptimizer(dim=D, rng=rng, acquisition="authors")     # the paper's; or "exact"
    for x, y in parent_samples: bo.tell(x, y, noise=INHERITED_NOISE)   # inherit samples only
    for _ in range(30): x = bo.ask(); bo.tell(x, evaluate(x))

The GP has a Matérn 5/2 kernel (fixed length scale, unit signal variance), a zero prior mean on
standardised targets and per-point noise on the kernel diagonal. Its posterior follows Rasmussen &
Williams, *Gaussian Processes for Machine Learning* (2006), Algorithm 2.1, cited as "R&W 2.1" at
the lines that implement it. ask() maximises UCB in one of two ways (ACQUISITIONS): "exact", our
maximiser, or "authors", bayes_opt 2.0.3's procedure as the paper's runs used it (with its
keep-the-worst-local-optimum slip; bayes_opt_204_maximise_ucb is the corrected 2.0.4 procedure).
Start reading at BayesianOptimizer.ask, then authors_maximise_ucb (the paper's runs) and
exact_maximise_ucb, then fit_posterior.
"""

import numeric_platform  # noqa: F401  before numpy: pins the numeric platform (a no-op once numpy is loaded)

from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError, cholesky, solve_triangular
from scipy.optimize import Bounds, minimize

OWN_NOISE = 1e-10       # kernel-diagonal noise of a robot's own evaluations, standardised units
INHERITED_NOISE = 2.0   # kernel-diagonal noise of samples inherited from the parent, standardised units
KAPPA = 3.0             # UCB exploration weight κ, constant
LENGTH_SCALE = 0.2      # Matérn length scale ℓ, fixed, in units of the [0, 1] parameter range
VARIANCE_FLOOR = 1e-24  # the climb's σ² floor (σ ≥ 1e-12) at an exact point, where σ's gradient is undefined

N_RANDOM_CANDIDATES = 10_000  # uniform random candidates per ask (as the authors' warm-up)
N_LOCAL_CANDIDATES = 1_000    # candidates scattered around the registered points of highest mean
N_CENTRES = 5                 # registered points of highest mean that the local candidates surround
N_STARTS = 20                 # diverse screened candidates climbed ...
START_SEPARATION = 0.2        # ... at least this far apart (= ℓ), parameter units, ...
START_POOL = 1_000            # ... chosen from this many best screened candidates, ...
N_RANDOM_STARTS = 10          # ... together with this many uniform random starts (bayes_opt's 10)
LBFGSB_ITER_JOINT = 30        # iterations of the joint climb of all starts (to find the basins)
N_POLISHED = 2                # best distinct points then climbed each in its own run ...
POLISH_SEPARATION = 0.05      # ... at least this far apart, parameter units ...
LBFGSB_ITER_POLISH = 200      # ... for up to this many iterations
LBFGSB_FTOL = 1e-12           # a run stops when an iteration gains less than this fraction of UCB ...
LBFGSB_GTOL = 1e-9            # ... or the projected gradient is below this, standardised UCB per unit
SCREEN_DTYPE = np.float32     # precision of the candidate screening (refinement is in float64)
PREDICT_BLOCK = 1024          # rows per block when predicting many points (keeps work in cache)
JITTER_START = 1e-10          # first jitter added to the kernel diagonal if Cholesky fails ...
JITTER_GROWTH = 10.0          # ... multiplied by this on each further failure ...
JITTER_MAX = 1e-2             # ... up to this; beyond it the kernel matrix is declared broken
SQRT5 = np.sqrt(5.0)
ACQUISITIONS = ("authors", "exact")  # acquisition maximisers (SPEC §7 --acquisition), see ask()


### Kernel: Matérn ν = 5/2, unit signal variance

def lifted(X, length_scale=LENGTH_SCALE):
    """[z, |z|², 1] (m, D+2) with z = (X − ½)·√5/ℓ, in X's precision. The distance s = √5 r/ℓ
    between two points is then s² = lifted(a)·partner(b): all squared distances of a block in one
    matrix product. (Centring on ½ halves |z| and so the rounding of |a|² + |b|² − 2a·b.)"""
    m, dim = X.shape
    A = np.empty((m, dim + 2), dtype=X.dtype)
    Z = np.subtract(X, 0.5, out=A[:, :dim])
    Z *= SQRT5 / length_scale
    np.einsum("ij,ij->i", Z, Z, out=A[:, dim])
    A[:, dim + 1] = 1.0
    return A


def partner(X, length_scale=LENGTH_SCALE):
    """[−2z, 1, |z|²] (n, D+2), the other half of lifted()."""
    A = lifted(X, length_scale)
    return np.concatenate([-2.0 * A[:, :-2], A[:, -1:], A[:, -2:-1]], axis=1)


def cross_kernel(A, P):
    """Matérn 5/2 k = (1 + s + s²/3)·exp(−s), s = √5 r/ℓ, between lifted points A (m, D+2) and
    partner points P (n, D+2); returns k (m, n) and s (m, n). In place: the hot loop of ask()."""
    s2 = A @ P.T                                                     # (m, n) s²
    np.maximum(s2, 0.0, out=s2)                                      # rounding can make s² < 0
    s = np.sqrt(s2)
    k = s2
    k *= 1.0 / 3.0
    k += s
    k += 1.0                                                         # 1 + s + s²/3
    k /= np.exp(s)                                                   # exp(s) = inf only where k = 0
    return k, s


def kernel_matrix(X, length_scale=LENGTH_SCALE):
    """K = k(X, X), (n, n), unit signal variance."""
    return cross_kernel(lifted(X, length_scale), partner(X, length_scale))[0]


### Posterior (R&W Alg. 2.1) on standardised targets

@dataclass(frozen=True)
class Posterior:
    """The GP conditioned on the registered points; everything ask() and predict() need."""
    X: np.ndarray        # (n, D) registered inputs
    P: np.ndarray        # (n, D+2) partner(X), for cross_kernel
    L_inv: np.ndarray    # (n, n) L⁻¹, L the lower Cholesky factor of K + diag(noise) (+ jitter·I)
    alpha: np.ndarray    # (n,) α = (K + diag(noise))⁻¹ y, y standardised
    y_mean: float        # standardisation: y = (target − y_mean) / y_scale
    y_scale: float
    jitter: float        # extra diagonal that made the Cholesky succeed (0 in the usual case)
    length_scale: float


def robust_cholesky(A):
    """Lower Cholesky factor of the symmetric matrix A, and the jitter it needed.

    With the own-sample noise 1e-10, K + diag(noise) is nearly singular when points coincide (an
    own sample evaluated twice, an inherited sample re-evaluated): the noise itself then acts as
    a jitter of 1e-10, which suffices in double precision. Should the factorisation still fail
    (e.g. duplicates told with noise 0), retry with JITTER_START·I added, growing ×JITTER_GROWTH
    up to JITTER_MAX.
    """
    jitter = 0.0
    while True:
        try:
            return cholesky(A + jitter * np.eye(len(A)), lower=True, check_finite=False), jitter
        except LinAlgError:
            jitter = JITTER_START if jitter == 0.0 else jitter * JITTER_GROWTH
            if jitter > JITTER_MAX:
                raise


def standardise(y):
    """Mean and scale of the targets (std 0, e.g. a single point, → scale 1)."""
    y_mean, y_scale = float(np.mean(y)), float(np.std(y))
    return y_mean, (y_scale if y_scale > 0.0 else 1.0)


def fit_posterior(X, y, noise, length_scale=LENGTH_SCALE):
    """Condition the zero-mean GP on inputs X (n, D), targets y (n,), per-point noise (n,)."""
    y_mean, y_scale = standardise(y)
    y = (y - y_mean) / y_scale                                       # (n,) standardised
    K = kernel_matrix(X, length_scale)                               # (n, n)
    K[np.diag_indices_from(K)] += noise
    L, jitter = robust_cholesky(K)  # R&W 2.1 line 2: L = chol(K + diag(noise)), R&W's σₙ²I per point
    alpha = solve_triangular(L.T, solve_triangular(L, y, lower=True, check_finite=False),
                             lower=False, check_finite=False)       # R&W 2.1 line 3: α = Lᵀ\(L\y)
    L_inv = solve_triangular(L, np.eye(len(L)), lower=True, check_finite=False)  # for line 5
    return Posterior(X=X, P=partner(X, length_scale), L_inv=L_inv, alpha=alpha, y_mean=y_mean,
                     y_scale=y_scale, jitter=jitter, length_scale=length_scale)


def standardised_predict(post, Xs):
    """Posterior mean and standard deviation at Xs (m, D), in standardised units and in Xs's
    precision. Rows go in blocks of PREDICT_BLOCK, which keeps the (block, n) arrays in cache."""
    P, L_inv, alpha = (a.astype(Xs.dtype, copy=False) for a in (post.P, post.L_inv, post.alpha))
    mu, sigma = np.empty(len(Xs), Xs.dtype), np.empty(len(Xs), Xs.dtype)
    for i in range(0, len(Xs), PREDICT_BLOCK):
        block = slice(i, i + PREDICT_BLOCK)
        Ks, _ = cross_kernel(lifted(Xs[block], post.length_scale), P)  # (b, n) k(x*, X)
        mu[block] = Ks @ alpha                                       # R&W 2.1 line 4: f̄* = k*ᵀα
        V = Ks @ L_inv.T                                             # R&W 2.1 line 5: v = L\k*
        V *= V
        var = 1.0 - V.sum(1)                                         # R&W 2.1 line 6: k(x*,x*) − vᵀv
        sigma[block] = np.sqrt(np.maximum(var, 0.0))
    return mu, sigma


### Acquisition: UCB(x) = μ(x) + κ σ(x), maximised over [0, 1]^D

def ucb(post, Xs, kappa=KAPPA):
    """UCB at Xs (m, D) in standardised units (a positive affine map of the de-standardised UCB,
    so both have the same maximiser)."""
    mu, sigma = standardised_predict(post, Xs)
    return mu + kappa * sigma


def ucb_with_gradient(post, Xs, kappa=KAPPA):
    """UCB at a few points Xs (m, D) and its gradient with respect to each point (m, D).

    With k = k(x, X), v = L\\k, w = Lᵀ\\v = (K + diag(noise))⁻¹k and, for the Matérn 5/2 kernel,
    ∂k_i/∂x = −(5/(3ℓ²))·(1 + s_i)·exp(−s_i)·(x − x_i):
    ∂μ/∂x = Σ_i α_i ∂k_i/∂x and ∂σ/∂x = −Σ_i w_i ∂k_i/∂x / σ.
    σ² is floored at VARIANCE_FLOOR where it vanishes (at an exact point).
    """
    k, s = cross_kernel(lifted(Xs, post.length_scale), post.P)       # (m, n) each
    V = k @ post.L_inv.T                                             # (m, n) v
    W = V @ post.L_inv                                               # (m, n) w
    sigma = np.sqrt(np.maximum(1.0 - (V * V).sum(1), VARIANCE_FLOOR))  # (m,)
    value = k @ post.alpha + kappa * sigma                           # (m,)
    dUCB_dk = post.alpha[None, :] - kappa * W / sigma[:, None]       # (m, n)
    C = dUCB_dk * (-5.0 / (3.0 * post.length_scale ** 2)) * (1.0 + s) * np.exp(-s)
    gradient = Xs * C.sum(1)[:, None] - C @ post.X                   # (m, D) Σ_i C_i·(x − x_i)
    return value, gradient


### Maximiser "authors": bayes_opt 2.0.3's UpperConfidenceBound.suggest, on our GP
#
# bayes_opt/acquisition.py of bayesian-optimization 2.0.3 (identical in 2.0.0-2.0.2; 2.0.4 changes
# line 303 only). suggest (line 85) fits the GP and minimises acq = -UCB (_get_acq, lines 171-178:
# sklearn's predict(return_std=True) with normalize_y=True, i.e. in fitness units; base_acq line 373:
# mean + kappa*std) by _acq_min (lines 182-225): _random_sample_minimize (lines 227-259: the best
# of n_random uniform points) and _l_bfgs_b_minimize (lines 261-313: n_l_bfgs_b fresh uniform
# starts, drawn after the random points, line 289; scipy.optimize.minimize(acq, x_try,
# bounds=bounds, method="L-BFGS-B") with scipy's defaults, line 296; unsuccessful runs skipped,
# lines 299-300; `if min_acq is None or np.squeeze(res.fun) >= min_acq: x_min = res.x`, lines
# 303-305, so the LARGEST -UCB, the worst local optimum, is kept; none successful -> x_min = NaN,
# min_acq = inf, lines 307-309; x_min clipped to the bounds, line 313). _acq_min returns the
# random point if min_acq_r < min_acq_l (line 223), else the L-BFGS-B point.

BAYES_OPT_N_RANDOM = 10_000   # suggest(n_random=10_000): uniform random points (the authors' call)
BAYES_OPT_N_L_BFGS_B = 10     # suggest(n_l_bfgs_b=10): L-BFGS-B runs from uniform random starts
SCIPY_FD_STEP = 1e-8          # L-BFGS-B's default eps: absolute forward-difference step, parameter units
SCIPY_MAXFUN = 15_000         # L-BFGS-B's default maxfun, counting the finite-difference evaluations


def negative_ucb_fitness_units(post, Xs, kappa=KAPPA):
    """bayes_opt's acq(x) = -(mean + κ·std) at Xs (m, D), with mean = y_scale·μ + y_mean and
    std = √(max(σ², 0)·y_scale²) = y_scale·σ, as sklearn's predict(return_std=True) de-standardises
    (sklearn/gaussian_process/_gpr.py, the operations in its order).

    Each row is computed on its own (einsum, no BLAS blocking across rows), so a point's value
    does not depend on the other rows of Xs: the vectorised finite differences of
    forward_difference_objective then equal scipy's one-point-at-a-time ones bit for bit.
    """
    A = lifted(Xs, post.length_scale)                                # (m, D+2)
    s2 = np.maximum(np.einsum("ij,kj->ik", A, post.P), 0.0)          # (m, n) s²
    s = np.sqrt(s2)
    k = (1.0 + s + s2 / 3.0) * np.exp(-s)                            # (m, n) k(x*, X)
    mu = np.einsum("ij,j->i", k, post.alpha)                         # R&W 2.1 line 4
    V = np.einsum("ij,kj->ik", k, post.L_inv)                        # R&W 2.1 line 5: v = L\k*
    var = np.maximum(1.0 - np.einsum("ij,ij->i", V, V), 0.0)         # R&W 2.1 line 6
    mean, std = post.y_scale * mu + post.y_mean, np.sqrt(var * post.y_scale ** 2)
    return -(mean + kappa * std)


def forward_difference_objective(post, kappa=KAPPA):
    """x (D,) -> (acq(x), gradient (D,)) with the gradient scipy's L-BFGS-B estimates when given no
    jac (scipy 1.17 _numdiff.approx_derivative, method "2-point", abs_step = eps = SCIPY_FD_STEP):
    x + h·e_i with h = +eps, or -eps where x_i + eps > 1 (_adjust_scheme_to_bounds, "1-sided":
    the step is flipped where it leaves the bounds; |eps| always fits in [0, 1]), df/dx_i =
    (f(x + h·e_i) - f(x)) / ((x_i + h) - x_i). All D + 1 points in one prediction."""
    def objective(x):
        dim = len(x)
        h = np.where(x + SCIPY_FD_STEP > 1.0, -SCIPY_FD_STEP, SCIPY_FD_STEP)  # (D,)
        X = np.tile(x, (dim + 1, 1))                                 # (D+1, D): x, then x + h·e_i
        X[np.arange(1, dim + 1), np.arange(dim)] = x + h
        f = negative_ucb_fitness_units(post, X, kappa)               # (D+1,)
        return f[0], (f[1:] - f[0]) / ((x + h) - x)
    return objective


def bayes_opt_local_search(post, starts, keep, kappa=KAPPA):
    """bayes_opt's _l_bfgs_b_minimize from the given starts (k, D): one L-BFGS-B run per start
    (scipy defaults; the gradient of forward_difference_objective, with maxfun scaled so that
    runs stop where scipy's own finite differences, D + 1 evaluations per point, would), the
    unsuccessful ones skipped; of the successful ones keep="worst" keeps the largest -UCB (2.0.3,
    `>=`), keep="best" the smallest (2.0.4, `<=`); later runs win ties. Returns (x clipped to
    [0, 1]^D, its -UCB), or (NaN·D, inf) when no run succeeded."""
    dim = starts.shape[1]
    bounds = np.tile([0.0, 1.0], (dim, 1))                           # (D, 2), as target_space.bounds
    objective = forward_difference_objective(post, kappa)
    x_min, min_acq = np.full(dim, np.nan), None
    for x_try in starts:
        res = minimize(objective, x_try, jac=True, method="L-BFGS-B", bounds=bounds,
                       options={"maxfun": SCIPY_MAXFUN // (dim + 1)})
        if not res.success:
            continue
        if min_acq is None or (res.fun >= min_acq if keep == "worst" else res.fun <= min_acq):
            x_min, min_acq = res.x, float(res.fun)
    return np.clip(x_min, 0.0, 1.0), (np.inf if min_acq is None else min_acq)


def bayes_opt_maximise_ucb(post, rng, keep, n_random=BAYES_OPT_N_RANDOM,
                           n_l_bfgs_b=BAYES_OPT_N_L_BFGS_B, kappa=KAPPA):
    """bayes_opt's _acq_min with rng for its RandomState: the best of n_random uniform points,
    then bayes_opt_local_search from n_l_bfgs_b uniform starts; the random point if its -UCB is
    lower, else the L-BFGS-B point. The random points are screened by the fast blocked ucb()
    (standardised UCB: the same argmin of -UCB); the best one's -UCB is then computed as the
    L-BFGS-B values are."""
    dim = post.X.shape[1]
    x_tries = rng.random((n_random, dim))                            # (n_random, D)
    x_min_r = x_tries[np.argmax(ucb(post, x_tries, kappa))]
    min_acq_r = negative_ucb_fitness_units(post, x_min_r[None, :], kappa)[0]
    x_min_l, min_acq_l = bayes_opt_local_search(post, rng.random((n_l_bfgs_b, dim)), keep, kappa)
    return x_min_r if min_acq_r < min_acq_l else x_min_l


def authors_maximise_ucb(post, rng):
    """The paper's acquisition (SPEC §7 `authors`): bayes_opt 2.0.3, keeping the worst local optimum."""
    return bayes_opt_maximise_ucb(post, rng, keep="worst")


def bayes_opt_204_maximise_ucb(post, rng):
    """bayes_opt 2.0.4's procedure on our GP, keeping the best local optimum: the reference the
    `exact` maximiser must match or beat."""
    return bayes_opt_maximise_ucb(post, rng, keep="best")


### Maximiser "exact": screening, diverse and random starts, a joint climb, separate polishes

def local_candidates(post, rng, n):
    """n points scattered around the N_CENTRES registered points of highest posterior mean, at
    distances 0.1ℓ…2ℓ (where UCB rises above its far-field value κ), clipped to [0, 1]^D."""
    best = np.argsort(standardised_predict(post, post.X)[0])[::-1][:N_CENTRES]
    centres = post.X[rng.choice(best, size=n)]                       # (n, D)
    radius = post.length_scale * rng.uniform(0.1, 2.0, size=(n, 1))
    direction = rng.standard_normal(centres.shape)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return np.clip(centres + radius * direction, 0.0, 1.0)


def diverse_best(points, values, k, separation, pool_size=START_POOL):
    """Up to k of the pool_size best points (m, D), best value first, each at least `separation`
    from the ones chosen before it (greedy): one per promising region instead of k from the slope
    of the same peak. Returns (≤ k, D) in double precision."""
    rest = max(len(values) - pool_size, 0)
    best = np.argpartition(values, rest)[rest:]                      # the pool, unordered
    pool = points[best[np.argsort(values[best])[::-1]]].astype(float)  # (pool_size, D) best first
    free = np.ones(len(pool), dtype=bool)
    chosen = []
    while len(chosen) < k and free.any():
        i = int(np.argmax(free))                                     # best point still free
        chosen.append(i)
        free &= ((pool - pool[i]) ** 2).sum(1) >= separation ** 2
    return pool[chosen]


def climb(post, starts, kappa, max_iter):
    """L-BFGS-B on the sum of UCB over starts (k, D), analytic gradient, bounds [0, 1]: k
    independent climbs in one run (its optimum is each start's optimum; the optimiser's overhead
    is paid once per iteration, as in BoTorch's gen_candidates_scipy, but the step length and the
    stopping test are shared, so k = 1 for precision). Stops after max_iter iterations, or when an
    iteration gains less than LBFGSB_FTOL (relative), or the projected gradient is below
    LBFGSB_GTOL. Returns the end points (k, D), clipped to [0, 1]^D."""
    def negative_ucb_sum(flat):
        value, gradient = ucb_with_gradient(post, flat.reshape(starts.shape), kappa)
        return -value.sum(), -gradient.ravel()

    result = minimize(negative_ucb_sum, starts.ravel(), jac=True, method="L-BFGS-B", bounds=Bounds(0.0, 1.0),
                      options={"maxiter": max_iter, "ftol": LBFGSB_FTOL, "gtol": LBFGSB_GTOL})
    return np.clip(result.x.reshape(starts.shape), 0.0, 1.0)


def exact_maximise_ucb(post, rng, kappa=KAPPA):
    """argmax of UCB over [0, 1]^D (SPEC §7 `exact`), deterministic given rng.

    1. Screen N_RANDOM_CANDIDATES uniform random points (as many as bayes_opt's) and
       N_LOCAL_CANDIDATES points near the registered points of highest mean (in D = 30 uniform
       points all lie ≫ ℓ from the data, where UCB ≈ κ is flat), vectorised, in single precision.
    2. Starts: the N_STARTS best screened points START_SEPARATION apart (diverse_best), and
       N_RANDOM_STARTS uniform points (a narrow peak can hide between the screened ones; bayes_opt
       finds such peaks from its random starts). Climb all of them together for
       LBFGSB_ITER_JOINT iterations: enough to tell which basin each start is in.
    3. Polish the N_POLISHED best distinct points so far (POLISH_SEPARATION apart), each in its
       own L-BFGS-B run to a gain per iteration below LBFGSB_FTOL, and return the best point,
       compared in double precision.
    """
    dim = post.X.shape[1]
    candidates = np.concatenate([rng.random((N_RANDOM_CANDIDATES, dim), dtype=SCREEN_DTYPE),
                                 local_candidates(post, rng, N_LOCAL_CANDIDATES).astype(SCREEN_DTYPE)])
    screened = ucb(post, candidates, kappa)                          # (m,) single precision
    starts = np.concatenate([diverse_best(candidates, screened, N_STARTS, START_SEPARATION),
                             rng.random((N_RANDOM_STARTS, dim))])    # (k, D)
    points = np.concatenate([starts, climb(post, starts, kappa, LBFGSB_ITER_JOINT)])  # (2k, D)
    best = diverse_best(points, ucb(post, points, kappa), N_POLISHED, POLISH_SEPARATION)
    points = np.concatenate([points] + [climb(post, x[None, :], kappa, LBFGSB_ITER_POLISH) for x in best])
    return points[np.argmax(ucb(post, points, kappa))]


### Ask/tell optimiser

class BayesianOptimizer:
    """UCB Bayesian optimisation over [0, 1]^dim with per-point noise (own or inherited samples);
    acquisition is one of ACQUISITIONS: "exact" (the true UCB maximiser) or "authors" (bayes_opt
    2.0.3's procedure, as in the paper's runs; evolution.Config's default).

    The posterior (Cholesky factor and α) is computed at the first ask or predict after a tell
    and cached until the next tell.
    """

    def __init__(self, dim: int, rng: np.random.Generator, acquisition: str):  # no default: Config has the one
        if acquisition not in ACQUISITIONS:
            raise ValueError(f"acquisition {acquisition!r}: choose from {', '.join(ACQUISITIONS)}")
        self.dim = dim
        self.rng = rng
        self.acquisition = acquisition
        self._X, self._y, self._noise = [], [], []
        self._posterior = None

    def tell(self, x, y: float, noise: float = OWN_NOISE):
        """Register target y at x (D,) with kernel-diagonal noise (standardised units)."""
        self._X.append(np.asarray(x, dtype=float).reshape(self.dim))
        self._y.append(float(y))
        self._noise.append(float(noise))
        self._posterior = None

    def posterior(self) -> Posterior:
        """The GP conditioned on everything told so far (at least one point)."""
        if self._posterior is None:
            self._posterior = fit_posterior(np.array(self._X), np.array(self._y),
                                            np.array(self._noise))
        return self._posterior

    def ask(self) -> np.ndarray:
        """Next point to evaluate, (D,): uniform random when empty, else the UCB maximiser of the
        chosen acquisition setting (SPEC §7): exact_maximise_ucb or authors_maximise_ucb."""
        if not self._y:
            return self.rng.random(self.dim)
        if self.acquisition == "authors":
            return authors_maximise_ucb(self.posterior(), self.rng)
        return exact_maximise_ucb(self.posterior(), self.rng)

    def predict(self, X):
        """De-standardised posterior mean and standard deviation at X (n, D): (mu, sigma)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if not self._y:
            return np.zeros(len(X)), np.ones(len(X))                 # the prior
        post = self.posterior()
        mu, sigma = standardised_predict(post, X)
        return post.y_mean + post.y_scale * mu, post.y_scale * sigma


if __name__ == "__main__":  # run by mistake: say what to run instead (exit 2, as for any misuse)
    import sys
    print("gp.py is a module of the package, not a command: "
          "run python reproduce.py (or analysis.py, bench.py, locomotion.py; each with --help)", file=sys.stderr)
    sys.exit(2)
