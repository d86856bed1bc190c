"""Turn typed storage reads (`service.storage.reads`) into API response models, and compute what the
API adds: hypervolume, convergence statistics. Routes stay thin; everything here reads, nothing
writes, and no ORM row reaches a view. One module per concept:

    common        GenomesPruned, retention_note, JSON-safe floats
    jobs          job_out
    populations   population_out, members_out, parse_genes, first_front_positions
    history       history_out, objective_stats, downsample
    evaluations   individual_out, evaluations_out
    fig16         fig16_runs (thesis Fig. 16 of a seeded cpg-gru job), Fig16Unavailable
"""

from service.api.hypervolume import generation_hv, hv_reference
from service.api.views.common import GenomesPruned, retention_note
from service.api.views.evaluations import evaluations_out, individual_out
from service.api.views.history import downsample, history_out, objective_stats
from service.api.views.jobs import job_out
from service.api.views.populations import first_front_positions, members_out, parse_genes, population_out

__all__ = [
    "GenomesPruned", "downsample", "evaluations_out", "first_front_positions", "generation_hv", "history_out",
    "hv_reference", "individual_out", "job_out", "members_out", "objective_stats", "parse_genes", "population_out",
    "retention_note",
]
