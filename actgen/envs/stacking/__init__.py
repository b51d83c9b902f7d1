"""Shape stacking: build the tallest tower from shapes known only from pictures (paper §4.4, appendix C.3; reference §6)."""
