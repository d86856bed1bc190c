"""The job model every service layer shares: the job spec and its one validation, the typed problem
description recorded with a job, and the optimiser state a committed generation holds.

This package sits below storage, runner, API and CLI and imports only catgait_core (and pydantic,
numpy): each of those layers can speak about a job without importing another of them.
"""
