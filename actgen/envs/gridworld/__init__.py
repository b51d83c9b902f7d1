"""The macro-action lava-crossing grid world (paper §4.1, appendix C.1; spec gridworld.md)."""
