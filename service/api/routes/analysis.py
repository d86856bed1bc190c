"""Per-individual analysis for the dashboard: plots data, a rendered replay and the genome file.

The plots and the replay re-run the individual's rollout (deterministic, so they show exactly what
the optimiser evaluated) from the job's stored spec; both are computed on first request and cached
(see `service.api.individual_analysis`). Everything here is read-only, so no token is needed.
"""

from __future__ import annotations

import json
import threading
from typing import Annotated, Any

import anyio
import numpy as np
from fastapi import APIRouter, HTTPException, Path, Request, Response, status
from pydantic import BaseModel, ConfigDict, Field

from service.api.deps import SessionDep
from service.api.errors import READ
from service.api.individual_analysis import AnalysisCache, NoRollout, Subject
from service.api.routes.jobs import JobId
from service.api.schemas import INT32_MAX
from service.api.views import GenomesPruned, retention_note
from service.storage import reads

router = APIRouter(prefix="/api/jobs/{job_id}/individuals/{generation}/{index}", tags=["analysis"])
Gen = Annotated[int, Path(ge=1, le=INT32_MAX, description="generation of the evaluation (as in `origin`)")]
Index = Annotated[int, Path(ge=0, le=INT32_MAX, description="offspring index within its generation")]
R409 = {409: {"description": "the individual has no result yet (pending) or its evaluation failed"}}
_cache_lock = threading.Lock()


class GaitLeg(BaseModel):
    planned: float | None = Field(description="from the genome")
    realised: float | None = Field(description="from the debounced toe contacts after a 1 s warm-up")


class GaitOut(BaseModel):
    legs: list[str]
    duty: dict[str, GaitLeg] = Field(description="duty factor (stance time / cycle time) per leg")
    phase: dict[str, GaitLeg] = Field(description="touchdown phase relative to FL, in cycles")
    stride_frequency: float | None = Field(description="Hz, from the FL contact autocorrelation")
    period: float | None = Field(description="s")


class AnalysisOut(BaseModel):
    """Plots data of one individual (thesis Fig. 3, 11, 16). Absent keys: the rollout was not simulated."""

    model_config = ConfigDict(extra="allow")

    simulated: bool = Field(description="false: no rollout (ZDT) or an unreachable trajectory")
    reason: str | None = Field(None, description="why there is nothing to plot, when not simulated")
    evaluation: dict[str, Any] | None = Field(None, description="objectives, constraints, metrics of the re-run")
    reproduced: bool | None = Field(None, description="the re-run's objectives equal the stored ones bit for bit")
    speed: dict[str, list[float | None]] | None = Field(None, description="t (s), v and target (m/s)")
    footfalls: dict[str, list[list[float]]] | None = Field(None, description="stance intervals [t0, t1) per leg (s)")
    torque_cycles: list[dict[str, Any]] | None = Field(
        None, description="per leg: t_after_pep (s) and the three joint torques (N m) over one cycle"
    )
    gait: GaitOut | None = None
    duration: float | None = Field(None, description="simulated seconds (less than planned if it fell)")


def analysis_cache(request: Request) -> AnalysisCache:
    """One cache per app; on disk too when the settings name a `cache_dir`."""
    state = request.app.state
    with _cache_lock:
        cache = getattr(state, "analysis_cache", None)
        if cache is None:
            cache = AnalysisCache(cache_dir=getattr(state.settings, "cache_dir", None))
            state.analysis_cache = cache
            # one rollout thread per kind: requests queue here, in the event loop, instead of holding
            # threads of the pool every other (sync) endpoint of the API runs on
            state.analysis_limiters = {"report": anyio.CapacityLimiter(1), "replay": anyio.CapacityLimiter(1)}
    return cache


def _load_subject(request: Request, job_id: int, generation: int, index: int) -> Subject:
    """The problem as the job built it and the individual's genome; 404/409 with a reason otherwise.
    Its own short session: the rollout that follows may take seconds and needs no connection."""
    with request.app.state.sessions() as session:
        job = reads.get_job(session, job_id=job_id)
        ind = reads.get_individual(session, job_id=job_id, gen=generation, index=index)
        if ind.status != "done" or ind.f is None:
            why = f": {ind.error.splitlines()[0]}" if ind.error else ""
            raise HTTPException(status.HTTP_409_CONFLICT,
                                detail=f"individual {generation}/{index} of job {job_id} is {ind.status}{why}")
        if ind.x is None:
            raise GenomesPruned(retention_note(job, generation))
        spec = job.job_spec
        return Subject(problem=spec.problem, config=spec.problem_kwargs(), x=np.asarray(ind.x, dtype=np.float64),
                       stored_f=np.asarray(ind.f, dtype=np.float64).reshape(-1))


async def _analyse(request: Request, kind: str, job_id: int, generation: int, index: int) -> tuple[bytes, str]:
    """A cached result at once; otherwise the rollout on the kind's single worker thread."""
    subject = await anyio.to_thread.run_sync(_load_subject, request, job_id, generation, index)
    cache = analysis_cache(request)
    hit = cache.peek(kind, subject)
    if hit is not None:
        return hit, "memory"
    compute = cache.report if kind == "report" else cache.replay
    return await anyio.to_thread.run_sync(compute, subject, limiter=request.app.state.analysis_limiters[kind])


@router.get("/analysis", response_model=None, responses={200: {"model": AnalysisOut}, **READ, **R409})
async def get_analysis(job_id: JobId, generation: Gen, index: Index, request: Request) -> Response:
    """Gait diagram (footfalls with realised duty factors and phase offsets), joint torques of each
    leg over one cycle after lift-off (Fig. 11) and body speed against the target (Fig. 16), from a
    re-run of the rollout with recording on. Seconds on first request, cached afterwards."""
    try:
        body, source = await _analyse(request, "report", job_id, generation, index)
    except NoRollout as exc:
        body, source = json.dumps({"simulated": False, "reason": str(exc)}).encode(), "none"
    return Response(body, media_type="application/json",
                    headers={"X-Catgait-Cache": source, "Cache-Control": "private, max-age=3600"})


@router.get("/replay.gif", response_model=None, responses={200: {"content": {"image/gif": {}}}, **READ, **R409})
async def get_replay(job_id: JobId, generation: Gen, index: Index, request: Request) -> Response:
    """The rollout rendered by PyBullet's TinyRenderer (DIRECT mode) as a looping animated GIF that
    plays at real time (25 frames per simulated second; fewer for long trials). 404 when the problem
    has no rollout or the trajectory was not simulated. Computed on demand, then cached."""
    try:
        body, source = await _analyse(request, "replay", job_id, generation, index)
    except NoRollout as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=str(exc)) from None
    return Response(body, media_type="image/gif",
                    headers={"X-Catgait-Cache": source, "Cache-Control": "private, max-age=3600"})


@router.get("/genome.json", response_model=None, responses={200: {"content": {"application/json": {}}}, **READ})
def get_genome_file(job_id: JobId, generation: Gen, index: Index, session: SessionDep) -> Response:
    """The genome as a file `catgait evaluate --genome FILE` accepts, at full float64 precision:
    `{"variables": {name: value}}` for fixed-speed, `{"x": [...]}` otherwise; `source` says where
    it came from (extra keys are ignored by the CLI)."""
    job = reads.get_job(session, job_id=job_id)
    ind = reads.get_individual(session, job_id=job_id, gen=generation, index=index)
    if ind.x is None:
        raise GenomesPruned(retention_note(job, generation))
    x = np.asarray(ind.x, dtype=np.float64).reshape(-1)
    spec = job.job_spec
    d = job.description
    doc: dict[str, Any] = {}
    if spec.problem == "fixed-speed":
        from catgait_core.genome import to_mapping

        doc["variables"] = to_mapping(x)
    else:
        doc["x"] = [float(v) for v in x]
    onames = list(d.objective_names)
    f = [] if ind.f is None else np.asarray(ind.f, dtype=np.float64).reshape(-1)
    doc["source"] = {
        "job": job_id, "generation": generation, "index": index, "problem": spec.problem,
        "problem_config": spec.problem_kwargs(),
        "objectives": {n: (float(v) if np.isfinite(v) else None) for n, v in zip(onames, f, strict=False)},
    }
    # json.dumps writes floats with repr(): the shortest text that reads back to the same float64
    body = json.dumps(doc, indent=1, allow_nan=False, default=str).encode()
    name = f"catgait-job{job_id}-gen{generation}-ind{index}.json"
    return Response(body, media_type="application/json",
                    headers={"Content-Disposition": f'attachment; filename="{name}"'})
