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

from typing import Any

import numpy as np
from pymoo.operators.selection.tournament import TournamentSelection


def binary_tournament(pop: Any, P: np.ndarray, algorithm: Any, **kwargs: Any) -> np.ndarray:
    """The winners of the tournaments `P` (rows of two indices into `pop`), as pymoo's function."""
    n_tournaments, n_parents = P.shape
    if n_parents != 2:
        raise ValueError("Only implemented for binary tournament!")
    tournament_type = algorithm.tournament_type
    if tournament_type not in ("comp_by_dom_and_crowding", "comp_by_rank_and_crowding"):
        raise Exception("Unknown tournament type.")
    random_state = algorithm.random_state
    used, where = np.unique(P, return_inverse=True)
    where = where.reshape(P.shape)
    inds = [pop[k] for k in used]
    cv = np.array([ind.CV[0] for ind in inds])[where]
    F = np.array([ind.F for ind in inds])
    pairs = [ind.get("rank", "crowding") for ind in inds]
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
            rank = np.array([pairs[k][0] for k in range(len(inds))], dtype=float)
            a_wins, b_wins = rank[fa] < rank[fb], rank[fa] > rank[fb]
        S[feasible[a_wins]] = a[feasible[a_wins]]
        S[feasible[b_wins]] = b[feasible[b_wins]]
        open_ = feasible[~a_wins & ~b_wins]  # by crowding distance, larger is better, ties drawn
        if len(open_):
            crowd = np.array([pairs[k][1] for k in range(len(inds))], dtype=float)
            ca, cb = crowd[where[open_, 0]], crowd[where[open_, 1]]
            S[open_[ca > cb]] = a[open_[ca > cb]]
            S[open_[ca < cb]] = b[open_[ca < cb]]
            tie[open_[~(ca > cb) & ~(ca < cb)]] = True
    for i in np.flatnonzero(tie):  # pymoo's draws, in its order
        S[i] = random_state.choice([a[i], b[i]])
    return S[:, None].astype(int, copy=False)


def tournament_selection() -> TournamentSelection:
    """NSGA-II's default selection with the array form of its binary tournament."""
    return TournamentSelection(func_comp=binary_tournament)
