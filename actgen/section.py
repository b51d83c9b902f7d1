"""The base of every config section."""

from pydantic import BaseModel, ConfigDict


class Section(BaseModel):
    """A config section: typed, and unknown keys are an error (a typo never passes silently)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)
