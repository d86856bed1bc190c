"""pymoo's SBX crossover, with the same offspring and the same random draws, computed only for the
matings that keep their children.

pymoo 0.6.2's `Crossover.do` draws which matings cross (probability `prob`, the thesis's 0.3), then
runs SBX on *every* mating and keeps the children of the crossing ones ("we can not prefilter for
cross first"). Its cost is elementwise in (matings x genes): for 2407-gene genomes at population
1000, with mating repeated until duplicate elimination has enough offspring (≈ 14 rounds), SBX was
the largest part of `ask` (`benchmarks/cluster_scale.py --genes 2407 --profile`). Here the random
numbers are drawn exactly as pymoo draws them (the same calls, the same sizes, in the same order, so
the generator ends in the same state), and the arithmetic of the children is pymoo's, elementwise,
on the genes of the crossing matings only: elementwise numpy operations give each element the same
value whatever else the array holds, so every kept child is pymoo's bit for bit
(`tests/service/test_runner_crossover.py` compares offspring and generator states over whole runs).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pymoo.core.population import Population
from pymoo.core.variable import get
from pymoo.operators.crossover.sbx import SBX
from pymoo.util import default_random_state


def cross_sbx_kept(
    X: np.ndarray, xl: np.ndarray, xu: np.ndarray, eta: np.ndarray, prob_var: np.ndarray, prob_bin: np.ndarray,
    kept: np.ndarray, random_state: np.random.Generator, eps: float = 1.0e-14, overwrite: bool = False,
    in_bounds: bool = False, changed: np.ndarray | None = None,
) -> np.ndarray:
    """`pymoo.operators.crossover.sbx.cross_sbx` for the matings `kept`; the same draws from
    `random_state`. Only the kept matings' rows of the result are set (the caller reads no other);
    with `overwrite` they are written into `X` itself, which is returned: the other matings' rows
    are then their parents, which is what `Crossover.do` makes of them. `in_bounds`: the caller
    knows no gene of `X` is below `xl` or above `xu` (the clamp's own tests), so pymoo's clamp of
    whole child rows can only change the crossed genes, and only those are clamped. `changed` (one
    flag per mating), if given, is set where the children may differ from their parents: the kept
    matings with a crossed gene (`in_bounds`) or all kept matings (otherwise)."""
    _, n_matings, n_var = X.shape
    cross = random_state.random((n_matings, n_var)) < prob_var
    same = np.subtract(X[0], X[1])
    np.abs(same, out=same)
    cross &= ~(same <= eps)  # as pymoo's `cross[abs(..) <= eps] = False`, NaN included
    del same
    fixed = xl == xu
    if fixed.any():
        cross[:, fixed] = False
    counts = cross.sum(axis=1)  # crossed genes per mating
    n_cross = int(counts.sum())
    rand_all = random_state.random(n_cross)  # pymoo draws one per crossed gene of every mating
    swap_all = random_state.random(n_cross)  # and then another, for the swap of the two children
    kept_rows = np.flatnonzero(kept)
    local, cols = nonzero_2d(cross[kept_rows])  # the kept matings' crossed genes, row-major as pymoo's
    rows = kept_rows[local]
    k_counts = counts[kept_rows]
    if changed is not None:  # without `in_bounds` the clamp of whole rows may change any kept mating
        changed[kept_rows[k_counts > 0] if in_bounds else kept_rows] = True
    # where each of them is among all crossed genes (pymoo's order): its mating's first, plus its rank
    at = (np.cumsum(counts) - counts)[rows] + np.arange(len(rows)) - np.repeat(np.cumsum(k_counts) - k_counts, k_counts)
    Xc = np.ascontiguousarray(X)
    flat = rows * n_var + cols  # the genes' places in one parent's (mating x gene) block
    p1, p2 = Xc[0].reshape(-1).take(flat), Xc[1].reshape(-1).take(flat)
    _xl, _xu = xl.take(cols), xu.take(cols)  # pymoo: the bounds repeated per mating, then masked
    child1, child2 = np.empty_like(p1), np.empty_like(p1)
    with np.errstate(all="ignore"):  # what pymoo computes and throws away warns there, not here
        _sbx_children(p1, p2, _xl, _xu, rand_all.take(at),
                      swap_all.take(at) < prob_bin[:, 0].take(rows), eta[:, 0].take(rows), child1, child2)
    if in_bounds:
        for child in (child1, child2):  # `repair_clamp` on the only genes it can change
            np.copyto(child, _xl, where=child < _xl)
            np.copyto(child, _xu, where=child > _xu)
        Q = Xc if overwrite or Xc is not X else np.array(Xc)  # Xc is then X itself or already a copy
        Q[0].reshape(-1)[flat] = child1
        Q[1].reshape(-1)[flat] = child2
        if overwrite and Q is not X:
            X[...] = Q
            return X
        return Q
    Qk = Xc[:, kept_rows]  # a copy (fancy indexing)
    Qk[0, local, cols] = child1
    Qk[1, local, cols] = child2
    np.copyto(Qk, xl, where=Qk < xl)  # `repair_clamp`: np.where(Q < xl, xl, Q), elementwise, in place
    np.copyto(Qk, xu, where=Qk > xu)
    Q = X if overwrite else np.empty_like(X)
    Q[:, kept_rows] = Qk
    return Q


def nonzero_2d(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`np.nonzero` of a 2-d mask (the same indices, row-major), through the flat indices: numpy's
    2-d nonzero took 4 ms for a 500 x 2407 mask of crossed genes, this 0.5 ms."""
    flat = np.flatnonzero(mask)
    rows = flat // mask.shape[1]
    return rows, flat - rows * mask.shape[1]


def _sbx_children(p1: np.ndarray, p2: np.ndarray, xl: np.ndarray, xu: np.ndarray, rand: np.ndarray,
                  swap: np.ndarray, eta: np.ndarray, out1: np.ndarray, out2: np.ndarray) -> None:
    """pymoo's SBX arithmetic on the crossed genes given flat (parents, bounds, draws, `eta`), into
    `out1`/`out2`: its operations in its order, each once, in place where it can be (every element
    gets pymoo's value; the temporaries of a 2407-gene ask are what this saves)."""
    sm = p1 < p2
    y1, y2 = np.where(sm, p1, p2), np.where(sm, p2, p1)
    # exponents per gene, as pymoo's: numpy takes a scalar (or stride-0) exponent of 2, 0.5 or -1 to
    # square, sqrt or reciprocal, whose last bits differ from pow's (eta 0 or 1 would hit them)
    neg, root = -(eta + 1.0), 1.0 / (eta + 1.0)
    delta = np.subtract(y2, y1)
    s = np.add(y1, y2)
    bq = np.empty_like(delta)
    beta = np.subtract(y1, xl)  # 1.0 + (2.0 * (y1 - xl) / delta)
    beta *= 2.0
    beta /= delta
    beta += 1.0
    _betaq(beta, rand, neg, root, bq)
    bq *= delta
    c1 = np.subtract(s, bq)  # 0.5 * ((y1 + y2) - betaq * delta)
    c1 *= 0.5
    beta = np.subtract(xu, y2, out=beta)  # 1.0 + (2.0 * (xu - y2) / delta)
    beta *= 2.0
    beta /= delta
    beta += 1.0
    _betaq(beta, rand, neg, root, bq)
    bq *= delta
    c2 = np.add(s, bq, out=s)  # 0.5 * ((y1 + y2) + betaq * delta)
    c2 *= 0.5
    # pymoo: child1, child2 = where(sm, c1, c2), where(sm, c2, c1), then swapped where b = (swap <
    # prob_bin) xor (p1 > p2): so the first child is c1 exactly where sm differs from b
    first = sm != (swap ^ (p1 > p2))
    np.copyto(out1, c2)
    np.copyto(out1, c1, where=first)
    np.copyto(out2, c1)
    np.copyto(out2, c2, where=first)


def _betaq(beta: np.ndarray, rand: np.ndarray, neg: np.ndarray, root: np.ndarray, out: np.ndarray) -> np.ndarray:
    """pymoo's `calc_betaq` into `out` (spends `beta`): both branches' powers computed only where
    pymoo keeps them (`where=`), the genes of neither (NaN) left 0 as pymoo leaves them."""
    alpha = np.power(beta, neg, out=beta)
    np.subtract(2.0, alpha, out=alpha)  # 2.0 - beta ** -(eta + 1)
    inv = np.divide(1.0, alpha)
    mask, mask_not = rand <= inv, rand > inv
    ra = np.multiply(rand, alpha, out=inv)
    out.fill(0.0)
    np.power(ra, root, out=out, where=mask)
    np.subtract(2.0, ra, out=ra)
    np.divide(1.0, ra, out=ra)
    np.power(ra, root, out=out, where=mask_not)
    return out


class KeptSBX(SBX):  # type: ignore[misc]  # pymoo has no type hints
    """`SBX` whose children are computed only for the matings that keep them (module docstring)."""

    @default_random_state  # type: ignore[untyped-decorator]
    def do(self, problem: Any, pop: Any, parents: Any = None, *args: Any, random_state: Any = None,
           **kwargs: Any) -> Population:
        """`pymoo.core.crossover.Crossover.do`, statement for statement, handing `cross` to `_do`."""
        if parents is not None:
            pop = [pop[mating] for mating in parents]
        X = np.swapaxes(np.array([[parent.get("X") for parent in mating] for mating in pop]), 0, 1)
        return Population.new("X", self.cross(problem, X, *args, random_state=random_state, **kwargs))

    def cross(self, problem: Any, X: np.ndarray, *args: Any, random_state: Any, overwrite: bool = False,
              in_bounds: bool = False, changed: np.ndarray | None = None, **kwargs: Any) -> np.ndarray:
        """The rest of `Crossover.do` on the parents' genomes `X` (parent, mating, gene): the offspring
        genomes, in `Population.new`'s row order (all first children, then all second children).
        `overwrite`: `X` is the caller's to spend; the children are then made in it. `in_bounds`: no
        gene of `X` is outside the problem's bounds (`cross_sbx_kept`). `changed` (one flag per
        mating): set where the children may differ from the parents, i.e. everywhere unless they are
        made in `X`, where only the matings `cross_sbx_kept` says changed are."""
        n_parents, n_offsprings = self.n_parents, self.n_offsprings
        n_matings = X.shape[1]
        if self.vtype is not None:
            X = X.astype(self.vtype)
        prob = get(self.prob, size=n_matings)
        cross = random_state.random(n_matings) < prob
        if n_offsprings == n_parents and overwrite and X.dtype == np.float64 and X.flags.c_contiguous:
            # a mating that does not cross has its parents as children (no draws): the crossing ones'
            # children are written over their parents, in the caller's array
            if np.any(cross):
                self._do(problem, X, *args, random_state=random_state, kept=cross, overwrite=True,
                         in_bounds=in_bounds, changed=changed, **kwargs)
            return X.reshape(-1, X.shape[-1])
        if changed is not None:
            changed[:] = True
        Xp = np.empty(shape=(n_offsprings, n_matings, problem.n_var), dtype=X.dtype)
        if np.any(cross):
            Q = self._do(problem, X, *args, random_state=random_state, kept=cross, in_bounds=in_bounds, **kwargs)
            Xp[:, cross] = Q[:, cross]
        if n_offsprings == n_parents:  # a mating that does not cross has its parents as children: no draws
            Xp[:, ~cross] = X[:, ~cross]
        else:
            for k in np.flatnonzero(~cross):
                if n_offsprings < n_parents:
                    s: Any = random_state.choice(np.arange(self.n_parents), size=n_offsprings, replace=False)
                else:
                    s = []
                    while len(s) < n_offsprings:
                        s.extend(random_state.permutation(n_parents))
                    s = s[:n_offsprings]
                Xp[:, k] = np.copy(X[s, k])
        return Xp.reshape(-1, X.shape[-1])

    def _do(self, problem: Any, X: np.ndarray, *args: Any, random_state: Any = None, kept: Any = None,
            overwrite: bool = False, in_bounds: bool = False, changed: np.ndarray | None = None,
            **kwargs: Any) -> np.ndarray:
        """`SimulatedBinaryCrossover._do` with `cross_sbx_kept` (all matings kept when none given)."""
        _, n_matings, _ = X.shape
        eta, prob_var, prob_exch, prob_bin = get(self.eta, self.prob_var, self.prob_exch, self.prob_bin,
                                                 size=(n_matings, 1))
        rand = random_state.random((len(prob_bin), 1))
        prob_bin[rand > prob_exch] = 0.0
        kept = np.ones(n_matings, dtype=bool) if kept is None else np.asarray(kept, dtype=bool)
        Q = cross_sbx_kept(X.astype(float, copy=False), problem.xl, problem.xu, eta, prob_var, prob_bin, kept,
                           random_state, overwrite=overwrite and self.n_offsprings == 2, in_bounds=in_bounds,
                           changed=changed)
        if self.n_offsprings == 1:
            rand = random_state.random(size=n_matings) < 0.5
            Q[0, rand] = Q[1, rand]
            Q = Q[[0]]
        return Q
