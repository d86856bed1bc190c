"""Every read of what is stored, for the API, the CLI, exports and tests: `storage.repository` and
`storage.generations` write; `storage.reads` reads (the lease holder's reads of the state it goes on
from included: `reads.resume`). Functions take the session and keyword-only arguments and
return typed, detached values (frozen dataclasses, numpy arrays, plain numbers), never ORM rows, so
whoever reads never sees a row and a changed column is one change here.

What is read is committed (a generation row in state `committed` is immutable, except that
retention may null its genome blobs, which every reader here expects), plus the explicitly labelled
progress of the pending generation (`job_progress`).

    jobs          JobView, get_job, list_jobs, count_jobs, jobs_by_status, job_totals, job_problems, job_progress
    populations   Population (built in one place), get_population, pareto_front, iter_populations,
                  history, generation_counters, generation_objectives, first_feasible_objectives,
                  archive, export_arrays
    genomes       genome_rows, find_genome, front_genomes, front_genomes_stored
    resume        StoredResult, load_results, load_latest_generation, last_stored_generation,
                  load_archive_objectives, load_offspring_genomes (what the lease holder reads to go on)
    evaluations   Individual, get_individual, has_evaluation, evaluations_by_key, failed_evaluations,
                  evaluation_counts, worker_throughput, final_worker_throughput (the
                  committed totals of final generations), storage_stats
    metrics       pick_metrics (the definition), picked_metrics (the same, extracted by the database)
"""

from service.storage.reads.evaluations import (
    Individual,
    MemberEvaluation,
    ProblemEvaluation,
    WorkerThroughput,
    evaluation_counts,
    evaluations_by_key,
    failed_evaluations,
    final_worker_throughput,
    get_individual,
    has_evaluation,
    storage_stats,
    worker_throughput,
)
from service.storage.reads.genomes import find_genome, front_genomes, front_genomes_stored, genome_rows
from service.storage.reads.jobs import (
    JobProgress,
    JobView,
    count_jobs,
    get_job,
    job_problems,
    job_progress,
    job_totals,
    jobs_by_status,
    list_jobs,
)
from service.storage.reads.metrics import pick_metrics, picked_metrics
from service.storage.reads.populations import (
    ArchiveMembers,
    GenerationSummary,
    Population,
    StoredPoint,
    archive,
    commit_reference,
    export_arrays,
    first_feasible_objectives,
    generation_counters,
    generation_objectives,
    get_population,
    history,
    history_points,
    iter_populations,
    pareto_front,
)
from service.storage.reads.resume import (
    StoredResult,
    last_stored_generation,
    load_archive_objectives,
    load_latest_generation,
    load_offspring_genomes,
    load_results,
)

__all__ = [
    "ArchiveMembers", "GenerationSummary", "Individual", "JobProgress", "JobView", "MemberEvaluation", "Population",
    "ProblemEvaluation", "StoredPoint", "StoredResult", "last_stored_generation", "load_archive_objectives",
    "load_latest_generation", "load_offspring_genomes", "load_results", "WorkerThroughput", "archive", "count_jobs",
    "evaluation_counts",
    "commit_reference", "evaluations_by_key", "export_arrays", "failed_evaluations", "final_worker_throughput",
    "find_genome", "first_feasible_objectives", "front_genomes", "front_genomes_stored", "generation_counters",
    "generation_objectives", "genome_rows", "get_individual", "get_job", "get_population", "has_evaluation",
    "history", "history_points", "iter_populations", "job_problems", "job_progress", "job_totals", "jobs_by_status",
    "list_jobs",
    "pareto_front", "pick_metrics", "picked_metrics", "storage_stats", "worker_throughput",
]
