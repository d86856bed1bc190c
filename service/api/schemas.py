"""Request and response bodies of the REST API: pydantic models, separate from the ORM rows.

Requests reject unknown fields (`extra="forbid"`) so a typo never silently becomes a default. Responses
are column-oriented where they carry a population (`objectives[i]` is member i's objective vector), so
the dashboard can plot them without reshaping. Objectives are in the problem's *minimised* form (e.g.
fixed-speed's `speed` is minus the mean forward speed). Non-finite floats (a crowding distance of
infinity at a front's boundary) are sent as null: JSON has no infinity.
"""

from __future__ import annotations

import inspect
from typing import Annotated, Any, ClassVar, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    GetJsonSchemaHandler,
    ModelWrapValidatorHandler,
    TypeAdapter,
    ValidationError,
    model_validator,
)
from pydantic.json_schema import JsonSchemaValue
from pydantic_core import CoreSchema

from catgait_core.problems.registry import PROBLEM_NAMES
from service.api.catalogue import check_api_config
from service.jobs.spec import JobSpec, ValidJob, validate_job

JobStatus = Literal["queued", "running", "paused", "cancelled", "completed", "failed"]
INT32_MAX = 2**31 - 1  # ids and generation numbers are 32-bit integers in PostgreSQL



class _Out(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ErrorOut(_Out):
    """Every 4xx answer: one line that names the field, the id or the rule that was violated."""

    detail: str = Field(description="what was wrong, in one line")


class FieldError(_Out):
    loc: list[str | int]
    msg: str
    type: str


class ValidationErrorOut(_Out):
    detail: str = Field(description="all problems, one line: `field: message; field: message`")
    errors: list[FieldError] = Field(default_factory=list, description="the same, one entry per field")


DisplayName = Annotated[
    str | None, Field(max_length=200, pattern=r"^[^\x00-\x1f\x7f]*$", description="display name")
]
_DISPLAY_NAME: TypeAdapter[str | None] = TypeAdapter(DisplayName)


def _model_fields(schema: Any) -> Any:
    """The `model-fields` core schema inside a model's (its validators wrap it)."""
    while schema["type"] != "model-fields":
        schema = schema["schema"]
    return schema


class JobCreate(BaseModel):
    """The request body: a job spec (`service.jobs.JobSpec`, so the API accepts exactly what a runner can
    run) plus a display name, on the wire as one flat object. `seed` defaults to a random one, which is
    then stored: every job is reproducible. `validated()` is the one step from a request to a job."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    EXAMPLE: ClassVar[dict[str, Any]] = {"problem": "zdt1", "pop_size": 20, "generations": 10, "seed": 1}

    spec: JobSpec
    name: DisplayName = None

    @model_validator(mode="wrap")
    @classmethod
    def _from_wire(cls, data: Any, handler: ModelWrapValidatorHandler[JobCreate]) -> JobCreate:
        """The one place the flat wire object becomes a JobSpec and a name. Errors name the wire's
        fields (`pop_size`, not `spec.pop_size`); as for any model, a field error stops the
        model-level checks."""
        if not isinstance(data, dict) or isinstance(data.get("spec"), JobSpec):
            return handler(data)
        fields = dict(data)
        name = fields.pop("name", None)
        errors: list[Any] = []
        try:
            spec = JobSpec.model_validate(fields)
        except ValidationError as exc:
            errors = exc.errors()
        try:
            _DISPLAY_NAME.validate_python(name)
        except ValidationError as exc:
            errors = [e for e in errors if e["loc"]] + [{**e, "loc": ("name", *e["loc"])} for e in exc.errors()]
        if errors:
            raise ValidationError.from_exception_data(cls.__name__, errors)
        check_api_config(spec.problem, spec.problem_config)
        return handler({"spec": spec, "name": name})

    @classmethod
    def __get_pydantic_json_schema__(cls, schema: CoreSchema, handler: GetJsonSchemaHandler) -> JsonSchemaValue:
        """The wire form: the spec's fields and `name` side by side; `problem` one of the known names."""
        wire = dict(_model_fields(JobSpec.__pydantic_core_schema__))
        wire["fields"] = {**wire["fields"], "name": _model_fields(cls.__pydantic_core_schema__)["fields"]["name"]}
        out = handler(wire)
        out["properties"]["problem"]["enum"] = list(PROBLEM_NAMES)
        out.update(title=cls.__name__, description=inspect.cleandoc(cls.__doc__ or ""), additionalProperties=False,
                   examples=[cls.EXAMPLE])
        return out

    def validated(self, *, default_keep_every_k: int) -> ValidJob:
        """The one step from a request to a job: the spec (the server's `keep_every_k` unless the
        request set it) with its problem built once (`validate_job`; SpecError is a 400)."""
        spec = self.spec
        if "keep_every_k" not in spec.model_fields_set:
            spec = spec.model_copy(update={"keep_every_k": default_keep_every_k})
        return validate_job(spec)


class JobOut(_Out):
    """A job and its progress. Counters count what is committed; `pending_*` is the generation in flight."""

    id: int
    name: str | None
    problem: str
    status: JobStatus
    spec: dict[str, Any] = Field(description="the job spec as stored (immutable)")
    problem_settings: dict[str, Any] = Field(
        default_factory=dict, description="the problem's configuration as built, incl. frozen simulation settings"
    )
    objective_names: list[str]
    constraint_names: list[str]
    n_var: int
    generation: int = Field(description="generations committed so far (1 = the initial population)")
    generations_total: int
    evaluations_done: int = Field(description="evaluations counted by NSGA-II up to the last committed generation")
    evaluations_per_s: float | None = Field(description="over the last (up to) 10 committed generations")
    eta_s: float | None = Field(description="seconds to the last generation at the recent rate (queued/running)")
    hypervolume: float | None = Field(description="normalised hypervolume of the latest committed generation")
    pending_generation: int | None = Field(description="generation being evaluated, if any")
    pending_done: int = Field(description="results already stored for the pending generation")
    pending_total: int
    created_at: float = Field(description="epoch seconds, database clock")
    started_at: float | None
    finished_at: float | None
    updated_at: float | None
    lease_owner: str | None = Field(description="the runner that owns the job now")
    error: str | None


class JobPage(_Out):
    items: list[JobOut] = Field(description="newest first")
    total: int
    limit: int
    offset: int


class Origin(_Out):
    generation: int
    index: int


class PopulationOut(_Out):
    """A committed generation's population (or a subset of it, e.g. its first front)."""

    job_id: int
    generation: int
    size: int
    positions: list[int] = Field(description="positions of these members in the generation's population")
    objective_names: list[str]
    constraint_names: list[str]
    var_names: list[str]
    genomes: list[list[float]] | None = Field(description="null when retention pruned this generation's genomes")
    genomes_retained: bool
    genome_note: str | None = Field(description="why genomes are missing (the retention policy, or genomes=false)")
    gene_indices: list[int] | None = Field(
        default=None, description="with `genes=`: the genome columns each row of `genomes` holds, in order"
    )
    objectives: list[list[float]]
    constraints: list[list[float]]
    cv: list[float] = Field(description="constraint violation (0: feasible)")
    rank: list[int] = Field(description="non-domination rank (0: first front), constraint-domination as NSGA-II")
    crowding: list[float | None] = Field(description="crowding distance; null for infinity (front boundary)")
    origin: list[Origin] = Field(description="the (generation, index) of each member's evaluation: see individuals")
    evaluations: int = Field(description="evaluations counted by NSGA-II up to this generation")
    committed_at: float
    wall_s: float | None
    hypervolume: float | None


class GenomesOut(_Out):
    job_id: int
    generation: int
    var_names: list[str]
    genomes: list[list[float]]
    offset: int = Field(default=0, description="population position of the first row of `genomes`")
    total: int | None = Field(default=None, description="members in the population (rows beyond this page too)")
    gene_indices: list[int] | None = Field(
        default=None, description="with `genes=`: the genome columns each row holds, in order"
    )


class ObjectiveStats(_Out):
    """Over the feasible members of one generation, for one (minimised) objective."""

    best: float
    top10: float = Field(description="mean of the best ceil(10 % of the feasible members) values")
    top20: float
    top50: float


class HistoryPoint(_Out):
    generation: int
    evaluations: int = Field(description="cumulative, as counted by NSGA-II")
    evaluations_in_generation: int
    wall_s: float | None
    eval_s: float | None
    committed_at: float
    n_feasible: int
    hypervolume: float | None
    objectives: dict[str, ObjectiveStats] | None = Field(description="null when no member is feasible")
    genomes_retained: bool


class HVReferenceOut(_Out):
    ideal: list[float]
    reference: list[float]
    rule: str = Field(description="how ideal and reference point were chosen for this problem")


class HistoryOut(_Out):
    job_id: int
    objective_names: list[str]
    statistic: str = Field(description="definition of best/top10/top20/top50")
    hypervolume_reference: HVReferenceOut | None
    generations: list[HistoryPoint]


class IndividualOut(_Out):
    """One evaluated individual: evaluation (generation, index) as in a population's `origin`."""

    job_id: int
    generation: int
    index: int
    status: Literal["pending", "done", "failed"]
    genome: list[float] | None
    genome_note: str | None
    objectives: dict[str, float] | None
    constraints: dict[str, float] | None
    feasible: bool | None
    metrics: dict[str, Any]
    error: str | None
    attempts: int
    dispatches: int
    duration_s: float | None
    worker: str | None


class ProblemOption(_Out):
    """One `problem_config` key a job of this problem accepts."""

    name: str
    type: str
    default: Any = Field(description="used when the key is not given")
    minimum: float | None
    maximum: float | None
    meaning: str
    unit: str | None
    job_field: str | None = Field(description="set through this job-spec field instead (e.g. trial_seconds)")


class ObjectiveInfo(_Out):
    name: str
    label: str
    unit: str
    display_sign: int = Field(description="shown value = display_sign x stored (minimised) value")
    axis_title: str = Field(description="axis title of the shown value")
    stored_title: str = Field(description="title of the stored, minimised value")


class ConstraintInfo(_Out):
    name: str
    meaning: str = Field(description="feasible when <= 0")


class ProblemOut(_Out):
    name: str
    rollout: bool = Field(description="a timed simulation: accepts trial_seconds")
    hypervolume_rule: str
    n_var: int = Field(0, description="decision variables of the default configuration")
    options: list[ProblemOption] = Field(default_factory=list, description="keys of problem_config")
    objectives: list[ObjectiveInfo] = Field(default_factory=list)
    constraints: list[ConstraintInfo] = Field(default_factory=list)
    metric_units: dict[str, str] = Field(default_factory=dict, description="unit of each stored metric")


class TransitionOut(_Out):
    action: str
    from_statuses: list[str]
    to: str


class StatusesOut(_Out):
    """The job status machine, so clients need not copy it."""

    statuses: list[str]
    terminal: list[str] = Field(description="no runner will touch these again")
    transitions: list[TransitionOut] = Field(description="POST /api/jobs/{id}/{action}")


class HealthOut(_Out):
    status: Literal["ok"]
    database: str = Field(description="the SQL dialect in use")
    schema_revision: str | None


class MemberOut(_Out):
    """One member of a committed generation's population with its evaluation's record."""

    position: int = Field(description="position in the generation's population")
    generation: int = Field(description="generation of its evaluation (as in `origin`)")
    index: int
    objectives: list[float]
    constraints: list[float]
    cv: float
    rank: int = Field(description="non-domination rank (0: first front; -1: infeasible, not ranked)")
    crowding: float | None
    status: str = Field(description="done | failed (failed evaluations are stored as infeasible)")
    metrics: dict[str, Any]
    duration_s: float | None
    worker: str | None
    attempts: int


class MembersOut(_Out):
    job_id: int
    generation: int
    objective_names: list[str]
    constraint_names: list[str]
    members: list[MemberOut]


class FailedEvaluationOut(_Out):
    generation: int
    index: int
    status: str
    attempts: int = Field(description="tries of the last dispatch (the evaluator's retries)")
    dispatches: int = Field(description="times it was sent to an evaluator (> 1: a worker was lost, or it "
                            "was quarantined and re-run)")
    error: str | None
    worker: str | None


class WorkerOut(_Out):
    worker: str | None = Field(description="host:pid of the evaluating process")
    evaluations: int
    failed: int
    busy_s: float = Field(description="summed evaluation seconds")
    evaluations_per_s: float | None = Field(description="evaluations / (last - first finish time)")


class EvaluationsOut(_Out):
    """Failed and re-dispatched evaluations and per-worker throughput of a job."""

    job_id: int
    counts: dict[str, int] = Field(description="evaluation rows by status")
    problems: list[FailedEvaluationOut] = Field(description="failed or dispatched more than once, newest first")
    workers: list[WorkerOut]


class Fig16Gait(_Out):
    """The realised gait of one rollout after its 1 s warm-up (from its debounced toe contacts)."""

    legs: list[str]
    duty: dict[str, float | None] = Field(description="stance fraction of whole strides, per leg")
    phase: dict[str, float | None] = Field(description="touchdown phase after FL's, in cycles (FL = 0)")
    stride_frequency: float | None = Field(description="Hz; null where the trial was too short to tell")


class Fig16Run(_Out):
    """One panel of Fig. 16: a member's stored speed trace and realised gait."""

    label: str = Field(description="initialised | best optimised | best optimised (infeasible)")
    generation: int
    index: int
    torque: float = Field(description="Γ_T, the torque objective (N² m²)")
    speed_error: float = Field(description="RMS of achieved minus commanded speed over the trial (m/s)")
    feasible: bool
    fall_time: float | None = Field(description="s; null if it walked the whole trial")
    fall_speed: float | None = Field(description="commanded speed at the fall (m/s)")
    dt: float = Field(description="sample spacing of target and achieved (s)")
    target: list[float] = Field(description="commanded speed v(t) (m/s)")
    achieved: list[float] = Field(description="body x-speed, 0.25 s moving average; 0 after a fall (m/s)")
    gait: Fig16Gait


class Fig16Out(_Out):
    """The thesis's Fig. 16 of a cpg-gru job: [initialised, best optimised], from stored rollouts."""

    job_id: int
    generation: int = Field(description="the latest committed generation, where the best member was chosen")
    runs: list[Fig16Run]
