"""The recorder: every message of a run, written to MCAP (`actgen.record.writer`)."""
