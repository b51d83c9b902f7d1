"""Configuration of the create environment and its action datasets."""

from actgen.section import Section


class CreateConfig(Section):
    """Not built yet: this environment's issue fills it in."""
