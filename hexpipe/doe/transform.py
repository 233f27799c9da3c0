"""The response transform of thesis §5.2: Y' = exp(Y/s) and back, Y = s·ln(Y'), and the choice of s — by R²
of the full model (the thesis's), or by its profile log-likelihood — on a log grid refined by a bounded
scalar search.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import optimize

from hexpipe.doe.terms import model_matrix

_SCALE_GRID_POINTS = 61
_MAX_EXPONENT = 700.0  # exp(700) ~ 1e304: keep Y/s below this so exp cannot overflow


def exp_transform(y, scale: float) -> np.ndarray:
    """Y' = exp(Y / s) (thesis eq. 23, s = 7500 there)."""
    return np.exp(np.asarray(y, dtype=float) / scale)


def back_transform(y_prime, scale: float | None) -> np.ndarray:
    """Y = s·ln(Y'); NaN where Y' ≤ 0 (e.g. a lower interval bound below zero). Identity for None."""
    y_prime = np.asarray(y_prime, dtype=float)
    if scale is None:
        return y_prime
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(y_prime > 0, scale * np.log(np.where(y_prime > 0, y_prime, 1.0)), np.nan)


def r2_of_scale(q: np.ndarray, y: np.ndarray, scale: float) -> float:
    """R² of the full model for Y' = exp(Y/s), given Q of the model matrix's QR decomposition.

    exp(Y/s − c) is used with c = max(Y)/s: R² does not change when Y' is multiplied by a constant, and
    the shift keeps exp from overflowing.
    """
    z = y / scale
    yt = np.exp(z - z.max())
    resid = yt - q @ (q.T @ yt)
    return 1 - float(resid @ resid) / float(((yt - yt.mean()) ** 2).sum())


def profile_loglik_of_scale(q: np.ndarray, y: np.ndarray, scale: float) -> float:
    """Box–Cox-style profile log-likelihood of s for the full model on Y' = exp(Y/s), up to a constant:
    ℓ(s) = −(n/2)·ln SSE(s) + Σ ln |dY'/dY| = −(n/2)·ln SSE(s) + Σ Y/s − n·ln s.

    The Jacobian makes ℓ comparable across s (the likelihood of the *untransformed* Y); ℓ does not change
    when Y' is multiplied by a constant, so exp(Y/s − max Y/s) is used (SSE scaled by exp(−2·max Y/s)).
    """
    z = y / scale
    shift = z.max()
    yt = np.exp(z - shift)
    resid = yt - q @ (q.T @ yt)
    n = len(y)
    sse = float(resid @ resid)
    if sse <= 0:
        return -math.inf
    return -0.5 * n * (math.log(sse) + 2 * shift) + float(z.sum()) - n * math.log(scale)


def search_scale(cells: pd.DataFrame, terms: list[str], bounds: tuple[float, float], criterion: str = "r2"):
    """Choose s in ``bounds`` maximising R² of the full model on exp(Y/s) (``criterion="r2"``, the thesis's
    choice), or its profile log-likelihood with the Jacobian (``"profile"``, :func:`profile_loglik_of_scale`:
    the maximum-likelihood s, which does not reward squeezing within-run outliers).

    A log-spaced grid of ``_SCALE_GRID_POINTS`` values gives the curve; the best grid point is refined
    by a bounded scalar search on log s between its neighbours. The lower bound is raised, if needed, so
    that max(Y)/s stays below 700 (no overflow when the final model is fitted). Returns ``(s, curve)``;
    ``curve`` has columns ``scale, r2, chosen``.
    """
    y = cells["y"].to_numpy(dtype=float)
    lo, hi = bounds
    if y.max() > 0:
        lo = max(lo, y.max() / _MAX_EXPONENT)
    if lo >= hi:
        raise ValueError(f"scale_bounds {list(bounds)} too small for rewards up to {y.max():g}")
    if criterion not in ("r2", "profile"):
        raise ValueError(f"scale criterion must be r2 or profile, got {criterion!r}")
    q, _ = np.linalg.qr(model_matrix(cells, terms).to_numpy())
    objective = r2_of_scale if criterion == "r2" else profile_loglik_of_scale
    grid = np.geomspace(lo, hi, _SCALE_GRID_POINTS)
    value = np.array([objective(q, y, s) for s in grid])
    i = int(np.nanargmax(value))
    a, b = np.log(grid[max(i - 1, 0)]), np.log(grid[min(i + 1, len(grid) - 1)])
    best_s, best_v = float(grid[i]), float(value[i])
    if b > a:
        res = optimize.minimize_scalar(lambda u: -objective(q, y, math.exp(u)), bounds=(a, b), method="bounded")
        if -res.fun > best_v:
            best_s, best_v = math.exp(res.x), float(-res.fun)
    scales = np.append(grid, best_s)
    r2 = value if criterion == "r2" else np.array([r2_of_scale(q, y, v) for v in grid])
    best_r2 = best_v if criterion == "r2" else r2_of_scale(q, y, best_s)
    curve = pd.DataFrame({"scale": scales, "r2": np.append(r2, best_r2)})
    if criterion == "profile":
        curve["profile_loglik"] = np.append(value, best_v)
    curve["chosen"] = False
    curve.loc[len(curve) - 1, "chosen"] = True
    curve = curve.sort_values("scale", kind="stable").drop_duplicates("scale", keep="last")
    return best_s, curve.reset_index(drop=True)


def parse_scale_option(text: str, allow_search: bool = False) -> float | str:
    t = str(text).strip().lower()
    if t == "none" or (allow_search and t in ("search", "profile")):
        return t
    try:
        s = float(t)
    except ValueError:
        raise ValueError(f"--scale must be a positive number{', search' if allow_search else ''} or none") from None
    if not s > 0:
        raise ValueError("--scale must be positive")
    return s
