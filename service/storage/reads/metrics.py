"""Some named metrics of many evaluations, extracted by the database instead of decoding each whole
metrics document in Python.

A cpg-gru rollout's metrics hold a 2 kB speed trace: decoding 1000 of them took ≈ 100 ms per
members-table request, for the four numbers the table shows. Here the database hands back only
the JSON text of each asked value (SQLite: `metrics -> '$."key"'`; PostgreSQL: `json_each` of the
`json` column, which parses each document once and returns every value's original text, gathered
by `json_agg` into one text), and Python decodes all of those small texts with one `json.loads`.

What comes out is exactly `pick_metrics(decoded metrics, keys)`, the Python definition: a missing
key is left out, a JSON null is None, nested values and numbers are decoded from the stored text
itself (never re-rendered by the database: PostgreSQL's `json`, unlike `jsonb`, keeps the text, so
`1.0` stays a float and `-0.0` keeps its sign), in the order the keys were asked. Documents the
database cannot treat as a JSON object (SQL NULL, a JSON null or array, and on SQLite text with
NaN or Infinity, which Python's json writes but SQLite's JSON parser rejects) are read whole and
go through `pick_metrics`, so they answer as before too.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from typing import Any

from sqlalchemy import any_, bindparam, text
from sqlalchemy.dialects.postgresql import ARRAY
from sqlalchemy.orm import Session
from sqlalchemy.types import JSON, Integer, Text

KEY = re.compile(r"[A-Za-z0-9_.]{1,100}")  # what the API accepts; quoted into SQLite paths below


def pick_metrics(metrics: dict[str, Any] | None, keys: Sequence[str] | None) -> dict[str, Any]:
    """The definition: the decoded document's `keys` that it has, in the order asked (all of it for None)."""
    m = dict(metrics or {})
    return m if keys is None else {k: m[k] for k in keys if k in m}


def picked_metrics(
    session: Session, *, job_id: int, gen: int, indices: Sequence[int], keys: Sequence[str]
) -> dict[int, dict[str, Any]]:
    """`pick_metrics` of the metrics of evaluations (job, gen, i) for i in `indices`, by i (an index with
    no evaluation is absent, or on PostgreSQL maps to {}: callers look up the rows they read)."""
    keys = list(dict.fromkeys(keys))  # a key asked twice is answered once, where first asked
    for k in keys:
        if not KEY.fullmatch(k):
            raise ValueError(f"metric name {k!r} is not [A-Za-z0-9_.]{{1,100}}")
    if session.get_bind().dialect.name == "postgresql":
        found, whole = _postgresql(session, job_id, gen, indices, keys)
    else:
        found, whole = _sqlite(session, job_id, gen, indices, keys)
    # found holds the stored keys in document order; answer in the order asked
    out = {i: {k: got[k] for k in keys if k in got} for i, got in found.items()}
    out.update({i: pick_metrics(m, keys) for i, m in whole.items()})
    return out


_WHOLE: Any = bindparam("idx", expanding=True)


def _sqlite(session: Session, job_id: int, gen: int, indices: Sequence[int], keys: list[str]
            ) -> tuple[dict[int, dict[str, Any]], dict[int, Any]]:
    # CASE, not AND: SQLite evaluates both sides of an AND, and json_type raises on text json_valid rejects
    ok = "CASE WHEN json_valid(metrics) THEN json_type(metrics) = 'object' END"
    cols = ", ".join(f"CASE WHEN ({ok}) THEN metrics -> :p{j} END" for j in range(len(keys)))
    stmt = text(
        f"SELECT idx, CASE WHEN ({ok}) THEN NULL ELSE metrics END AS whole, ({ok}) AS ok"
        f"{', ' + cols if cols else ''} FROM evaluations WHERE job_id = :job AND gen = :gen AND idx IN :idx"
    ).bindparams(_WHOLE).columns(whole=JSON)
    params: dict[str, Any] = {"job": job_id, "gen": gen, "idx": [int(i) for i in indices]}
    params.update({f"p{j}": f'$."{k}"' for j, k in enumerate(keys)})
    texts: dict[int, dict[str, str]] = {}
    whole: dict[int, Any] = {}
    for row in session.execute(stmt, params).all():
        if row[2]:
            texts[int(row[0])] = {k: v for k, v in zip(keys, row[3:], strict=True) if v is not None}
        else:
            whole[int(row[0])] = row[1]
    flat = [t for found in texts.values() for t in found.values()]
    values = iter(json.loads("[" + ",".join(flat) + "]"))  # one decode for all the small texts
    return {i: {k: next(values) for k in found} for i, found in texts.items()}, whole


# Arrays, not IN lists: psycopg's handling of a query with 1000 parameters cost ≈ 15 ms per request.
_PG_IDX = bindparam("idx", type_=ARRAY(Integer))
# Two queries: each reference to the column detoasts (and decompresses) the document again, so the
# one-query form with a per-row CASE cost 42 ms for 1000 cpg-gru members, these two ≈ 25 ms.
_PG_WHOLE = text(
    "SELECT idx, metrics FROM evaluations WHERE job_id = :job AND gen = :gen AND idx = ANY(:idx)"
    " AND json_typeof(metrics) IS DISTINCT FROM 'object'"
).bindparams(_PG_IDX).columns(metrics=JSON)
_PG_VALUES = text(
    "SELECT json_agg(json_build_array(e.idx, j.key, j.value) ORDER BY e.idx, j.n)::text FROM evaluations e"
    " CROSS JOIN LATERAL json_each(CASE WHEN json_typeof(e.metrics) = 'object' THEN e.metrics ELSE '{}' END)"
    " WITH ORDINALITY AS j(key, value, n)"
    " WHERE e.job_id = :job AND e.gen = :gen AND e.idx = ANY(:idx) AND j.key = ANY(:keys)"
).bindparams(_PG_IDX, bindparam("keys", type_=ARRAY(Text)))


def _postgresql(session: Session, job_id: int, gen: int, indices: Sequence[int], keys: list[str]
                ) -> tuple[dict[int, dict[str, Any]], dict[int, Any]]:
    # json_each parses each document once (n `->` would parse it n times); json_agg of
    # [idx, key, value] embeds each json value's text as stored, so one json.loads of one row decodes
    # them all (4000 rows of text cost ≈ 8 ms more to fetch)
    params: dict[str, Any] = {"job": job_id, "gen": gen, "idx": [int(i) for i in indices], "keys": keys}
    whole = {int(idx): doc for idx, doc in session.execute(_PG_WHOLE, params).all()}
    found: dict[int, dict[str, Any]] = {int(i): {} for i in indices if int(i) not in whole}
    if keys:
        for idx, key, value in json.loads(session.execute(_PG_VALUES, params).scalar_one() or "[]"):
            found[int(idx)][key] = value  # in document order: a duplicated key's last value wins, as in json.loads
    return found, whole


def idx_in(session: Session, col: Any, indices: Sequence[int]) -> Any:
    """`col IN indices`; on PostgreSQL as `= ANY(array)`, one parameter instead of one per index."""
    if session.get_bind().dialect.name == "postgresql":
        return col == any_(bindparam("idx_any", [int(i) for i in indices], type_=ARRAY(Integer)))
    return col.in_([int(i) for i in indices])
