"""The bracketing root search on a monotone response: phi(mu), phi(mu_roll), phi(log k).

:func:`find_target` finds ``x`` in ``[lo, hi]`` with ``|f(x) - target| <= tolerance *
|target|`` for an ``f`` that rises with ``x`` (the friction angle with the friction,
the rolling friction and the stiffness), with as few evaluations as the expensive
``f`` (a lab test) allows:

1. ``f`` at the starting point (the material's value, clamped into the range);
2. ``f`` at the end of the range towards the target: the bracket. A target beyond
   that end is out of reach of this parameter; the search says so, with the range
   it measured, instead of forcing a value;
3. Brent's method (``scipy.optimize.brentq``) in the bracket, stopped as soon as an
   evaluation is within the tolerance, and with ``xtol`` sized from the tolerance
   through the bracket's secant slope (the change in ``x`` that moves ``f`` by a
   tenth of the tolerance).

``log_scale=True`` searches ``log10(x)`` (the stiffness spans two decades). Every
evaluation is memoised (Brent asks for its bracket's ends again) and recorded in
order in :attr:`SearchResult.evaluations`.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from agridem.errors import ConfigError

__all__ = ["SearchResult", "find_target"]


class _Reached(Exception):
    """An evaluation within the tolerance: Brent's loop is left there."""

    def __init__(self, u: float):
        self.u = u


@dataclass
class SearchResult:
    """Where a search ended.

    ``status``: ``"converged"`` (``x`` within the tolerance), ``"above_range"`` (the
    target is above ``f(hi)``: out of reach of this parameter), ``"below_range"``
    (below ``f(lo)``), ``"max_evals"`` (the budget ran out; ``x`` the best point).
    ``evaluations``: every ``(x, f(x))`` in the order they were made; ``reachable``:
    ``(f(lo), f(hi))`` where measured (None where not).
    """

    status: str
    x: float
    f: float
    target: float
    tolerance: float
    evaluations: list[tuple[float, float]] = field(default_factory=list)
    bracket: tuple[float, float] | None = None
    reachable: tuple[float | None, float | None] = (None, None)
    param_range: tuple[float, float] = (math.nan, math.nan)

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def relative_error(self) -> float:
        return abs(self.f - self.target) / abs(self.target)

    @property
    def n_evaluations(self) -> int:
        return len(self.evaluations)


def _check(lo: float, hi: float, target: float, tolerance: float, log_scale: bool) -> None:
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ConfigError(f"search range = [{lo}, {hi}] must satisfy lo < hi (finite)")
    if log_scale and lo <= 0:
        raise ConfigError(f"search range = [{lo}, {hi}] must be > 0 on a log scale")
    if not (math.isfinite(target) and target != 0):
        raise ConfigError(f"target = {target} must be a finite, non-zero angle")
    if not (0 < tolerance < 1):
        raise ConfigError(f"tolerance = {tolerance} is out of range (0 < tolerance < 1, "
                          "a relative error)")


def find_target(f: Callable[[float], float], target: float, lo: float, hi: float, *,
                start: float | None = None, tolerance: float = 0.02, log_scale: bool = False,
                max_evals: int = 12) -> SearchResult:
    """``x`` in ``[lo, hi]`` with ``f(x)`` within ``tolerance`` (relative) of ``target``.

    ``f`` rises with ``x``; ``start`` is the first point (default: the middle of the
    range, geometric on a log scale). See the module doc for the steps.
    """
    _check(lo, hi, target, tolerance, log_scale)
    fwd = (lambda x: math.log10(x)) if log_scale else (lambda x: x)
    inv = (lambda u: 10.0 ** u) if log_scale else (lambda u: u)
    u_lo, u_hi = fwd(lo), fwd(hi)
    raw_inv = inv

    def inv(u: float) -> float:  # the range's ends exactly, not 10 ** log10(end)
        return lo if u == u_lo else hi if u == u_hi else raw_inv(u)

    if start is None:
        u0 = 0.5 * (u_lo + u_hi)
    else:
        u0 = min(max(fwd(start), u_lo), u_hi)
    seen: dict[float, float] = {}
    order: list[tuple[float, float]] = []
    tol_abs = tolerance * abs(target)

    def g(u: float) -> float:
        """``f - target`` at ``inv(u)``; raises :class:`_Reached` within the tolerance."""
        if u not in seen:
            if len(order) >= max_evals:
                raise _Budget()
            x = inv(u)
            value = float(f(x))
            if not math.isfinite(value):
                raise ConfigError(f"the response at x = {x:g} is not a number ({value})")
            seen[u] = value
            order.append((x, value))
        if abs(seen[u] - target) <= tol_abs:
            raise _Reached(u)
        return seen[u] - target

    def result(status: str, u: float, bracket=None) -> SearchResult:
        reach = (seen.get(u_lo), seen.get(u_hi))
        return SearchResult(status, inv(u), seen[u], target, tolerance, list(order),
                            (inv(bracket[0]), inv(bracket[1])) if bracket else None,
                            reach, (lo, hi))

    def best() -> float:
        return min(seen, key=lambda u: abs(seen[u] - target))

    try:
        g0 = g(u0)
        end = u_hi if g0 < 0 else u_lo
        if end == u0:
            return result("above_range" if g0 < 0 else "below_range", u0)
        g_end = g(end)
        if (g0 < 0) == (g_end < 0):
            return result("above_range" if g0 < 0 else "below_range", end)
        a, b = sorted((u0, end))
        slope = abs(g_end - g0) / (b - a)
        xtol = max(0.1 * tol_abs / slope, 1e-12 * max(1.0, abs(b)))
        from scipy.optimize import brentq

        u = brentq(g, a, b, xtol=xtol, rtol=4 * 2.220446049250313e-16, maxiter=max_evals)
        return result("converged" if abs(seen.get(u, math.inf) - target) <= tol_abs
                      else "max_evals", u if u in seen else best(), (a, b))
    except _Reached as hit:
        return result("converged", hit.u, _bracket(seen, target))
    except (_Budget, RuntimeError):
        return result("max_evals", best(), _bracket(seen, target))


class _Budget(Exception):
    """The evaluation budget is spent."""


def _bracket(seen: dict[float, float], target: float) -> tuple[float, float] | None:
    """The evaluated points either side of the target, nearest to it (None without both)."""
    below = [u for u, v in seen.items() if v < target]
    above = [u for u, v in seen.items() if v >= target]
    if not below or not above:
        return None
    return (max(below), min(above)) if max(below) < min(above) else (min(above), max(below))
