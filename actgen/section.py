"""The base of every config section."""

from pydantic import BaseModel, ConfigDict


class Section(BaseModel):
    """A config section: typed, and unknown keys are an error (a typo never passes silently);
    floats must be finite (a NaN or an infinity is refused like any other impossible value)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)
