"""The bus is closed to strangers (issue 6): by default it listens on loopback alone and scouts
nothing; the multi-host profile (deploy/zenoh/) admits only clients with a certificate of the run's
CA, and lets only actors publish rollouts and only the learner publish weights, on one machine and
across network namespaces that stand in for separate hosts."""

from __future__ import annotations

import ipaddress
import json
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from actgen.bus.session import effective_settings, open_session, zenoh_config
from actgen.config import BusConfig, load_config
from services.launch.launcher import router_bus
from hosts import free_port, make_certs, namespaces, netns_unavailable

ROOT = Path(__file__).resolve().parents[1]
HOST = Path(__file__).with_name("closed_bus_host.py")
RUN_ID = "closed-bus"
TIMEOUT = 120


def test_default_bus_listens_on_loopback_only_and_scouts_nothing():
    run = load_config("gridworld", "smoke")
    services = effective_settings(zenoh_config(run.bus))
    router = effective_settings(zenoh_config(router_bus("tcp/127.0.0.1:7447", run)))
    for settings in (services, router):
        assert all(endpoint.startswith("tcp/127.0.0.1:") for endpoint in settings["listen"]), settings
        assert settings["multicast_scouting"] is False
    assert services["mode"] == "peer" and services["connect"] == []


def test_an_open_default_session_has_no_socket_beyond_loopback():
    """What the kernel says, not what the config says: this process's sockets once a session with
    the default settings is open: TCP listening on 127.0.0.1 alone, and no UDP (no scouting)."""
    with open_session(BusConfig()):
        listening, udp = _own_sockets()
    assert listening, "the session listens on nothing"
    assert all(ipaddress.ip_address(address).is_loopback for address in listening), listening
    assert udp == []


def _own_sockets() -> tuple[list[str], list[str]]:
    """(addresses of this process's listening TCP sockets, addresses of its UDP sockets)."""
    inodes = set()
    for fd in Path("/proc/self/fd").iterdir():
        target = os.readlink(fd) if fd.is_symlink() else ""
        if target.startswith("socket:["):
            inodes.add(target[len("socket:["):-1])
    listening, udp = [], []
    for table, collected, only_listening in (("tcp", listening, True), ("tcp6", listening, True), ("udp", udp, False), ("udp6", udp, False)):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes and (not only_listening or fields[3] == "0A"):
                collected.append(_address(fields[1].split(":")[0]))
    return listening, udp


def _address(hex_address: str) -> str:
    raw = bytes.fromhex(hex_address)
    if len(raw) == 4:
        return str(ipaddress.IPv4Address(raw[::-1]))
    return str(ipaddress.IPv6Address(b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4))))


def profile_without_certificate(profile: Path, out: Path) -> Path:
    """A client profile that trusts the run's CA but shows no certificate of its own."""
    lines = [line for line in profile.read_text().splitlines() if not re.search(r"connect_private_key|connect_certificate|enable_mtls", line)]
    out.write_text("\n".join(lines) + "\n")
    return out


def profile_with_foreign_certificate(profile: Path, foreign: Path, out: Path) -> Path:
    """A client profile that trusts the run's CA but shows a certificate of another CA."""
    text = profile.read_text()
    for name in ("actor-0.key", "actor-0.pem"):
        text = text.replace(str(profile.parent / name), str(foreign / name))
    out.write_text(text)
    return out


@contextmanager
def router(profile: Path, prefix: tuple[str, ...] = ()) -> Iterator[subprocess.Popen]:
    process = subprocess.Popen([*prefix, sys.executable, "-m", "services.router", "--bus-config", str(profile)], cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = process.stdout.readline()
        assert "serving" in line, line + process.stdout.read()
        yield process
    finally:
        process.terminate()
        process.wait(timeout=30)


def hosts(*commands: list[str]) -> list[dict]:
    """Run closed_bus_host.py processes side by side; their reports."""
    processes = [subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for command in commands]
    reports = []
    for process in processes:
        out, err = process.communicate(timeout=TIMEOUT)
        assert process.returncode == 0, err
        reports.append(json.loads(out))
    return reports


def host(profile: Path, role: str, other: str, prefix: tuple[str, ...] = ()) -> list[str]:
    return [*prefix, sys.executable, str(HOST), str(profile), role, other, RUN_ID]


def assert_roles_enforced(learner: dict, actor: dict) -> None:
    """Each host got the other's permitted messages, and none that its role may not publish."""
    assert learner["connected"] and actor["connected"]
    from_actor = [message for message in learner["received"] if message[1].startswith("actor:")]
    from_learner = [message for message in actor["received"] if message[1].startswith("learner:")]
    assert from_actor == [["rollouts/actor-0", "actor:allowed"], ["metrics/actor/actor-0", "actor:done"]]
    assert from_learner == [["weights", "learner:allowed"], ["metrics/learner/0", "learner:done"]]


def test_mutual_tls_admits_only_the_runs_certificates_and_roles_limit_publishing(tmp_path):
    certs = make_certs(tmp_path / "certs", f"localhost:{free_port()}")
    foreign = make_certs(tmp_path / "foreign", "localhost:1")
    with router(certs / "router.json5"):
        learner, actor, anonymous, impostor = hosts(
            host(certs / "learner.json5", "learner", "actor"),
            host(certs / "actor-0.json5", "actor", "learner"),
            host(profile_without_certificate(certs / "actor-0.json5", tmp_path / "anonymous.json5"), "actor", "learner"),
            host(profile_with_foreign_certificate(certs / "actor-0.json5", foreign, tmp_path / "impostor.json5"), "actor", "learner"),
        )
    assert not anonymous["connected"] and not impostor["connected"]
    assert_roles_enforced(learner, actor)


def test_across_network_namespaces_as_separate_hosts(tmp_path):
    reason = netns_unavailable()
    if reason:
        pytest.skip(reason)
    with namespaces(("router", "learner", "actor", "stranger")) as machines:
        certs = make_certs(tmp_path / "certs", f"{machines.address['router']}:7447")
        with router(certs / "router.json5", machines.prefix("router")):
            learner, actor, stranger = hosts(
                host(certs / "learner.json5", "learner", "actor", machines.prefix("learner")),
                host(certs / "actor-0.json5", "actor", "learner", machines.prefix("actor")),
                host(profile_without_certificate(certs / "actor-0.json5", tmp_path / "anonymous.json5"), "actor", "learner",
                     machines.prefix("stranger")),
            )
    assert not stranger["connected"]
    assert_roles_enforced(learner, actor)
