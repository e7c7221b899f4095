"""The statistics every reported figure carries: n, sample std, paired CIs, Welch's test.

- :func:`describe`: n, mean, sample std (``ddof=1``), standard error;
- :func:`paired`: the mean paired difference (same seeds), its sample std and a
  two-sided t confidence interval (default 95 %), and the count of seeds below zero;
- :func:`welch`: Welch's unequal-variance t-test between two arms (e.g. n = 5 trials of
  Meta-TD3 against n = 5 of TD3), with the Welch-Satterthwaite degrees of freedom.

The Student-t distribution is computed here (the regularised incomplete beta function by
its continued fraction, Numerical Recipes §6.4; quantiles by bisection), so no scipy is
needed; ``tests/test_stats.py`` checks it against tabulated values.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np


def _betacf(a: float, b: float, x: float) -> float:
    """The continued fraction of the incomplete beta function (modified Lentz)."""
    tiny, eps = 1e-300, 3e-16
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 400):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        step = d * c
        h *= step
        if abs(step - 1.0) < eps:
            break
    return h


def betainc(a: float, b: float, x: float) -> float:
    """The regularised incomplete beta function I_x(a, b)."""
    if not 0.0 <= x <= 1.0:
        raise ValueError("x must be in [0, 1]")
    if x in (0.0, 1.0):
        return x
    ln = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x)
    front = math.exp(ln + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def t_cdf(t: float, df: float) -> float:
    """P(T <= t) for Student's t with ``df`` degrees of freedom (df > 0, may be fractional)."""
    if df <= 0:
        raise ValueError("df must be > 0")
    if math.isinf(t):
        return 1.0 if t > 0 else 0.0
    tail = 0.5 * betainc(0.5 * df, 0.5, df / (df + t * t))
    return 1.0 - tail if t > 0 else tail


def t_ppf(p: float, df: float) -> float:
    """The quantile of Student's t: the t with ``t_cdf(t, df) = p``."""
    if not 0.0 < p < 1.0:
        raise ValueError("p must be in (0, 1)")
    if p == 0.5:
        return 0.0
    if p < 0.5:
        return -t_ppf(1.0 - p, df)
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)


def describe(values: Sequence[float] | np.ndarray) -> dict[str, Any]:
    """n, mean, sample std (ddof = 1; None for n < 2) and standard error of ``values``."""
    x = np.asarray(values, dtype=np.float64)
    n = int(x.size)
    if n == 0:
        return {"n": 0, "mean": None, "std": None, "se": None}
    std = float(x.std(ddof=1)) if n > 1 else None
    return {
        "n": n,
        "mean": float(x.mean()),
        "std": std,
        "se": std / math.sqrt(n) if std is not None else None,
    }


def paired(
    a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray, level: float = 0.95
) -> dict[str, Any]:
    """Paired differences ``a - b`` (the same seeds): n, mean, sample std, standard error,
    the two-sided ``level`` t confidence interval of the mean, and seeds with a < b."""
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if x.shape != y.shape:
        raise ValueError(f"paired samples need one shape, got {x.shape} and {y.shape}")
    d = x - y
    out = describe(d)
    out["below"] = int((d < 0).sum())
    out["level"] = level
    if out["n"] < 2:
        out["ci"] = None
        return out
    if out["std"] == 0.0:
        out["ci"] = (out["mean"], out["mean"])
        return out
    half = t_ppf(0.5 + level / 2.0, out["n"] - 1) * out["se"]
    out["ci"] = (out["mean"] - half, out["mean"] + half)
    return out


def welch(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> dict[str, Any]:
    """Welch's two-sided t-test of mean(a) = mean(b): difference, t, df, p and the
    difference's 95 % confidence interval (Welch–Satterthwaite df).

    Needs n >= 2 in each arm; both variances zero gives t = ±inf (p = 0) or nan (p = 1).
    """
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if x.size < 2 or y.size < 2:
        raise ValueError("Welch's test needs at least 2 values per arm")
    va, vb = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    diff = float(x.mean() - y.mean())
    se = math.sqrt(va + vb)
    if se == 0.0:
        return {"diff": diff, "t": math.copysign(math.inf, diff) if diff else math.nan,
                "df": float(x.size + y.size - 2), "p": 0.0 if diff else 1.0,
                "ci": (diff, diff), "n": (int(x.size), int(y.size))}  # fmt: skip
    t = diff / se
    df = (va + vb) ** 2 / (va**2 / (x.size - 1) + vb**2 / (y.size - 1))
    p = 2.0 * (1.0 - t_cdf(abs(t), df))
    half = t_ppf(0.975, df) * se
    return {"diff": diff, "t": t, "df": df, "p": p, "ci": (diff - half, diff + half),
            "n": (int(x.size), int(y.size))}  # fmt: skip


def fmt_mean_std(values: Sequence[float] | np.ndarray, digits: int = 1) -> str:
    """``mean ± sample std (n = N)``, or ``mean (n = 1)``."""
    d = describe(values)
    if d["n"] == 0:
        return "–"
    if d["std"] is None:
        return f"{d['mean']:.{digits}f} (n = 1)"
    return f"{d['mean']:.{digits}f} ± {d['std']:.{digits}f} (n = {d['n']})"


def fmt_paired(p: dict[str, Any], digits: int = 1) -> str:
    """``+mean [lo, hi]`` of a :func:`paired` result (the CI at its level)."""
    if p["ci"] is None:
        return f"{p['mean']:+.{digits}f}"
    lo, hi = p["ci"]
    return f"{p['mean']:+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]"


__all__ = [
    "betainc",
    "describe",
    "fmt_mean_std",
    "fmt_paired",
    "paired",
    "t_cdf",
    "t_ppf",
    "welch",
]
