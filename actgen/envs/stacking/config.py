"""Configuration of the stacking environment and its action datasets."""

from actgen.section import Section


class StackingConfig(Section):
    """Not built yet: this environment's issue fills it in."""
