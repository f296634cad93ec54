"""Statistics of a paired comparison over groups (``show3d-kit compare``): the per-group
(error sum, joint count) of A and B, the BCa bootstrap interval of ΔADE over them
(``scipy.stats.bootstrap``), the percentile interval's multinomial resamples, and the
sign-flip permutation test. No I/O: :mod:`show3d_kit.evaluation.compare` builds the sums
from prediction files and assembles the result.
"""

from __future__ import annotations

import inspect
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Level of every interval.
CI_LEVEL = 0.95
#: Interval methods of :func:`show3d_kit.evaluation.compare.bootstrap`: BCa (the default) and the plain percentile interval.
CI_METHODS: tuple[str, ...] = ("BCa", "percentile")
#: Up to this many groups the sign-flip test enumerates all 2^G flips (65,536 at 16).
EXACT_FLIPS_MAX_GROUPS = 16
#: Beyond it, this many random flips (seeded by ``--seed``).
SAMPLED_FLIPS = 20_000


@dataclass(frozen=True)
class PairedSums:
    """Per group ``(G,)`` error sums of A and B and joint counts, per hand, on the common targets."""

    groups: np.ndarray  # (G,) group names
    error_sum_a_mm: dict[str, np.ndarray]
    error_sum_b_mm: dict[str, np.ndarray]
    num_joints: dict[str, np.ndarray]


def pooled_ade(error_sum: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """The official pooled ADE, error sum / joint count (NaN where there are no joints)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(joints > 0, error_sum / np.where(joints > 0, joints, 1.0), np.nan)


def nanmean_rows(values: list[np.ndarray]) -> np.ndarray:
    """The element-wise mean of ``values`` over their finite entries (NaN where none is)."""
    stack = np.stack(values)
    have = np.isfinite(stack)
    count = have.sum(axis=0)
    total = np.where(have, stack, 0.0).sum(axis=0)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def bootstrap_counts(num_groups: int, n_boot: int, seed: int) -> np.ndarray:
    """``(n_boot, G)`` multinomial counts: how often each group is drawn in each resample
    (the percentile method's resamples; ``method="percentile"``)."""
    rng = np.random.default_rng(seed)
    return rng.multinomial(num_groups, np.full(num_groups, 1.0 / num_groups), size=n_boot).astype(
        np.float64
    )


def percentile_interval(draws: np.ndarray) -> list[float] | None:
    """The central :data:`CI_LEVEL` percentile interval of the finite ``draws`` (None: none)."""
    ok = draws[np.isfinite(draws)]
    if ok.size == 0:
        return None
    alpha = (1.0 - CI_LEVEL) / 2.0
    lo, hi = np.quantile(ok, [alpha, 1.0 - alpha])
    return [float(lo), float(hi)]


def _used_groups(sums: PairedSums, hands: tuple[str, ...]) -> np.ndarray:
    """``(G,)`` bool: groups with at least one common joint of ``hands``."""
    used = np.zeros(len(sums.groups), dtype=bool)
    for hand in hands:
        used |= sums.num_joints[hand] > 0
    return used


def _delta_of_groups(sums: PairedSums, hands: tuple[str, ...], idx: np.ndarray) -> np.ndarray:
    """Mean over ``hands`` of ΔADE on the groups ``idx (..., n)`` (indices, repeats allowed)."""
    per_hand = []
    for hand in hands:
        joints = sums.num_joints[hand][idx].sum(-1)
        per_hand.append(
            pooled_ade(sums.error_sum_b_mm[hand][idx].sum(-1), joints)
            - pooled_ade(sums.error_sum_a_mm[hand][idx].sum(-1), joints)
        )
    return nanmean_rows(per_hand)


def _generator_keyword(func: Any, generator: np.random.Generator) -> dict[str, Any]:
    """``{"rng": generator}`` for a scipy function that takes ``rng`` (scipy 1.15 on), else
    ``{"random_state": generator}`` (its name before; the kit's floor is scipy 1.13). Both use
    the Generator as given, so the draws are the same."""
    name = "rng" if "rng" in inspect.signature(func).parameters else "random_state"
    return {name: generator}


def bca_interval(
    sums: PairedSums, hands: tuple[str, ...], n_boot: int, seed: int
) -> list[float] | None:
    """The BCa interval (``scipy.stats.bootstrap``, paired over groups) of the mean over ``hands``
    of ΔADE, each resample's ADE the pooled formula on its groups' (error sum, joint count).

    Degenerate resamples (every draw the same value, e.g. ``compare A A``): ``[Δ, Δ]``.
    Fewer than two groups with joints: None (no interval over groups exists)."""
    from scipy import stats

    groups = np.flatnonzero(_used_groups(sums, hands))  # a group without joints adds nothing
    if len(groups) < 2:
        return None
    point = float(_delta_of_groups(sums, hands, groups))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy warns on a degenerate distribution
        res = stats.bootstrap(
            (groups,),
            lambda idx, axis=-1: _delta_of_groups(
                sums, hands, np.moveaxis(idx, axis, -1).astype(np.int64)
            ),
            n_resamples=n_boot,
            confidence_level=CI_LEVEL,
            method="BCa",
            vectorized=True,
            **_generator_keyword(stats.bootstrap, np.random.default_rng(seed)),
        )
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    dist = res.bootstrap_distribution[np.isfinite(res.bootstrap_distribution)]
    if dist.size == 0 or np.ptp(dist) == 0.0 or not (np.isfinite(lo) and np.isfinite(hi)):
        if dist.size and np.ptp(dist) > 0.0:  # BCa undefined on a non-degenerate distribution
            ci = percentile_interval(dist)
            assert ci is not None
            return ci
        return [point, point]
    return [lo, hi]


def _flip_signs(num_groups: int, seed: int) -> tuple[np.ndarray, bool]:
    """``(F, G)`` signs ±1: all ``2^G`` flips up to :data:`EXACT_FLIPS_MAX_GROUPS` groups (exact),
    else :data:`SAMPLED_FLIPS` random flips with ``seed``."""
    if num_groups <= EXACT_FLIPS_MAX_GROUPS:
        codes = np.arange(2**num_groups, dtype=np.int64)[:, None]
        bits = (codes >> np.arange(num_groups, dtype=np.int64)[None, :]) & 1
        return 1.0 - 2.0 * bits.astype(np.float64), True
    rng = np.random.default_rng(seed)
    return rng.choice(np.array([-1.0, 1.0]), size=(SAMPLED_FLIPS, num_groups)), False


def sign_flip_p_value(
    sums: PairedSums, hands: tuple[str, ...], seed: int
) -> tuple[float | None, int, bool]:
    """Two-sided sign-flip permutation test of ΔADE over groups: ``(p, flips, exact)``.

    Under the null A and B are exchangeable within each group, so each group's A and B sums
    may swap. The joint counts of a group are the same for A and B (the common targets), so
    a swap flips the sign of the group's term ``w_g = mean over hands of (sum_B − sum_A) /
    (hand's joints)``, and the statistic is ``T(s) = Σ_g s_g w_g``; ``p`` is the share of the
    flips with ``|T(s)| ≥ |T(1)|`` (exact: all ``2^G``, the identity among them; sampled:
    ``(1 + count) / (1 + flips)``)."""
    terms = []
    for hand in hands:
        total = sums.num_joints[hand].sum()
        if total > 0:
            terms.append((sums.error_sum_b_mm[hand] - sums.error_sum_a_mm[hand]) / total)
    if not terms:
        return None, 0, True
    w = np.mean(terms, axis=0)[_used_groups(sums, hands)]
    signs, exact = _flip_signs(len(w), seed)
    observed = abs(float(w.sum()))
    stats_ = np.abs(signs @ w)
    # Ties within rounding count as at least as extreme (compare A A: every flip gives 0).
    extreme = int((stats_ >= observed - 1e-9 * max(observed, 1.0)).sum())
    flips = int(signs.shape[0])
    p = extreme / flips if exact else (1 + extreme) / (1 + flips)
    return float(min(p, 1.0)), flips, exact
