"""Exports of everything committed for a job, as CSV, JSON or NPZ.

All three carry the same table: one row per member of every committed generation's population, in
generation order, with its position, the (generation, index) of its evaluation, rank, crowding,
constraint violation, feasibility, objectives, constraints, and its genome where retention kept it.
JSON and NPZ add the job (spec, problem description) and the Pareto archive (whose genomes are always
kept). CSV and JSON are streamed generation by generation from their own session, so a 2000-generation
job is never held in memory; NPZ (a zip) gathers each array in a temporary file, then writes the zip
to a spooled temporary file, so it too holds one batch of generations at a time.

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
import zipfile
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


_NPZ_COLUMNS = ("generation", "position", "origin", "rank", "crowding", "cv", "F", "G", "X", "X_row")


class _Column:
    """One NPZ array gathered generation by generation into a temporary file (raw C-order bytes), so
    the export holds one batch of generations in memory, not the whole job."""

    def __init__(self) -> None:
        self.file = tempfile.TemporaryFile()  # noqa: SIM115 - closed by iter_npz when it ends
        self.dtype: np.dtype | None = None
        self.tail: tuple[int, ...] = ()
        self.rows = 0

    def append(self, part: np.ndarray) -> None:
        if self.dtype is None:
            self.dtype, self.tail = part.dtype, part.shape[1:]
        elif part.dtype != self.dtype or part.shape[1:] != self.tail:
            # what np.concatenate would do: the common type (never expected: every part is the same)
            raise ValueError(f"export column changes from {self.dtype}{self.tail} to {part.dtype}{part.shape[1:]}")
        self.file.write(np.ascontiguousarray(part).tobytes())
        self.rows += len(part)

    def write_npy(self, out: Any, empty: np.ndarray) -> None:
        """The .npy member `np.save` would write for the concatenation (or `empty` when no part came)."""
        if self.dtype is None:
            np.lib.format.write_array(out, empty, allow_pickle=False)
            return
        header = {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False,
                  "shape": (self.rows, *self.tail)}
        np.lib.format.write_array_header_1_0(out, header)
        self.file.seek(0)
        while chunk := self.file.read(CHUNK * 16):
            out.write(chunk)


def population_columns(pop: reads.Population, first_row: int) -> dict[str, np.ndarray]:
    """One committed generation as its rows of the NPZ columns (`X`/`X_row` only when its genomes
    were kept); `first_row` is the number of rows of the generations before it."""
    n = len(pop.F)
    cols = {"generation": np.full(n, pop.gen, dtype=np.int64), "position": np.arange(n, dtype=np.int64),
            "origin": pop.origin.astype(np.int64), "rank": pop.rank.astype(np.int64),
            "crowding": pop.crowding.astype(np.float64), "cv": pop.CV.astype(np.float64), "F": pop.F, "G": pop.G}
    if pop.X is not None:
        cols["X"] = pop.X
        cols["X_row"] = np.arange(first_row, first_row + n, dtype=np.int64)
    return cols


def iter_npz(sessions: sessionmaker[Session], job_id: int) -> Iterator[bytes]:
    """The NPZ of `numpy.savez_compressed` with the arrays below, written member by member from
    per-column temporary files: memory stays at one batch of generations however long the job."""
    cols = {key: _Column() for key in _NPZ_COLUMNS}
    try:
        with sessions() as s:
            meta = _job_meta(s, job_id)
            onames, cnames, vnames = _names(meta)
            rows = 0
            for pop in reads.iter_populations(s, job_id=job_id):
                for key, part in population_columns(pop, rows).items():
                    cols[key].append(part)
                rows += len(pop.F)
            arch = reads.archive(s, job_id=job_id)
        widths = {"origin": 2, "F": len(onames), "G": len(cnames), "X": len(vnames)}
        small: dict[str, np.ndarray] = {f"archive_{k}": v for k, v in arch.arrays().items()}
        small["objective_names"] = np.array(onames, dtype=str)
        small["constraint_names"] = np.array(cnames, dtype=str)
        small["var_names"] = np.array(vnames, dtype=str)
        small["job_json"] = np.array(json.dumps(meta))
        with tempfile.SpooledTemporaryFile(max_size=32 << 20) as f:
            with zipfile.ZipFile(f, mode="w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
                for key, col in cols.items():
                    empty: np.ndarray
                    if key in widths:
                        empty = np.empty((0, widths[key]))
                    else:
                        empty = np.empty(0, dtype=np.float64 if key in ("crowding", "cv") else np.int64)
                    with zf.open(f"{key}.npy", mode="w", force_zip64=True) as member:
                        col.write_npy(member, empty)
                for key, value in small.items():
                    with zf.open(f"{key}.npy", mode="w", force_zip64=True) as member:
                        np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
            f.seek(0)
            while chunk := f.read(CHUNK):
                yield chunk
    finally:
        for col in cols.values():
            col.file.close()


EXPORTERS = {"csv": iter_csv, "json": iter_json, "npz": iter_npz}
