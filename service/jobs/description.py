"""The problem description recorded with a job: what the problem was built as, read with types.

Written once at submission from `Problem.describe()` and never changed, so a job keeps its problem
(simulation settings included) when the code's defaults move. Readers use the fields, not `.get()`
chains; rows written by older code that lack a field read as empty.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from catgait_core.problems.base import Sizes


class ProblemDescription(BaseModel, Sizes):
    """`Problem.describe()` as a typed, immutable record."""

    model_config = ConfigDict(frozen=True, extra="ignore")

    name: str = ""
    config: dict[str, Any] = Field(default_factory=dict, description="the config the problem was built from")
    var_names: list[str] = Field(default_factory=list)
    xl: list[float] = Field(default_factory=list)
    xu: list[float] = Field(default_factory=list)
    objective_names: list[str] = Field(default_factory=list)
    constraint_names: list[str] = Field(default_factory=list)

    @classmethod
    def from_stored(cls, data: Mapping[str, Any] | None) -> ProblemDescription:
        """The description of a job row (None, from a row without one, reads as empty)."""
        return cls.model_validate(dict(data or {}))

    def stored(self) -> dict[str, Any]:
        """The JSON written to the job row."""
        return self.model_dump(mode="json")
