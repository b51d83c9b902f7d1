"""Configuration of the recommender environment and its action datasets."""

from actgen.section import Section


class RecommenderConfig(Section):
    """Not built yet: this environment's issue fills it in."""
