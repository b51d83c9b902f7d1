"""The launcher behind deploy/local.sh: every service of a run on one machine, supervised."""
