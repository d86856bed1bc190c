"""Exports of everything committed for a job, as CSV, JSON or NPZ.

All three carry the same table: one row per member of every committed generation's population, in
generation order, with its position, the (generation, index) of its evaluation, rank, crowding,
constraint violation, feasibility, objectives, constraints, and its genome where retention kept it.
JSON and NPZ add the job (spec, problem description) and the Pareto archive (whose genomes are always
kept). CSV and JSON are streamed generation by generation from their own session, so a 2000-generation
job is never held in memory; NPZ (a zip) is written to a spooled temporary file first.

- CSV: header `generation,position,origin_generation,origin_index,rank,crowding,cv,feasible`, then
  `f_<objective>`, `g_<constraint>`, `x_<variable>` (prefixed: fixed-speed has both an objective and a
  variable named `speed`); genome cells are empty where pruned; floats in repr (exact round trip).
- JSON: {"job": {...}, "generations": [{"generation", "evaluations", "wall_s", "committed_at",
  "genomes_retained", "origin", "rank", "crowding", "cv", "objectives", "constraints", "genomes"}],
  "archive": {"keys", "genomes", "objectives", "constraints"}}; infinite crowding is null.
- NPZ (numpy.load, no pickle needed): per-row `generation, position, origin (n, 2), rank, crowding, cv,
  F (n, n_obj), G (n, n_con)`; genomes `X (m, n_var)` with their row numbers `X_row (m,)`;
  `archive_keys, archive_X, archive_F, archive_G`; `objective_names, constraint_names, var_names`
  (unicode arrays) and `job_json` (0-d unicode array).
"""

from __future__ import annotations

import csv
import io
import json
import tempfile
from collections.abc import Iterator
from typing import Any, Literal

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from service.api.views.common import finite_or_none
from service.jobs.description import ProblemDescription
from service.storage import reads

ExportFormat = Literal["csv", "json", "npz"]
MEDIA_TYPES: dict[str, str] = {"csv": "text/csv", "json": "application/json", "npz": "application/octet-stream"}
CHUNK = 1 << 16


def _job_meta(session: Session, job_id: int) -> dict[str, Any]:
    job = reads.get_job(session, job_id=job_id)
    return {
        "id": job.id,
        "name": job.name,
        "problem": job.problem,
        "status": job.status,
        "spec": job.spec,
        "problem_description": job.problem_description,
        "generations_done": job.generations_done,
        "evaluations_done": job.evaluations_done,
    }


def _names(meta: dict[str, Any]) -> tuple[list[str], list[str], list[str]]:
    d = ProblemDescription.from_stored(meta["problem_description"])
    return list(d.objective_names), list(d.constraint_names), list(d.var_names)


def iter_csv(sessions: sessionmaker[Session], job_id: int) -> Iterator[bytes]:
    with sessions() as s:
        meta = _job_meta(s, job_id)
        onames, cnames, vnames = _names(meta)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(
            ["generation", "position", "origin_generation", "origin_index", "rank", "crowding", "cv", "feasible"]
            + [f"f_{n}" for n in onames] + [f"g_{n}" for n in cnames] + [f"x_{n}" for n in vnames]
        )
        for pop in reads.iter_populations(s, job_id=job_id):
            blank = [""] * len(vnames)
            for i in range(len(pop.F)):
                genome = blank if pop.X is None else [repr(float(v)) for v in pop.X[i]]
                w.writerow(
                    [pop.gen, i, int(pop.origin[i, 0]), int(pop.origin[i, 1]), int(pop.rank[i]),
                     repr(float(pop.crowding[i])), repr(float(pop.CV[i])), int(pop.CV[i] <= 0.0)]
                    + [repr(float(v)) for v in pop.F[i]] + [repr(float(v)) for v in pop.G[i]] + genome
                )
            if buf.tell() > CHUNK:
                yield buf.getvalue().encode()
                buf.seek(0)
                buf.truncate()
        yield buf.getvalue().encode()


def _generation_json(pop: reads.Population) -> dict[str, Any]:
    return {
        "generation": pop.gen,
        "evaluations": pop.n_eval,
        "wall_s": pop.wall_s,
        "committed_at": pop.committed_at,
        "genomes_retained": pop.X is not None,
        "origin": pop.origin.astype(int).tolist(),
        "rank": pop.rank.astype(int).tolist(),
        "crowding": finite_or_none(pop.crowding),
        "cv": pop.CV.astype(float).tolist(),
        "objectives": pop.F.tolist(),
        "constraints": pop.G.tolist(),
        "genomes": None if pop.X is None else pop.X.tolist(),
    }


def iter_json(sessions: sessionmaker[Session], job_id: int) -> Iterator[bytes]:
    dumps = json.JSONEncoder(allow_nan=False).encode
    with sessions() as s:
        meta = _job_meta(s, job_id)
        yield ('{"job": ' + dumps(meta) + ', "generations": [').encode()
        first = True
        for pop in reads.iter_populations(s, job_id=job_id):
            yield (("" if first else ", ") + dumps(_generation_json(pop))).encode()
            first = False
        arch = reads.archive(s, job_id=job_id)
        archive = {
            "keys": arch.keys.tolist(),
            "genomes": arch.X.tolist(),
            "objectives": arch.F.tolist(),
            "constraints": arch.G.tolist(),
        }
        yield ('], "archive": ' + dumps(archive) + "}").encode()


def iter_npz(sessions: sessionmaker[Session], job_id: int) -> Iterator[bytes]:
    with sessions() as s:
        meta = _job_meta(s, job_id)
        onames, cnames, vnames = _names(meta)
        cols: dict[str, list[np.ndarray]] = {k: [] for k in ("generation", "position", "origin", "rank",
                                                           "crowding", "cv", "F", "G", "X", "X_row")}
        rows = 0
        for pop in reads.iter_populations(s, job_id=job_id):
            n = len(pop.F)
            cols["generation"].append(np.full(n, pop.gen, dtype=np.int64))
            cols["position"].append(np.arange(n, dtype=np.int64))
            cols["origin"].append(pop.origin.astype(np.int64))
            cols["rank"].append(pop.rank.astype(np.int64))
            cols["crowding"].append(pop.crowding.astype(np.float64))
            cols["cv"].append(pop.CV.astype(np.float64))
            cols["F"].append(pop.F)
            cols["G"].append(pop.G)
            if pop.X is not None:
                cols["X"].append(pop.X)
                cols["X_row"].append(np.arange(rows, rows + n, dtype=np.int64))
            rows += n
        arch = reads.archive(s, job_id=job_id)
    widths = {"origin": 2, "F": len(onames), "G": len(cnames), "X": len(vnames)}
    arrays: dict[str, np.ndarray] = {}
    for key, parts in cols.items():
        if parts:
            arrays[key] = np.concatenate(parts)
        elif key in widths:
            arrays[key] = np.empty((0, widths[key]))
        else:
            arrays[key] = np.empty(0, dtype=np.float64 if key in ("crowding", "cv") else np.int64)
    arrays.update({f"archive_{k}": v for k, v in arch.arrays().items()})
    arrays["objective_names"] = np.array(onames, dtype=str)
    arrays["constraint_names"] = np.array(cnames, dtype=str)
    arrays["var_names"] = np.array(vnames, dtype=str)
    arrays["job_json"] = np.array(json.dumps(meta))
    with tempfile.SpooledTemporaryFile(max_size=32 << 20) as f:
        np.savez_compressed(f, **arrays)
        f.seek(0)
        while chunk := f.read(CHUNK):
            yield chunk


EXPORTERS = {"csv": iter_csv, "json": iter_json, "npz": iter_npz}
