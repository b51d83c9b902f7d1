"""The viewer: the run's messages as a rerun recording, live and in `view.rrd` (`actgen.record.view`)."""
