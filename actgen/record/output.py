"""Where a rerun recording goes: always an .rrd file, and a live viewer when there is one.

The .rrd is written as `<name>.partial` and renamed when the recording is closed, so an .rrd file
is always complete (a crash leaves the `.partial`; the MCAP files can be replayed instead). A
live viewer is one already running (its URL), or one this module starts on 127.0.0.1 when the
machine has a display.
"""

from __future__ import annotations

import logging
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import rerun as rr

from actgen.errors import UserError
from actgen.record.writer import PARTIAL_SUFFIX

log = logging.getLogger("actgen.record")

APPLICATION_ID = "actgen"
VIEWER_START_SECONDS = 20.0
"""How long a started viewer gets to open its port."""


def viewer_url(port: int) -> str:
    return f"rerun+http://127.0.0.1:{port}/proxy"


def has_display() -> bool:
    """Whether a desktop viewer could open a window here."""
    return sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def rerun_executable() -> str:
    """The `rerun` command of the rerun-sdk installed beside this Python."""
    beside = Path(sys.executable).with_name("rerun")
    if beside.exists():
        return str(beside)
    found = shutil.which("rerun")
    if found is None:
        raise UserError("the `rerun` command of rerun-sdk was not found; is rerun-sdk installed?")
    return found


def _port_open(port: int) -> bool:
    with socket.socket() as probe:
        probe.settimeout(0.2)
        return probe.connect_ex(("127.0.0.1", port)) == 0


def start_viewer(port: int) -> str:
    """The URL of a rerun viewer on 127.0.0.1:`port`, started (detached) unless one is there."""
    if not _port_open(port):
        subprocess.Popen([rerun_executable(), "--port", str(port), "--bind", "127.0.0.1"], stdin=subprocess.DEVNULL,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + VIEWER_START_SECONDS
        while not _port_open(port):
            if time.monotonic() > deadline:
                raise UserError(f"the rerun viewer did not open port {port} within {VIEWER_START_SECONDS:.0f} s")
            time.sleep(0.2)
    return viewer_url(port)


def set_aside(path: Path) -> Path | None:
    """Move an existing `path` (`view.rrd`) to the first free `view.<n>.rrd`, so that a resumed
    run's viewer does not overwrite the recording of the run's earlier part; where it went."""
    if not path.exists():
        return None
    index = 1
    while (kept := path.with_name(f"{path.stem}.{index}{path.suffix}")).exists():
        index += 1
    os.replace(path, kept)
    return kept


class RerunOutput:
    """A recording stream writing `rrd` and, given a URL, streaming to that viewer too."""

    def __init__(self, rrd: str | Path, recording_id: str, url: str | None = None):
        self.rrd = Path(rrd)
        self.partial = self.rrd.with_name(self.rrd.name + PARTIAL_SUFFIX)
        self.url = url
        self.stream = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        self.enabled = self.stream.is_enabled()
        if not self.enabled:
            log.warning("rerun logging is off (RERUN=%s): no recording is written", os.environ.get("RERUN"))
            return
        self.rrd.parent.mkdir(parents=True, exist_ok=True)
        sinks = [rr.FileSink(str(self.partial))]
        if url:
            sinks.append(rr.GrpcSink(url))
        self.stream.set_sinks(*sinks)

    def close(self) -> None:
        """Flush everything to the sinks and give the .rrd its final name."""
        if not self.enabled:
            return
        self.stream.flush()
        self.stream.disconnect()
        os.replace(self.partial, self.rrd)
