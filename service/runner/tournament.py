"""NSGA-II's binary tournament (pymoo 0.6.2, `nsga2.binary_tournament`) decided for all tournaments
at once, with pymoo's answers and pymoo's random draws.

pymoo decides tournament by tournament in a Python loop, reading four attributes of both individuals
each time: at population 1000 with the thesis's low crossover and mutation probabilities mating runs
≈ 15 rounds per generation, ≈ 5000 tournaments, a sixth of the coordinator's `ask`. The decisions are
comparisons of numbers, so they are taken here on arrays; the only random draws are pymoo's
`random_state.choice([a, b])` for a tie, at most one per tournament, and those are made one by one
for the tied tournaments in tournament order, exactly as the loop makes them (so the generator ends
in the same state). `tests/service/test_runner_tournament.py` compares both on populations with
ties, infeasible individuals and infinite crowding distances, generator state included.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymoo.operators.selection.tournament import TournamentSelection


@dataclass(frozen=True)
class _Columns:
    """What the tournaments read of a population: violation, objectives, rank and crowding."""

    cv: np.ndarray
    F: np.ndarray
    rank: np.ndarray
    crowding: np.ndarray

    @classmethod
    def of(cls, pop: Any) -> _Columns:
        inds = list(pop)
        pairs = [ind.get("rank", "crowding") for ind in inds]
        rank = np.array([np.nan if r is None else r for r, _ in pairs], dtype=float)
        crowding = np.array([np.nan if c is None else c for _, c in pairs], dtype=float)
        return cls(np.array([ind.CV[0] for ind in inds]), np.array([ind.F for ind in inds]), rank, crowding)


class ArrayTournament:
    """`binary_tournament` with the population's columns read once per generation: mating runs its
    rounds on the same population object while the algorithm's iteration stays the same (survival
    gives every generation a new population object, and sets rank and crowding before the next)."""

    def __init__(self) -> None:
        self._kept: tuple[weakref.ref[Any], int, int, _Columns] | None = None

    def __call__(self, pop: Any, P: np.ndarray, algorithm: Any, **kwargs: Any) -> np.ndarray:
        kept, key = self._kept, (int(getattr(algorithm, "n_iter", -1) or -1), len(pop))
        if kept is not None and kept[0]() is pop and kept[1:3] == key:
            columns = kept[3]
        else:
            columns = _Columns.of(pop)
            self._kept = (weakref.ref(pop), *key, columns)
        return binary_tournament(pop, P, algorithm, columns=columns)


def binary_tournament(pop: Any, P: np.ndarray, algorithm: Any, columns: _Columns | None = None,
                      **kwargs: Any) -> np.ndarray:
    """The winners of the tournaments `P` (rows of two indices into `pop`), as pymoo's function."""
    n_tournaments, n_parents = P.shape
    if n_parents != 2:
        raise ValueError("Only implemented for binary tournament!")
    tournament_type = algorithm.tournament_type
    if tournament_type not in ("comp_by_dom_and_crowding", "comp_by_rank_and_crowding"):
        raise Exception("Unknown tournament type.")
    random_state = algorithm.random_state
    col = columns if columns is not None else _Columns.of(pop)
    where = P
    cv, F = col.cv[P], col.F
    a, b = P[:, 0], P[:, 1]
    S = np.full(n_tournaments, np.nan)
    tie = np.zeros(n_tournaments, dtype=bool)

    infeasible = (cv[:, 0] > 0.0) | (cv[:, 1] > 0.0)  # by violation, smaller is better, ties drawn
    lt, gt = cv[:, 0] < cv[:, 1], cv[:, 0] > cv[:, 1]
    S[infeasible & lt] = a[infeasible & lt]
    S[infeasible & gt] = b[infeasible & gt]
    tie |= infeasible & ~lt & ~gt

    feasible = np.flatnonzero(~infeasible)
    if len(feasible):
        fa, fb = where[feasible, 0], where[feasible, 1]
        if tournament_type == "comp_by_dom_and_crowding":
            a_less = np.any(F[fa] < F[fb], axis=1)
            b_less = np.any(F[fb] < F[fa], axis=1)
            a_wins, b_wins = a_less & ~b_less, b_less & ~a_less  # `Dominator.get_relation` 1 / -1
        else:
            rank = col.rank
            a_wins, b_wins = rank[fa] < rank[fb], rank[fa] > rank[fb]
        S[feasible[a_wins]] = a[feasible[a_wins]]
        S[feasible[b_wins]] = b[feasible[b_wins]]
        open_ = feasible[~a_wins & ~b_wins]  # by crowding distance, larger is better, ties drawn
        if len(open_):
            crowd = col.crowding
            ca, cb = crowd[where[open_, 0]], crowd[where[open_, 1]]
            S[open_[ca > cb]] = a[open_[ca > cb]]
            S[open_[ca < cb]] = b[open_[ca < cb]]
            tie[open_[~(ca > cb) & ~(ca < cb)]] = True
    for i in np.flatnonzero(tie):  # pymoo's draws, in its order
        S[i] = random_state.choice([a[i], b[i]])
    return S[:, None].astype(int, copy=False)


def tournament_selection() -> TournamentSelection:
    """NSGA-II's default selection with the array form of its binary tournament."""
    return TournamentSelection(func_comp=ArrayTournament())
