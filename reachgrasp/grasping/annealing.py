"""GraspIt!'s simulated annealing (``SimAnn`` + ``SimAnnPlanner``, spec §2), independent of what is optimised.

* Schedule: ``T(k) = T0 exp(-C k^(1/D))``; neighbour temperature ``T_y = T(k; YC, YDIMS) * NBR_ADJ``, acceptance
  temperature ``T_h = T(k; HC, HDIMS)``; the step counter starts at ``K0`` (30,000 in ANNEAL_DEFAULT).
* Neighbour: every variable jumps by ``y * max_jump`` with Ingber's ``y = sign(u - 1/2) T ((1 + 1/T)^|2u-1| - 1)``,
  redrawn until inside its range (circular variables wrap once; after 100 draws the value is clamped).
* One iteration: up to 11 neighbours until one is legal (not in collision). All illegal = FAIL: the counter does
  not advance. Otherwise accept with ``P = 1`` if better, else ``exp((E_old - E_new) ERR_ADJ / T_h)``; the
  counter advances for both JUMP and KEEP.
* After each JUMP the state is offered to a best list of distinct states (distance < 0.2 = same).
* ``steps`` counts successful (JUMP or KEEP) iterations, as GraspIt's ``maxSteps - K0``.

Guard against an endless run (every neighbour colliding, e.g. a state boxed in by obstacles): at most
``max_fail_iterations`` FAIL iterations (default = ``steps``) are allowed; then the run stops early and
``AnnealStats.stopped_early`` is set.

Randomness comes from one seeded ``numpy.random.Generator`` (uniforms drawn in blocks), so a run is a
deterministic function of (evaluator, space, steps, seed).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numba as nb
import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.grasping.search_space import SearchSpace, state_distance_kernel

__all__ = [
    "AnnealParams",
    "ANNEAL_DEFAULT",
    "temperature",
    "ingber",
    "neighbour",
    "BestList",
    "AnnealStats",
    "AnnealResult",
    "anneal",
    "MAX_NEIGHBOUR_TRIES",
    "BEST_LIST_SIZE",
    "DISTINCT_THRESHOLD",
]

MAX_NEIGHBOUR_TRIES = 11
"""Neighbours tried per iteration before FAIL (GraspIt: attempts 0..10)."""
BEST_LIST_SIZE = 20
DISTINCT_THRESHOLD = 0.2
INITIAL_ENERGY = 1e8
"""Energy given to the (never evaluated) initial state, so the first legal neighbour is always accepted."""
OFFER_LIMIT = 1e5
"""While the best list is not full, only states below this energy are offered."""
_UBLOCK = 1 << 15


@dataclass(frozen=True)
class AnnealParams:
    """An SA parameter set (spec §2.1). Defaults: ANNEAL_DEFAULT."""

    yc: float = 7.0
    hc: float = 7.0
    ydims: float = 8.0
    hdims: float = 8.0
    nbr_adj: float = 1.0
    err_adj: float = 1e-6
    t0: float = 1e6
    k0: int = 30000

    def neighbour_temperature(self, k: float) -> float:
        return temperature(k, self.t0, self.yc, self.ydims) * self.nbr_adj

    def accept_temperature(self, k: float) -> float:
        return temperature(k, self.t0, self.hc, self.hdims)


ANNEAL_DEFAULT = AnnealParams()


def temperature(k: float | ArrayLike, t0: float = 1e6, c: float = 7.0, d: float = 8.0) -> float | NDArray[np.float64]:
    """``T0 exp(-C k^(1/D))`` at step ``k``."""
    return t0 * np.exp(-c * np.power(k, 1.0 / d))


@nb.njit(cache=True)
def _ingber(u: float, T: float) -> float:
    v = abs(2.0 * u - 1.0)
    y = T * ((1.0 + 1.0 / T) ** v - 1.0)
    return y if u >= 0.5 else -y


def ingber(u: ArrayLike, T: float) -> NDArray[np.float64]:
    """Ingber's neighbour distribution: uniform ``u`` in [0, 1] -> ``y`` in [-1, 1] (heavy-tailed, scale ``T``)."""
    u = np.asarray(u, dtype=np.float64)
    y = T * ((1.0 + 1.0 / T) ** np.abs(2.0 * u - 1.0) - 1.0)
    return np.where(u >= 0.5, y, -y)


@nb.njit(cache=True)
def _neighbour(x, out, T, lo, hi, jump, circ, ubuf, ui):
    """Perturb every variable of ``x`` into ``out``; consumes uniforms ``ubuf[ui:]``; returns the new index."""
    for i in range(x.shape[0]):
        c = x[i]
        for _ in range(100):
            c = x[i] + _ingber(ubuf[ui], T) * jump[i]
            ui += 1
            if circ[i]:
                span = hi[i] - lo[i]
                if c > hi[i]:
                    c -= span
                elif c < lo[i]:
                    c += span
            if c > hi[i] and c - hi[i] < 1e-7:
                c = hi[i]
            elif c < lo[i] and lo[i] - c < 1e-7:
                c = lo[i]
            if lo[i] <= c <= hi[i]:
                break
        if c > hi[i]:
            c = hi[i]
        elif c < lo[i]:
            c = lo[i]
        out[i] = c
    return ui


def neighbour(x: ArrayLike, T: float, space: SearchSpace, rng: np.random.Generator) -> NDArray[np.float64]:
    """One neighbour of state ``x`` at neighbour temperature ``T`` (convenience wrapper; the loop uses the kernel)."""
    x = np.asarray(x, dtype=np.float64)
    ubuf = rng.random(100 * len(x))
    out = np.empty_like(x)
    _neighbour(x, out, T, space.lower, space.upper, space.max_jump, space.circular, ubuf, 0)
    return out


# -- best list -------------------------------------------------------------------------------------------------------
@nb.njit(cache=True)
def _offer(x, e, bx, be, count, size, r_obj_mm, thr):
    """GraspIt's addToListOfUniqueSolutions on arrays sorted by energy; returns the new count."""
    # Remove worse near-duplicates; bail out if a better or equal one exists.
    keep = np.ones(count, dtype=np.bool_)
    for m in range(count):
        if state_distance_kernel(x, bx[m], r_obj_mm) < thr:
            if e < be[m]:
                keep[m] = False
            else:
                return count
    j = 0
    for m in range(count):
        if keep[m]:
            if j != m:
                bx[j] = bx[m]
                be[j] = be[m]
            j += 1
    count = j
    # Insert sorted (stable: after equal energies), truncate to size.
    pos = count
    for m in range(count):
        if e < be[m]:
            pos = m
            break
    if pos >= size:
        return count
    last = count if count < size else size - 1
    for m in range(last, pos, -1):
        bx[m] = bx[m - 1]
        be[m] = be[m - 1]
    bx[pos] = x
    be[pos] = e
    return count + 1 if count < size else size


class BestList:
    """The ``size`` best distinct states seen after jumps, sorted by energy ascending (spec §2.7)."""

    def __init__(self, n_vars: int, r_obj_mm: float, size: int = BEST_LIST_SIZE, threshold: float = DISTINCT_THRESHOLD):
        if size < 1:
            raise ValueError(f"best list size must be >= 1, got {size}")
        if not r_obj_mm > 0:
            raise ValueError(f"object max radius must be > 0 mm, got {r_obj_mm}")
        self.size = int(size)
        self.r_obj_mm = float(r_obj_mm)
        self.threshold = float(threshold)
        self.x = np.zeros((self.size, n_vars))
        self.e = np.full(self.size, np.inf)
        self.count = 0

    @property
    def worst(self) -> float:
        return float(self.e[self.count - 1]) if self.count == self.size else OFFER_LIMIT

    def offer(self, x: NDArray[np.float64], e: float) -> None:
        if e < self.worst:
            self.count = int(_offer(x, e, self.x, self.e, self.count, self.size, self.r_obj_mm, self.threshold))

    def states(self) -> NDArray[np.float64]:
        return self.x[: self.count].copy()

    def energies(self) -> NDArray[np.float64]:
        return self.e[: self.count].copy()


# -- the loop --------------------------------------------------------------------------------------------------------
@dataclass
class AnnealStats:
    """Counters of one SA run."""

    steps: int = 0
    """Successful iterations (JUMP + KEEP)."""
    jumps: int = 0
    fails: int = 0
    """Iterations in which all 11 neighbours collided."""
    evaluations: int = 0
    """Neighbours generated (each one a legality check)."""
    legal: int = 0
    """Neighbours that were legal (each one an energy evaluation)."""
    stopped_early: bool = False
    seconds: float = 0.0
    final_k: int = 0

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class AnnealResult:
    """Best distinct states (N, n_vars) with their energies (N,), ascending, plus run counters."""

    states: NDArray[np.float64]
    energies: NDArray[np.float64]
    stats: AnnealStats = field(default_factory=AnnealStats)
    current: NDArray[np.float64] | None = None
    current_energy: float = INITIAL_ENERGY


Evaluator = Callable[[NDArray[np.float64]], "float | None"]
"""``evaluate(x) -> energy``, or None when the state is illegal (in collision). ``x`` must not be kept."""


def anneal(
    evaluate: Evaluator,
    space: SearchSpace,
    steps: int,
    rng: np.random.Generator,
    r_obj_mm: float,
    params: AnnealParams = ANNEAL_DEFAULT,
    best_size: int = BEST_LIST_SIZE,
    x0: ArrayLike | None = None,
    max_fail_iterations: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> AnnealResult:
    """Run ``steps`` SA iterations from ``x0`` (default: the space defaults) and return the best list.

    ``r_obj_mm`` is the object's max radius (mm), the position scale of the state distance. ``progress`` is
    called with the number of newly completed steps now and then.
    """
    if steps < 0:
        raise ValueError(f"steps must be >= 0, got {steps}")
    t_start = time.perf_counter()
    lo, hi, jump, circ = space.lower, space.upper, space.max_jump, space.circular
    x_cur = np.array(space.default if x0 is None else x0, dtype=np.float64)
    if x_cur.shape != (space.n_vars,):
        raise ValueError(f"x0 must have {space.n_vars} values, got shape {x_cur.shape}")
    x_new = np.empty_like(x_cur)
    e_cur = INITIAL_ENERGY
    best = BestList(space.n_vars, r_obj_mm, best_size)
    stats = AnnealStats()
    max_fails = steps if max_fail_iterations is None else int(max_fail_iterations)
    margin = 100 * space.n_vars * MAX_NEIGHBOUR_TRIES + 1
    ubuf = rng.random(max(_UBLOCK, 2 * margin))
    ui = 0
    k = int(params.k0)
    t0, yc, yd, hc, hd, nadj, eadj = params.t0, params.yc, params.ydims, params.hc, params.hdims, params.nbr_adj, params.err_adj
    exp = math.exp
    reported = 0
    done = 0
    while done < steps:
        if ui > len(ubuf) - margin:
            ubuf = rng.random(len(ubuf))
            ui = 0
        T_y = t0 * exp(-yc * k ** (1.0 / yd)) * nadj
        T_h = t0 * exp(-hc * k ** (1.0 / hd))
        e_new = None
        for _ in range(MAX_NEIGHBOUR_TRIES):
            ui = _neighbour(x_cur, x_new, T_y, lo, hi, jump, circ, ubuf, ui)
            stats.evaluations += 1
            e_new = evaluate(x_new)
            if e_new is not None:
                break
        if e_new is None:
            stats.fails += 1
            if stats.fails > max_fails:
                stats.stopped_early = True
                break
            continue
        stats.legal += 1
        u = ubuf[ui]
        ui += 1
        if e_new < e_cur or exp((e_cur - e_new) * eadj / T_h) > u:
            x_cur, x_new = x_new, x_cur
            e_cur = float(e_new)
            stats.jumps += 1
            best.offer(x_cur, e_cur)
        k += 1
        done += 1
        if progress is not None and done - reported >= 500:
            progress(done - reported)
            reported = done
    if progress is not None and done > reported:
        progress(done - reported)
    stats.steps = done
    stats.final_k = k
    stats.seconds = time.perf_counter() - t_start
    return AnnealResult(best.states(), best.energies(), stats, x_cur.copy(), e_cur)
