"""Base pieces of every config schema: strict immutable models and the number types."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field
from pydantic import Strict as NoCoercion

Real = Annotated[float, NoCoercion()]  # a number: an int is taken, true/false and strings are not
Whole = Annotated[int, NoCoercion()]  # a whole number: true/false, 2.5 and strings are not
Positive = Annotated[Real, Field(gt=0)]
NonNegative = Annotated[Real, Field(ge=0)]


class FieldProblem(ValueError):
    """Raised by a validator to blame a specific field path, e.g. ``couplings[0].over_joint``."""

    def __init__(self, field: str, message: str):
        super().__init__(message)
        self.field = field


class Strict(BaseModel):
    """Base schema: unknown keys are errors, numbers are finite, instances are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
