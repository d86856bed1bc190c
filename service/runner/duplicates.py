"""pymoo's duplicate elimination, with the same answers at a fraction of the cost for big genomes.

NSGA-II (pymoo 0.6.2) drops offspring within Euclidean distance `epsilon` (1e-16) of another
offspring or of a population member, and repeats mating until it has enough. With the thesis's
low crossover/mutation probabilities many offspring are copies of a parent, so at population 1000
mating runs ≈ 14 rounds per generation, each computing full distance matrices: for 2407-gene
genomes that is ≈ 10 s of coordinator time per generation (`benchmarks/cluster_scale.py`).

Same decision, fewer distances: if ‖a − b‖ ≤ ε then |Σa − Σb| ≤ √n·ε, and the computed row sums
are within n·u·Σ|x| of the exact ones (u: unit roundoff). So only pairs whose row sums are within
that window (found by sorting) can be duplicates, and exactly those pairs get the distance pymoo
computes (`scipy cdist`, pair by pair) and the same `<= epsilon` test. A row is flagged exactly when
pymoo's full matrix would flag it (tests compare both on exact, near and far duplicates, and whole
runs bit for bit).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymoo.core.duplicate import DefaultDuplicateElimination, default_attr
from pymoo.util.misc import cdist

_U = np.finfo(np.float64).eps / 2  # unit roundoff


@dataclass(frozen=True)
class _Rows:
    """What `_do` derives from one side's genomes: the genomes, whether all are finite, the row sums,
    the row sums of magnitudes and their largest, and the rows in order of their sums."""

    Y: np.ndarray
    finite: bool
    sums: np.ndarray
    scale: float
    order: np.ndarray
    sorted_sums: np.ndarray
    abs_sums: np.ndarray | None = None

    @classmethod
    def of(cls, Y: np.ndarray) -> _Rows:
        finite = bool(Y.ndim == 2 and np.isfinite(Y).all())
        sums = Y.sum(axis=1) if finite else np.zeros(0)
        abs_sums = np.abs(Y).sum(axis=1) if finite else None
        return cls._sorted(Y, finite, sums, abs_sums)

    @classmethod
    def _sorted(cls, Y: np.ndarray, finite: bool, sums: np.ndarray, abs_sums: np.ndarray | None) -> _Rows:
        order = np.argsort(sums, kind="stable")
        scale = float(abs_sums.max(initial=0.0)) if abs_sums is not None else 0.0
        return cls(Y, finite, sums, scale, order, sums[order], abs_sums)

    def take(self, keep: np.ndarray) -> _Rows:
        """The rows `keep` (a mask), as `of` would derive them, without summing them again: a row's
        sums are the same numbers whatever rows are beside it."""
        if not self.finite or self.abs_sums is None:
            return _Rows.of(self.Y[keep])
        return _Rows._sorted(self.Y[keep], True, self.sums[keep], self.abs_sums[keep])

    def extended(self, other: _Rows, Y: np.ndarray) -> _Rows:
        """These rows followed by `other`'s, whose genomes together are `Y`."""
        if not (self.finite and other.finite) or self.abs_sums is None or other.abs_sums is None:
            return _Rows.of(Y)
        return _Rows._sorted(Y, True, np.concatenate([self.sums, other.sums]),
                             np.concatenate([self.abs_sums, other.abs_sums]))


class SortedDuplicateElimination(DefaultDuplicateElimination):
    """`DefaultDuplicateElimination` that computes distances only for possible duplicates.

    Mating compares every round's offspring with the same population (pymoo's `Mating.do` passes its
    `pop` each round, ≈ 14 times per generation at population 1000): what `_do` derives from that
    population is kept while the population object and its individuals' genome arrays are the same
    objects (pymoo never changes a genome array in place), so it is derived once per generation."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        # the two sides compared last (the population and the offspring so far, alternately)
        self._kept: list[tuple[weakref.ref[Any], list[Any], _Rows]] = []

    def _genomes(self, pop: Any) -> np.ndarray:
        """`self.func(pop)`; for pymoo's own attribute read directly: `Population.get("X")` is the
        array of the individuals' `X` (the same objects), through a generic per-key lookup each."""
        if self.func is default_attr:
            return np.asarray(np.array([ind.X for ind in pop]), dtype=np.float64)
        return np.asarray(self.func(pop), dtype=np.float64)

    def _rows_of(self, other: Any) -> _Rows:
        if self.func is not default_attr:  # only pymoo's own attribute is known to be the genomes
            return _Rows.of(self._genomes(other))
        arrays = [ind.X for ind in other]
        for k, (ref, kept_arrays, rows) in enumerate(self._kept):
            if (ref() is other and len(kept_arrays) == len(arrays)
                    and all(a is b for a, b in zip(kept_arrays, arrays, strict=True))):
                self._kept.append(self._kept.pop(k))
                return rows
        rows = _Rows.of(np.asarray(np.array(arrays), dtype=np.float64))
        self._kept = [*self._kept[-1:], (weakref.ref(other), arrays, rows)]
        return rows

    def _do(self, pop: Any, other: Any, is_duplicate: np.ndarray) -> np.ndarray:
        X = self._genomes(pop)
        theirs = None if other is None else self._rows_of(other)
        if X.ndim != 2 or (theirs is not None and theirs.Y.ndim != 2):
            return super()._do(pop, other, is_duplicate)  # not a matrix of genomes: pymoo's own rule
        return self.flag(_Rows.of(X), theirs, is_duplicate)

    def flag(self, mine: _Rows, theirs: _Rows | None, is_duplicate: np.ndarray) -> np.ndarray:
        """`_do` on genomes: flag the rows of `mine` within `epsilon` of a row of `theirs` (None: of an
        earlier row of `mine`), by pymoo's rule, NaN and infinite genomes included."""
        to_itself = theirs is None
        theirs = mine if theirs is None else theirs
        X, Y = mine.Y, theirs.Y
        if not (mine.finite and theirs.finite):  # pymoo's own rule, on the whole matrix
            D = cdist(X, Y)
            if to_itself:
                D[np.triu_indices(len(X))] = np.inf
            D[np.isnan(D)] = np.inf
            is_duplicate[np.any(D <= self.epsilon, axis=1)] = True
            return is_duplicate
        n = X.shape[1]
        sx = mine.sums
        scale = max(mine.scale, theirs.scale)
        window = np.sqrt(n) * self.epsilon * 1.01 + 8.0 * n * _U * scale + 1e-300
        order = theirs.order
        sorted_sy = theirs.sorted_sums
        lo = np.searchsorted(sorted_sy, sx - window, side="left")
        hi = np.searchsorted(sorted_sy, sx + window, side="right")
        count = hi - lo
        rows = np.flatnonzero(count > (1 if to_itself else 0))
        if count[rows].sum() > 16 * len(X) + 4096:  # rows sharing their sums by the hundred: row by row
            for i in rows:
                self._check(X, Y, int(i), order[lo[i] : hi[i]], to_itself, is_duplicate)
            return is_duplicate

        # every (row, candidate) pair at once; pymoo compares a row with the rows before it only
        count = count[rows]
        pair_row = np.repeat(rows, count)
        first = np.repeat(lo[rows] - (np.cumsum(count) - count), count)
        pair_cand = order[first + np.arange(len(pair_row))]
        if to_itself:
            keep = pair_cand < pair_row
            pair_row, pair_cand = pair_row[keep], pair_cand[keep]
        # a candidate equal to the row in every gene is at distance 0 (finite rows, so exactly 0):
        # a duplicate by pymoo's test without computing it; only the other candidates need cdist
        equal = np.all(X[pair_row] == Y[pair_cand], axis=1)
        is_duplicate[pair_row[equal]] = True
        rest = ~equal & ~is_duplicate[pair_row]
        pair_row, pair_cand = pair_row[rest], pair_cand[rest]  # still in order of rows
        starts = np.flatnonzero(np.r_[True, pair_row[1:] != pair_row[:-1]])[: len(pair_row)]
        for a, b in zip(starts, [*starts[1:], len(pair_row)][: len(starts)], strict=True):
            self._check(X, Y, int(pair_row[a]), pair_cand[a:b], False, is_duplicate)
        return is_duplicate

    def _check(self, X: np.ndarray, Y: np.ndarray, i: int, cand: np.ndarray, earlier_only: bool,
               is_duplicate: np.ndarray) -> None:
        """pymoo's test of row `i` against its candidates: the distance, NaN as infinite, `<= epsilon`."""
        if earlier_only:
            cand = cand[cand < i]  # pymoo compares a row with the rows before it only
        if len(cand):
            d = cdist(X[i : i + 1], Y[cand])
            d[np.isnan(d)] = np.inf
            if np.any(d <= self.epsilon):
                is_duplicate[i] = True
