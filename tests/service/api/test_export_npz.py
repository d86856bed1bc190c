"""The NPZ export written column by column equals numpy's own `savez_compressed` of the same columns
concatenated in memory (the export as it was first built)."""

from __future__ import annotations

import io
import json

import numpy as np

from service.api.export import _job_meta, _names, iter_npz, population_columns
from service.storage import reads
from tests.service.job_states import _spec, completed_job


def whole_arrays_npz(sessions, job_id: int) -> bytes:  # type: ignore[no-untyped-def]
    """The export as it was built before: every array of the job concatenated in memory, then saved."""
    with sessions() as s:
        meta = _job_meta(s, job_id)
        onames, cnames, vnames = _names(meta)
        cols: dict[str, list[np.ndarray]] = {k: [] for k in ("generation", "position", "origin", "rank",
                                                           "crowding", "cv", "F", "G", "X", "X_row")}
        rows = 0
        for pop in reads.iter_populations(s, job_id=job_id):
            for key, part in population_columns(pop, rows).items():
                cols[key].append(part)
            rows += len(pop.F)
        arch = reads.archive(s, job_id=job_id)
    arrays = {k: np.concatenate(v) for k, v in cols.items()}
    arrays.update({f"archive_{k}": v for k, v in arch.arrays().items()})
    arrays["objective_names"] = np.array(onames, dtype=str)
    arrays["constraint_names"] = np.array(cnames, dtype=str)
    arrays["var_names"] = np.array(vnames, dtype=str)
    arrays["job_json"] = np.array(json.dumps(meta))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def test_npz_export_equals_the_whole_array_export(sessions) -> None:  # type: ignore[no-untyped-def]
    # 25 generations: more than one batch of the population reader; genomes kept every 4th
    job_id = completed_job(sessions, _spec(seed=3, generations=25, keep_every_k=4), "npz", generations=25)
    got = np.load(io.BytesIO(b"".join(iter_npz(sessions, job_id))), allow_pickle=False)
    want = np.load(io.BytesIO(whole_arrays_npz(sessions, job_id)), allow_pickle=False)
    assert sorted(got.files) == sorted(want.files)
    for key in want.files:
        a, b = got[key], want[key]
        assert (a.dtype, a.shape) == (b.dtype, b.shape), key
        assert a.tobytes() == b.tobytes(), key
    assert got["X"].shape == (8 * 8, 43)  # generations 1, 4, 8, ..., 24 and the newest keep their genomes
    assert got["F"].shape == (25 * 8, 2)
