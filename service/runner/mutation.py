"""pymoo's polynomial mutation, with the same offspring and the same random draws, computed only for
the offspring that keep it.

pymoo 0.6.2's `Mutation.do` runs `mut_pm` on every offspring and then draws which of them keep the
result (probability `prob`, the thesis's 0.1). `mut_pm` itself works on the whole (offspring x genes)
matrix several times over (a copy, the bounds repeated per offspring twice, masks, a clip), though
with pymoo's per-gene probability 1/n_var about one gene per offspring mutates: for 2407-gene genomes
that matrix work, repeated for every mating round, was a large part of the coordinator's ask. Here
the random numbers are drawn exactly as pymoo draws them (the same calls, the same sizes, in the same
order, so the generator ends in the same state) and the arithmetic is pymoo's, elementwise, on the
mutated genes of the offspring that keep it; everything else is the offspring unchanged, as pymoo
leaves it (`tests/service/test_runner_mating.py` compares both, generator state included).
"""

from __future__ import annotations

import numpy as np

from service.runner.crossover import nonzero_2d


def mutate_kept(X: np.ndarray, xl: np.ndarray, xu: np.ndarray, eta: np.ndarray, prob_var: np.ndarray,
                prob: np.ndarray, random_state: np.random.Generator, overwrite: bool = False,
                in_bounds: bool = False, changed: np.ndarray | None = None) -> np.ndarray:
    """`Mutation.do` with `PolynomialMutation._do` (`at_least_once=False`) on genomes `X` (n, n_var):
    `eta`, `prob_var` and `prob` per offspring as pymoo's `get` gives them. Returns the new genomes,
    with `overwrite` in `X` itself (a float64 array the caller has no other use for). `in_bounds`:
    the caller knows no gene of `X` is below `xl` or above `xu` (the clamp's own tests), so pymoo's
    clamp of the mutated rows leaves them as they are after the mutated genes' own clamp. `changed`
    (one flag per genome), if given, is set where a genome may have changed: those with a mutated
    gene (`in_bounds`) or all that keep the mutation (otherwise)."""
    n, n_var = X.shape
    mut = random_state.random((n, n_var)) < (np.ones(n) * prob_var)[:, None]  # `mut_binomial`
    fixed = xl == xu
    if fixed.any():
        mut[:, fixed] = False
    counts = mut.sum(axis=1)
    rand_all = random_state.random(int(counts.sum()))  # one per mutated gene of every offspring
    chosen = random_state.random(size=n) <= prob  # which offspring keep the mutation
    out = X if overwrite and X.dtype == np.float64 else np.array(X, dtype=np.float64)
    rows_kept = np.flatnonzero(chosen)
    if len(rows_kept) == 0:
        return out
    local, cols = nonzero_2d(mut[rows_kept])  # row-major, as pymoo's `X[mut]`
    rows = rows_kept[local]
    if changed is not None:  # without `in_bounds` the clamp of whole rows may change any kept one
        changed[rows if in_bounds else rows_kept] = True
    k_counts = counts[rows_kept]
    starts = (np.cumsum(counts) - counts)[rows]
    within = np.arange(len(rows)) - np.repeat(np.cumsum(k_counts) - k_counts, k_counts)
    rand = rand_all[starts + within]

    flat = rows * n_var + cols if in_bounds and out.flags.c_contiguous else None
    x = out[rows, cols] if flat is None else out.reshape(-1).take(flat)
    _xl, _xu = xl[cols], xu[cols]
    eta_s = eta[rows]
    delta1 = (x - _xl) / (_xu - _xl)
    delta2 = (_xu - x) / (_xu - _xl)
    mut_pow = 1.0 / (eta_s + 1.0)
    mask = rand <= 0.5
    mask_not = np.logical_not(mask)
    deltaq = np.zeros(x.shape)
    with np.errstate(invalid="ignore"):
        xy = 1.0 - delta1
        val = 2.0 * rand + (1.0 - 2.0 * rand) * (np.power(xy, (eta_s + 1.0)))
        d = np.power(val, mut_pow) - 1.0
        deltaq[mask] = d[mask]
        xy = 1.0 - delta2
        val = 2.0 * (1.0 - rand) + 2.0 * (rand - 0.5) * (np.power(xy, (eta_s + 1.0)))
        d = 1.0 - (np.power(val, mut_pow))
        deltaq[mask_not] = d[mask_not]
    y = x + deltaq * (_xu - _xl)
    y[y < _xl] = _xl[y < _xl]
    y[y > _xu] = _xu[y > _xu]
    if flat is not None:
        out.reshape(-1)[flat] = y
        return out
    kept = out[rows_kept]
    kept[local, cols] = y
    kept = np.where(kept < xl, xl, kept)  # `set_to_bounds_if_outside`, on the offspring that keep it
    kept = np.where(kept > xu, xu, kept)
    out[rows_kept] = kept
    return out
