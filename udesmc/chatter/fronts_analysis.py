"""Trade-off fronts of chatter against accuracy: Pareto sets, the front as a function, dominance, a summary.

Each law's tuning sweep gives points (x, y) = (RMS tracking error, chatter metric, TV_u by
default), both to be small, with a status (stable / chatters / diverges). Definitions
(``docs/chatter-metrics.md``, "Trade-off fronts"):

* **eligible** points: every point that does not diverge (a chattering point is a legitimate
  operating point; its chatter is on the y axis);
* **pareto**: the eligible points that no other eligible point of the same law beats in both
  coordinates (<= in both, < in one);
* **the front** F(x) = min{ y_i : eligible i, x_i <= x }: the least chatter at which the law
  reaches an accuracy x; a non-increasing step function, defined for x >= the law's best
  accuracy, constant beyond its worst;
* **dominance**: over the accuracy range where both laws have *stable* points,
  [max(lo_A, lo_B), min(hi_A, hi_B)] with lo, hi the smallest and largest x of a law's stable
  points, "A dominates B" when F_A <= (1 + tol) F_B + floor everywhere on it and
  F_A < (1 - tol) F_B - floor somewhere (tol: the report's relative tie band; floor: an absolute
  one, the TV_u that rejecting the disturbance alone needs; fronts that never differ by more than
  the bands tie, and dominate neither way);
* **summary**: the hypervolume indicator of the front in log-log axes (Zitzler and Thiele
  1999): the area between the front and the reference chatter level y_ref over the accuracy
  range [x_min, x_ref], where x_min is the best accuracy any law reaches on the effect and
  (x_ref, y_ref) the definition's reference point,

      S = integral over log10 x in [log10 x_min, log10 x_ref] of max(0, log10 y_ref - log10 F(x)),

  in decades squared. Below a law's best accuracy F is infinite and adds nothing, so S rewards
  both reaching a better accuracy and chattering less at a given accuracy; larger is better.
  The law's chattering points count (they are on the front); diverging ones do not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["FrontPoint", "analyse_effect", "dominates", "front_value", "pareto_indices", "stable_range", "summary"]


@dataclass(frozen=True)
class FrontPoint:
    """One tuning of one law: accuracy x, chatter y and status (x, y None when the run diverged)."""

    x: float | None
    y: float | None
    status: str

    @property
    def eligible(self) -> bool:
        """Return whether the point counts on the front: it does not diverge and x, y are finite."""
        return (
            self.status != "diverges"
            and self.x is not None
            and self.y is not None
            and math.isfinite(self.x)
            and math.isfinite(self.y)
        )


def _eligible_xy(points: list[FrontPoint]) -> dict[int, tuple[float, float]]:
    """Return (x, y) of each eligible point by its index, ascending (eligible implies x and y are not None)."""
    return {i: (p.x, p.y) for i, p in enumerate(points) if p.eligible and p.x is not None and p.y is not None}


def pareto_indices(points: list[FrontPoint]) -> list[int]:
    """Return the indices of the eligible points no other eligible point beats (<= in x and y, < in one), ascending."""
    xy = _eligible_xy(points)
    out = []
    for i, (xi, yi) in xy.items():
        beaten = any(xj <= xi and yj <= yi and (xj < xi or yj < yi) for j, (xj, yj) in xy.items() if j != i)
        if not beaten:
            out.append(i)
    return out


def front_value(points: list[FrontPoint], x: float) -> float:
    """Return F(x) = min y over eligible points with accuracy <= x (inf below the law's best accuracy)."""
    ys = [y for x_i, y in _eligible_xy(points).values() if x_i <= x]
    return min(ys) if ys else math.inf


def stable_range(points: list[FrontPoint]) -> tuple[float, float] | None:
    """Return the (smallest, largest) x of the stable points, or None without one."""
    xs = [x for i, (x, _) in _eligible_xy(points).items() if points[i].status == "stable"]
    return (min(xs), max(xs)) if xs else None


def _breakpoints(a: list[FrontPoint], b: list[FrontPoint], lo: float, hi: float) -> list[float]:
    xs = {lo, hi}
    xs.update(x for pts in (a, b) for x, _ in _eligible_xy(pts).values() if lo <= x <= hi)
    return sorted(xs)


def dominates(a: list[FrontPoint], b: list[FrontPoint], tol: float = 0.0, floor: float = 0.0) -> bool | None:
    """Whether A's front dominates B's (see the module docstring); None when no common stable range.

    The fronts are step functions that change only at the points' x, so comparing them at every
    point of either law inside the range, and at its ends, compares them everywhere on it.
    """
    ra, rb = stable_range(a), stable_range(b)
    if ra is None or rb is None:
        return None
    lo, hi = max(ra[0], rb[0]), min(ra[1], rb[1])
    if lo > hi:
        return None
    xs = _breakpoints(a, b, lo, hi)
    fa = np.array([front_value(a, x) for x in xs])
    fb = np.array([front_value(b, x) for x in xs])
    nowhere_above = bool(np.all(fa <= (1 + tol) * fb + floor))
    somewhere_below = bool(np.any(fa < (1 - tol) * fb - floor))
    return nowhere_above and somewhere_below


def summary(points: list[FrontPoint], x_ref: float, y_ref: float) -> float | None:
    """Return the hypervolume S of the front against the reference point (x_ref, y_ref) in log10 axes.

    See the module docstring; None when the law has no eligible point.
    """
    xs = sorted({x for x, _ in _eligible_xy(points).values() if x < x_ref})
    if not any(p.eligible for p in points):
        return None
    edges = xs + [x_ref]
    area = 0.0
    for x0, x1 in zip(edges[:-1], edges[1:], strict=True):
        height = math.log10(y_ref) - math.log10(front_value(points, x0))
        area += max(0.0, height) * (math.log10(x1) - math.log10(x0))
    return area


def analyse_effect(
    laws: dict[str, list[FrontPoint]], tol: float, x_ref: float, y_ref: float, floor: float = 0.0
) -> dict:
    """Analyse the fronts of one effect.

    Returns the Pareto and summary per law, the dominance pairs [A, B], the ties and the pairs
    without a common stable range.
    """
    per_law = {
        name: {"pareto": pareto_indices(pts), "summary": summary(pts, x_ref, y_ref), "stable_range": stable_range(pts)}
        for name, pts in laws.items()
    }
    pairs, ties, no_overlap = [], [], []
    names = list(laws)
    for a in names:
        for b in names:
            if a == b:
                continue
            verdict = dominates(laws[a], laws[b], tol, floor)
            if verdict:
                pairs.append([a, b])
            elif names.index(a) < names.index(b):
                if verdict is None:
                    no_overlap.append([a, b])
                elif not dominates(laws[b], laws[a], tol, floor) and _equal(laws[a], laws[b], tol, floor):
                    ties.append([a, b])
    return {"laws": per_law, "dominance": pairs, "ties": ties, "no_common_stable_range": no_overlap}


def _equal(a: list[FrontPoint], b: list[FrontPoint], tol: float, floor: float = 0.0) -> bool:
    """Return whether the fronts agree within +-tol (relative) plus ``floor`` over the common stable range."""
    ra, rb = stable_range(a), stable_range(b)
    assert ra is not None and rb is not None, "called only for fronts with a common stable range"
    lo, hi = max(ra[0], rb[0]), min(ra[1], rb[1])
    xs = _breakpoints(a, b, lo, hi)
    fa = np.array([front_value(a, x) for x in xs])
    fb = np.array([front_value(b, x) for x in xs])
    return bool(np.all(np.abs(fa - fb) <= tol * np.maximum(fa, fb) + floor))
