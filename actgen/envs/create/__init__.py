"""CREATE, the Chain REAction Tool Environment: place tools so a falling ball pushes a target into a goal.

The physics runs on pymunk 7 in the original's units (reference: shared/reference/
original-create-and-stacking.md); docs/create.md describes the environment, its tools and levels,
the action datasets, and every place it departs from the original.
"""
