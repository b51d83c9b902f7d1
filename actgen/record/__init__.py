"""Recording: a run's messages to MCAP and back (rotated, salvageable), and the rerun view of them.

No zenoh here: the recorder and viewer services hand this library the payloads they receive,
and `actgen replay` hands it the payloads it reads back, so live and replay share one code path.
"""
