"""Base class of every spec model: unknown keys are errors with a did-you-mean."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationInfo, model_validator
from pydantic_core import PydanticCustomError

from ccmc.errors import did_you_mean
from ccmc.spec.text import MAX_SHOWN, cut


class Spec(BaseModel):
    """A pydantic model for file content: ``extra="forbid"`` with helpful messages."""

    # allow_inf_nan=False: the loader rejects .inf / .nan, and 'nan' / 'inf' text must not pass as floats.
    # strict=True: no coercion between types, for every field of every model at once: a YAML
    # boolean (yes, off, on) is not a number, a number is not a boolean, '1.5' in quotes is text.
    model_config = ConfigDict(extra="forbid", populate_by_name=True, frozen=False, allow_inf_nan=False, strict=True)

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any, info: ValidationInfo) -> Any:
        if isinstance(data, dict):
            valid = [f.alias or name for name, f in cls.model_fields.items()]
            for key in data:
                if key not in valid and key not in cls.model_fields:
                    name = str(key)
                    hint = did_you_mean(name, valid) if len(name) <= MAX_SHOWN and _hint_left(info) else ""
                    raise PydanticCustomError(
                        "unknown_key",
                        "unknown key '{shown}'{hint}; valid keys: {valid}",
                        {"key": name, "shown": cut(name), "hint": hint, "valid": ", ".join(valid)},
                    )
        return data


def _hint_left(info: ValidationInfo) -> bool:
    """True while the validation may still look for a did-you-mean (``context['hints']`` counts down).

    The loader validates with a budget (as many as it lists issues), so that a file with
    thousands of unknown keys does not cost thousands of fuzzy searches.
    """
    context = info.context
    if not isinstance(context, dict) or "hints" not in context:
        return True
    context["hints"] -= 1
    return bool(context["hints"] >= 0)
