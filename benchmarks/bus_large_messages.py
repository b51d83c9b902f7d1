"""What one very large message does to a zenoh bus: does it arrive, does what its sender publishes
next arrive, and how late are other publishers' small messages while it crosses the router?

Processes on loopback, as hosts would be: a router, `--receivers` receivers (subscribed to
everything, client mode, as in deploy/zenoh/), the big sender and a bystander that publishes a
small timestamped message every few milliseconds through the same router. The sender publishes one
message of `--mib` MiB + 1 byte, then `--after` small ones, reliably and with congestion control
BLOCK as actgen's reliable publishers do, and (with `--close`) closes its session at once, as the
fuzzer does. Printed: what arrived, and the bystander's latency before, while and after the big
message crossed. `--rx-limit-mib` sets zenoh's `transport/link/rx/max_message_size` on the router
and the receivers (fragmented messages over it are dropped at the transport). With several
receivers (a run's weights go to five services) the router forwards the big message to one after
the other; a blocked push that waits over zenoh's `wait_before_close` (5 s) closes that transport,
and what was queued behind the big message is lost (run with RUST_LOG=warn to see zenoh say so).

    python benchmarks/bus_large_messages.py --mib 512
    python benchmarks/bus_large_messages.py --mib 512 --close --rx-limit-mib 256
    python benchmarks/bus_large_messages.py --mib 512 --receivers 5
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import statistics
import struct
import time

import zenoh

zenoh.init_log_from_env_or("error")

BYSTANDER_PERIOD = 0.005
"""Seconds between the bystander's messages."""
SETTLE_SECONDS = 1.5
"""For the router to listen and the subscriptions to propagate."""
LISTEN_AFTER_SECONDS = 8.0
"""How long the receiver keeps listening after the sender is done."""
BLOCK = {"congestion_control": zenoh.CongestionControl.BLOCK, "reliability": zenoh.Reliability.RELIABLE}


def open_session(mode: str, endpoint: str, rx_limit: int | None = None) -> zenoh.Session:
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("listen/endpoints" if mode == "router" else "connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    if rx_limit is not None:
        config.insert_json5("transport/link/rx/max_message_size", json.dumps(rx_limit))
    return zenoh.open(config)


def run_router(endpoint: str, rx_limit: int | None, seconds: float) -> None:
    with open_session("router", endpoint, rx_limit):
        time.sleep(seconds)


def run_receiver(endpoint: str, rx_limit: int | None, seconds: float, results) -> None:
    """Records (key, size, arrival time, latency of bystander messages)."""
    with open_session("client", endpoint, rx_limit) as session:
        subscriber = session.declare_subscriber("exp/**", zenoh.handlers.FifoChannel(100_000))
        arrivals, end = [], time.time() + seconds
        while time.time() < end:
            sample = subscriber.try_recv()
            if sample is None:
                time.sleep(0.0005)
                continue
            now, key = time.time(), str(sample.key_expr)
            payload = sample.payload.to_bytes()
            latency = now - struct.unpack("d", payload[:8])[0] if key == "exp/bystander" else 0.0
            arrivals.append((key, len(payload), now, latency))
        results.put(arrivals)


def run_bystander(endpoint: str, seconds: float) -> None:
    with open_session("client", endpoint) as session:
        publisher = session.declare_publisher("exp/bystander", **BLOCK)
        end = time.time() + seconds
        while time.time() < end:
            publisher.put(struct.pack("d", time.time()))
            time.sleep(BYSTANDER_PERIOD)


def run_sender(endpoint: str, mib: int, after: int, close: bool, times) -> None:
    session = open_session("client", endpoint)
    big = session.declare_publisher("exp/big", **BLOCK)
    small = session.declare_publisher("exp/after", **BLOCK)
    payload = bytes(mib * 1024 * 1024 + 1)
    started = time.time()
    big.put(payload)
    for index in range(after):
        small.put(struct.pack("d", float(index)))
    times.put((started, time.time()))
    if not close:
        time.sleep(LISTEN_AFTER_SECONDS)
    session.close()


def percentiles(values: list[float]) -> str:
    if not values:
        return "none arrived"
    ordered = sorted(values)
    p99 = ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))]
    return f"{len(values):5d} messages, median {statistics.median(values):8.1f} ms, p99 {p99:8.1f} ms, max {ordered[-1]:8.1f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mib", type=int, default=512, help="size of the big message, MiB (+1 byte)")
    parser.add_argument("--after", type=int, default=20, help="small messages the sender publishes after it")
    parser.add_argument("--close", action="store_true", help="the sender closes its session as soon as it has published")
    parser.add_argument("--rx-limit-mib", type=int, default=None, help="transport limit on received messages (router and receiver)")
    parser.add_argument("--receivers", type=int, default=1, help="receiver processes, each subscribed to everything")
    parser.add_argument("--port", type=int, default=7461)
    args = parser.parse_args()
    endpoint = f"tcp/127.0.0.1:{args.port}"
    rx_limit = None if args.rx_limit_mib is None else args.rx_limit_mib * 1024 * 1024
    total = SETTLE_SECONDS * 3 + LISTEN_AFTER_SECONDS + 30.0
    context = multiprocessing.get_context("spawn")
    results, times = context.Queue(), context.Queue()
    router = context.Process(target=run_router, args=(endpoint, rx_limit, total + 5))
    router.start()
    time.sleep(SETTLE_SECONDS)
    receivers = [context.Process(target=run_receiver, args=(endpoint, rx_limit, total, results)) for _ in range(args.receivers)]
    bystander = context.Process(target=run_bystander, args=(endpoint, total - SETTLE_SECONDS))
    for process in (*receivers, bystander):
        process.start()
    time.sleep(SETTLE_SECONDS * 2)
    sender = context.Process(target=run_sender, args=(endpoint, args.mib, args.after, args.close, times))
    sender.start()
    started, published = times.get()
    every_arrivals = [results.get() for _ in receivers]
    for process in (sender, bystander, *receivers, router):
        process.join(timeout=10)
        if process.is_alive():
            process.kill()
    print(f"one message of {args.mib} MiB + 1 B through a router on loopback (client sessions, one process each); "
          f"rx limit {args.rx_limit_mib or 1024} MiB; sender {'closes at once' if args.close else 'stays'}; {args.receivers} receiver(s)")
    print(f"  publishing it took {published - started:.2f} s")
    for index, arrivals in enumerate(every_arrivals):
        print(f"  receiver {index}:")
        report(arrivals, started, published, args.after)


def report(arrivals: list, started: float, published: float, after_count: int) -> None:
    """What one receiver got: the big message, the sender's messages after it, the bystander's latency."""
    big = [t for key, _, t, _ in arrivals if key == "exp/big"]
    after = sum(1 for key, *_ in arrivals if key == "exp/after")
    crossed = big[0] if big else published
    phases: dict[str, list[float]] = {"before": [], "while": [], "after": []}
    for key, _, arrived, latency in arrivals:
        if key == "exp/bystander":
            sent = arrived - latency
            phases["before" if sent < started else "while" if sent <= crossed else "after"].append(latency * 1000)
    print(f"    the big message {'arrived %.2f s after it was published' % (big[0] - started) if big else 'did not arrive'}")
    print(f"    the {after_count} small messages the sender published after it: {after} arrived")
    for phase, values in phases.items():
        print(f"    bystander latency {phase:6s}: {percentiles(values)}")


if __name__ == "__main__":
    main()
