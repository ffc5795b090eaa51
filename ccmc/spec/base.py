"""Base class of every spec model: unknown keys are errors with a did-you-mean."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, model_validator
from pydantic_core import PydanticCustomError

from ccmc.errors import did_you_mean


class Spec(BaseModel):
    """A pydantic model for file content: ``extra="forbid"`` with helpful messages."""

    # allow_inf_nan=False: the loader rejects .inf / .nan, and 'nan' / 'inf' text must not pass as floats
    model_config = ConfigDict(extra="forbid", populate_by_name=True, frozen=False, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any) -> Any:
        if isinstance(data, dict):
            valid = [f.alias or name for name, f in cls.model_fields.items()]
            for key in data:
                if key not in valid and key not in cls.model_fields:
                    raise PydanticCustomError(
                        "unknown_key",
                        "unknown key '{key}'{hint}; valid keys: {valid}",
                        {"key": str(key), "hint": did_you_mean(str(key), valid), "valid": ", ".join(valid)},
                    )
        return data
