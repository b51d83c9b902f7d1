"""What the multi-host tests make their hosts of: network namespaces that stand in for separate
hosts (a "router" one with a bridge, and one per other host, each on the bridge through a veth pair
with its own address; the test's own, named after its process id and deleted at the end, also when
it fails), the run's certificates (deploy/zenoh/make-certs.sh), and free loopback ports."""

from __future__ import annotations

import ipaddress
import os
import shutil
import socket
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

NAMESPACE_NET = ipaddress.ip_network("10.231.0.0/24")
COMMAND_SECONDS = 30
MAKE_CERTS = Path(__file__).resolve().parents[1] / "deploy" / "zenoh" / "make-certs.sh"
CERTS_SECONDS = 120


@dataclass(frozen=True)
class Hosts:
    namespace: dict[str, str]
    """Each host's (role's) namespace name."""
    address: dict[str, str]
    """Each host's address on the bridge."""
    interface: dict[str, str]
    """Each host's end of its veth pair, inside its namespace."""

    def prefix(self, role: str) -> tuple[str, ...]:
        """The command prefix that runs a program on `role`'s host."""
        return ("ip", "netns", "exec", self.namespace[role])

    def set_link(self, role: str, up: bool) -> None:
        """Take `role`'s host off the network (its interface down) or put it back."""
        _ip("link", "set", self.interface[role], "up" if up else "down", namespace=self.namespace[role])


def _ip(*args: str, namespace: str | None = None) -> None:
    prefix = ["ip", "netns", "exec", namespace] if namespace else []
    subprocess.run([*prefix, "ip", *args], check=True, capture_output=True, timeout=COMMAND_SECONDS)


@contextmanager
def namespaces(roles: tuple[str, ...]) -> Iterator[Hosts]:
    """One namespace per role; the first role's holds the bridge."""
    tag = os.getpid() % 10000
    names = {role: f"actgen-{os.getpid()}-{role}" for role in roles}
    hosts = Hosts(names, {role: str(NAMESPACE_NET[i + 1]) for i, role in enumerate(roles)},
                  {role: f"ag{tag}h{i}" for i, role in enumerate(roles)})
    made: list[str] = []
    try:
        for name in names.values():
            subprocess.run(["ip", "netns", "add", name], check=True, capture_output=True, timeout=COMMAND_SECONDS)
            made.append(name)
            _ip("link", "set", "lo", "up", namespace=name)
        bridge_ns = names[roles[0]]
        _ip("link", "add", "br0", "type", "bridge", namespace=bridge_ns)
        _ip("link", "set", "br0", "up", namespace=bridge_ns)
        for index, role in enumerate(roles):
            inside, outside = hosts.interface[role], f"ag{tag}b{index}"
            _ip("link", "add", inside, "type", "veth", "peer", "name", outside)
            _ip("link", "set", inside, "netns", names[role])
            _ip("link", "set", outside, "netns", bridge_ns)
            _ip("link", "set", outside, "master", "br0", namespace=bridge_ns)
            _ip("link", "set", outside, "up", namespace=bridge_ns)
            _ip("addr", "add", f"{hosts.address[role]}/{NAMESPACE_NET.prefixlen}", "dev", inside, namespace=names[role])
            _ip("link", "set", inside, "up", namespace=names[role])
        yield hosts
    finally:
        for name in made:
            subprocess.run(["ip", "netns", "delete", name], capture_output=True, timeout=COMMAND_SECONDS)


def netns_unavailable() -> str | None:
    """Why this machine cannot make network namespaces (None if it can)."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        return "needs root and iproute2"
    probe = f"actgen-probe-{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"ip netns is not permitted here: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "delete", probe], capture_output=True)
    return None


def make_certs(directory: Path, router: str, actors: int = 1) -> Path:
    """A run's CA, certificates and zenoh profiles in `directory`, for a router reached at `router`."""
    done = subprocess.run(["bash", str(MAKE_CERTS), str(directory), "--router", router, "--actors", str(actors)],
                          capture_output=True, text=True, timeout=CERTS_SECONDS)
    assert done.returncode == 0, done.stderr
    return directory


def free_port() -> int:
    """A TCP port on loopback that nothing listens on now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]
