"""Eq. 7: maximise the scooped volume over the scoop start (r, theta) in a zone's sector.

Bayesian optimisation as in the paper (§III-F-1): ``n_init`` (20) points spread
uniformly in Cartesian space over the sector - a square lattice sized to hold
that many, jittered by Gaussian noise of a quarter of its spacing and mapped to
polar (r, theta) - then ``n_iter`` (10) points each maximising the expected
improvement of a Gaussian process (scikit-learn) fitted to all calls so far:
30 objective calls. The answer is the best point called (its volume is known, not
predicted). Beside it, the baselines of the benchmark: a polar grid, uniform
random samples and the exhaustive grid.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.optimize import minimize
from scipy.special import ndtr
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel
from threadpoolctl import ThreadpoolController

from planning.digging.gp import GrowingPosterior
from planning.digging.objective import ScoopObjective


@dataclass(frozen=True)
class SearchResult:
    r: float
    theta: float
    volume_m3: float
    evaluations: int
    samples: np.ndarray  # (n, 3): r, theta, volume of every call in order
    length_scale: tuple[float, float] | None = None  # the GP kernel's last (r, theta) length scales, unit sector


def _in_sector(r, t, b) -> np.ndarray:
    return (r >= b[0, 0]) & (r <= b[0, 1]) & (t >= b[1, 0]) & (t <= b[1, 1])


def cartesian_sampler(bounds: np.ndarray, n: int, noise: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` (r, theta) points uniform in Cartesian space over the sector, jittered (paper §III-F-1)."""
    (r0, r1), (t0, t1) = bounds
    area = 0.5 * (t1 - t0) * (r1 * r1 - r0 * r0)
    mid = 0.5 * (t0 + t1)
    off = rng.random(2)  # lattice phase
    best = None
    # The lattice spacing that puts closest to (and at least) n points inside the sector.
    for scale in np.linspace(0.6, 1.3, 36):
        s = scale * math.sqrt(area / n)
        ext = r1 + s
        g = (np.arange(-math.ceil(ext / s) - 1, math.ceil(ext / s) + 2) + off[0]) * s
        h = (np.arange(-math.ceil(ext / s) - 1, math.ceil(ext / s) + 2) + off[1]) * s
        gx, gy = np.meshgrid(g, h)
        # lattice axes along the zone's bisector
        x = gx.ravel() * math.cos(mid) - gy.ravel() * math.sin(mid)
        y = gx.ravel() * math.sin(mid) + gy.ravel() * math.cos(mid)
        r, t = np.hypot(x, y), np.arctan2(y, x)
        t = (t - t0 + math.pi) % (2 * math.pi) + t0 - math.pi
        ok = _in_sector(r, t, bounds)
        if ok.sum() >= n and (best is None or ok.sum() < best[0].size):
            best = (x[ok], y[ok], s)
    if best is None:  # sector too thin for a lattice: fall back to uniform-area samples
        r = np.sqrt(rng.uniform(r0 * r0, r1 * r1, n))
        return np.column_stack([r, rng.uniform(t0, t1, n)])
    x, y, s = best
    pick = rng.choice(x.size, size=n, replace=False) if x.size > n else np.arange(n)
    x = x[pick] + rng.normal(0.0, noise * s, n)
    y = y[pick] + rng.normal(0.0, noise * s, n)
    r, t = np.hypot(x, y), np.arctan2(y, x)
    t = (t - t0 + math.pi) % (2 * math.pi) + t0 - math.pi
    return np.column_stack([np.clip(r, r0, r1), np.clip(t, t0, t1)])


def _unit(p: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (p - b[:, 0]) / (b[:, 1] - b[:, 0])


def _candidates(rng: np.random.Generator, n: int, best: np.ndarray) -> np.ndarray:
    """EI candidates on the unit square: uniform, around the incumbent, and on the sector's
    edges (the longest drag starts on the outer arc, so optima often lie on a bound)."""
    edge = rng.random((n // 4, 2))
    side = rng.integers(0, 4, n // 4)
    edge[side < 2, 0] = side[side < 2]  # r = r_min or r_max
    edge[side >= 2, 1] = side[side >= 2] - 2  # theta = theta_min or theta_max
    near = np.clip(best + rng.normal(0, 0.04, (n // 4, 2)), 0, 1)
    return np.vstack([rng.random((n, 2)), near, edge])


def _lbfgs(obj_func, theta0, bounds):
    # sklearn's default optimiser, with an iteration cap: the GP has 4 hyperparameters
    # and 20-30 points; the cap keeps a fit to a few ms.
    res = minimize(obj_func, theta0, method="L-BFGS-B", jac=True, bounds=bounds, options={"maxiter": MAXITER})
    return res.x, res.fun


@lru_cache(maxsize=1)
def _blas() -> ThreadpoolController:
    # Scanning the loaded libraries costs ~5 ms; do it once.
    return ThreadpoolController()


REFIT = (0,)  # refinements that refit the kernel's hyperparameters; the others keep them
NUGGET = 1e-4  # white-noise variance on the normalised volumes
MAXITER = 20
N_CANDIDATES = 512  # uniform EI candidates; a quarter as many near the incumbent and on the edges each


def bayesian_search(
    obj: ScoopObjective,
    rng: np.random.Generator,
    n_init: int = 20,
    n_iter: int = 10,
    noise: float = 0.25,
    n_candidates: int = N_CANDIDATES,
    length_scale: tuple[float, float] | None = None,
) -> SearchResult:
    """Eq. 7 by GP + expected improvement: ``n_init + n_iter`` objective calls.

    ``length_scale``: the kernel's length scales to start the hyperparameter fit from (the
    last search's in the same zone: the ground changes by one scoop between them, so the
    fit starts near its optimum); default (0.2, 0.2) of the unit sector."""
    # 30x30 matrices: BLAS threads only add contention.
    with _blas().limit(limits=1):
        return _bayesian_search(obj, rng, n_init, n_iter, noise, n_candidates, length_scale)


def _fit_kernel(kernel, X: np.ndarray, y: np.ndarray):
    gp = GaussianProcessRegressor(kernel=kernel, normalize_y=True, optimizer=_lbfgs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gp.fit(X, y)
    return gp.kernel_


def _bayesian_search(obj, rng, n_init, n_iter, noise, n_candidates, length_scale) -> SearchResult:
    b = obj.bounds()
    X = cartesian_sampler(b, n_init, noise, rng)
    y = obj.many(X[:, 0], X[:, 1])
    # normalize_y scales the volumes to unit variance, so the signal variance is fixed at 1 and
    # a small fixed nugget absorbs the kinks (bucket full, zone edges) of the deterministic
    # objective: only the two length scales are fitted, which keeps the fits cheap.
    ls = [0.2, 0.2] if length_scale is None else [float(v) for v in length_scale]
    kernel = ConstantKernel(1.0, "fixed") * Matern(length_scale=ls, length_scale_bounds=(0.02, 3.0), nu=2.5) + WhiteKernel(NUGGET, "fixed")
    post = None
    for it in range(n_iter):
        if np.ptp(y) <= 1e-12:
            # A flat response (nothing to dig, or the bucket fills everywhere): nothing to model;
            # spend the call where the samples are sparsest.
            cand = rng.random((n_candidates, 2))
            d = np.min(np.linalg.norm(cand[:, None, :] - _unit(X, b)[None], axis=2), axis=1)
            nxt = cand[int(np.argmax(d))]
        else:
            # Hyperparameters are fitted on the first model (20 points) and kept: each later
            # call only grows the posterior's factor. A second fit halfway costs a third of
            # the search; without it 1 of the digging benchmark's 220 states gets a worse
            # scoop (0.46 instead of 0.79 m3), the mean error stays 0.002 m3.
            if it in REFIT:
                kernel = _fit_kernel(kernel, _unit(X, b), y)
                post = None
            if post is None:
                post = GrowingPosterior(kernel, _unit(X, b), y)
            ib = int(np.argmax(y))
            cand = _candidates(rng, n_candidates, _unit(X[ib], b))
            mu, sd = post.predict(cand)
            best = y.max()
            xi = 0.01 * max(np.ptp(y), 1e-9)
            z = (mu - best - xi) / np.maximum(sd, 1e-12)
            # the standard normal's cdf and pdf (scipy.stats.norm's, without its per-call argument checks)
            ei = (mu - best - xi) * ndtr(z) + sd * np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)
            nxt = cand[int(np.argmax(ei))]
        p = b[:, 0] + nxt * (b[:, 1] - b[:, 0])
        v = obj(float(p[0]), float(p[1]))
        if post is not None:
            post.add(nxt, v)
        X = np.vstack([X, p])
        y = np.append(y, v)
    i = int(np.argmax(y))
    ls_out = tuple(float(v) for v in np.atleast_1d(kernel.k1.k2.length_scale))
    return SearchResult(float(X[i, 0]), float(X[i, 1]), float(y[i]), len(y), np.column_stack([X, y]), ls_out)


def grid_search(obj: ScoopObjective, n_r: int, n_theta: int, centred: bool = True) -> SearchResult:
    """A polar grid of ``n_r x n_theta`` starts (cell-centred, or including the bounds)."""
    b = obj.bounds()
    if centred:
        r = b[0, 0] + (np.arange(n_r) + 0.5) / n_r * (b[0, 1] - b[0, 0])
        t = b[1, 0] + (np.arange(n_theta) + 0.5) / n_theta * (b[1, 1] - b[1, 0])
    else:
        r = np.linspace(b[0, 0], b[0, 1], n_r)
        t = np.linspace(b[1, 0], b[1, 1], n_theta)
    R, T = np.meshgrid(r, t, indexing="ij")
    v = obj.many(R, T)
    i = int(np.argmax(v))
    return SearchResult(float(R.ravel()[i]), float(T.ravel()[i]), float(v[i]), v.size, np.column_stack([R.ravel(), T.ravel(), v]))


def random_search(obj: ScoopObjective, n: int, rng: np.random.Generator) -> SearchResult:
    """``n`` starts uniform over the sector's area."""
    b = obj.bounds()
    r = np.sqrt(rng.uniform(b[0, 0] ** 2, b[0, 1] ** 2, n))
    t = rng.uniform(b[1, 0], b[1, 1], n)
    v = obj.many(r, t)
    i = int(np.argmax(v))
    return SearchResult(float(r[i]), float(t[i]), float(v[i]), n, np.column_stack([r, t, v]))
