"""The members table's `metrics=`: the named metrics extracted by the database answer exactly as the
Python definition (decode each whole document, keep the asked keys that it has, in the asked
order), on SQLite and PostgreSQL, over documents with missing keys, JSON nulls, nested values,
floats whose text a re-rendering would change, NaN and Infinity, and documents that are no JSON
object at all."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy import text

from service.main import create_app
from service.settings import Settings
from service.storage import reads
from tests.service.job_states import POP, _spec, completed_job

ROLLOUT = json.loads((Path(__file__).resolve().parents[3] / "benchmarks/data/rollouts_cpg-gru.json").read_text())
RICH = {
    "a": 1.0, "b": None, "nested": {"x": [1, 2.5, None, {"y": "s"}], "z": {}}, "neg0": -0.0, "tiny": 1e-07,
    "huge": 1.7976931348623157e308, "sub": 5e-324, "big": 12345678901234567890, "t": True, "f": False,
    "s": "é\"\\/\u2028 \n", "k.dot": 3, "k": {"dot": 4}, "empty_list": [], "e16": 1e16, "int_float": 100000.0,
    "int": 7, "mean_speed": 0.26367062718813045,
}
# the stored text of each member's metrics (None: SQL NULL); json.dumps is what the JSON column writes
DOCS: list[str | None] = [
    json.dumps(RICH),
    json.dumps({"a": None, "mean_speed": None}),
    "{}",
    "null",  # a JSON null document (what the column stores for metrics=None)
    None,
    # Python's json writes NaN and Infinity; SQLite's JSON parser rejects them
    '{"a": NaN, "b": Infinity, "c": -Infinity, "d": 1}',
    json.dumps(ROLLOUT["records"][0]["metrics"]),
    '{"a": 1, "b": {"a": 2}, "a": 3}',  # a duplicated key: Python (and PostgreSQL's json) take the last
]
KEYS = ["a", "b", "c", "d", "missing", "a", "k.dot", "k", "nested", "mean_speed", "speed_trace", "s", "big", "neg0",
        "tiny", "huge", "sub", "t", "f", "e16", "int_float", "int", "empty_list", "fell", "stride_length"]


def _as_text(v: object) -> str:
    return json.dumps(v)  # tells 1 from 1.0 and True, -0.0 from 0.0, keeps NaN and the key order


def test_metrics_extracted_by_the_database_equal_the_python_definition(db_url: str, sessions) -> None:  # type: ignore[no-untyped-def]
    jid = completed_job(sessions, _spec(seed=3, generations=1), None, generations=1)
    postgres = db_url.startswith("postgresql")
    docs = [d for d in DOCS if not (postgres and "NaN" in (d or ""))]  # PostgreSQL's json type rejects NaN
    if not postgres:
        docs = docs[:-1]  # SQLite's -> takes a duplicated key's first value (json.dumps never writes one)
    assert len(docs) < POP
    with sessions() as s:
        cast = "CAST(:m AS json)" if postgres else ":m"
        for i, doc in enumerate(docs):
            s.execute(text(f"UPDATE evaluations SET metrics = {cast} WHERE job_id = :j AND gen = 1 AND idx = :i"),
                      {"m": doc, "j": jid, "i": i})
        s.commit()
        keys = np.array([[1, i] for i in range(POP)] + [[1, POP + 5], [2, 0]])  # two that do not exist
        whole = reads.evaluations_by_key(s, job_id=jid, keys=keys)
        assert len(whole) == POP
        for asked in (KEYS, ["a"], ["missing"], ["speed_trace", "a"], []):
            got = reads.evaluations_by_key(s, job_id=jid, keys=keys, metric_keys=asked)
            assert got.keys() == whole.keys()
            for key, ev in whole.items():
                want = reads.pick_metrics(ev.metrics, asked)
                assert _as_text(got[key].metrics) == _as_text(want), (key, asked)
                assert (got[key].status, got[key].duration_s, got[key].worker, got[key].attempts) == \
                    (ev.status, ev.duration_s, ev.worker, ev.attempts)
        # the cases above really occur: a JSON null, a missing key, a nested value, NaN on SQLite
        picked = reads.evaluations_by_key(s, job_id=jid, keys=keys, metric_keys=KEYS)
        assert picked[(1, 1)].metrics == {"a": None, "mean_speed": None} and picked[(1, 2)].metrics == {}
        assert picked[(1, 0)].metrics["nested"] == RICH["nested"] and "missing" not in picked[(1, 0)].metrics
        assert postgres or str(picked[(1, 5)].metrics["a"]) == "nan"
        assert not postgres or picked[(1, len(docs) - 1)].metrics == {"a": 3, "b": {"a": 2}}

    with TestClient(create_app(Settings(db_url=db_url))) as client:
        q = ",".join(KEYS)
        members = client.get(f"/api/jobs/{jid}/generations/1/members?metrics={q}").json()["members"]
        for m in members:
            ind = client.get(f"/api/jobs/{jid}/individuals/{m['generation']}/{m['index']}").json()
            assert _as_text(m["metrics"]) == _as_text(reads.pick_metrics(ind["metrics"], KEYS)), m["index"]
