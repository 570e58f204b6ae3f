#!/usr/bin/env python3
"""Reliability benchmark (issue 14, item 8): release `amp-server` processes driven by `amp load`.

Phases (all by default, or name some):
  saturation   closed-loop saturation S, then open loop at 4 x S for 60 s against a small queue:
               accepted / completed / lost, and how fast refusals come (RESOURCE_EXHAUSTED, the
               gRPC 429)
  disconnects  1,000 streams each dropped after a random number of steps: the server's queue,
               scene and sequence gauges must be back to 0 and every drop counted `cancelled`
  sigterm      SIGTERM while 8 callers stream: every accepted request must complete, exit 0
  failover     two servers, the client balancing with retries; kill -9 of one mid-run: no
               request may be lost
  soak         closed-loop load with 10% disconnects for --soak-s (1,800 s), RSS sampled every
               30 s: growth from the first sample after warm-up to the last

Build first: cargo build --release -p amp-server -p amp-client. The requests are simulator ticks
(1 focal agent, 4 tokens) over the 40 SUMO scenes in ../shared/data. Prints one summary line
per phase and writes the whole record as JSON to --out (default target/reliability.json).
"""

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# The server binary (--server: a baseline build, to compare two commits back to back).
SERVER = [ROOT / "target/release/amp-server"]
AMP = ROOT / "target/release/amp"
SCENES = ROOT / "../shared/data/womd/metrics/sumo40/scenarios.tfrecord"
TICK = ["--focal", "1", "--horizon-tokens", "4"]
# Flags every server gets besides its ports (--server-args).
SERVER_ARGS = []
# Nice value of the load generator (--client-nice): below 0 it gets a core before the server,
# as a load generator on another machine would have its own.
CLIENT_NICE = [0]
# Connections of the load generator to each server (--connections): one HTTP/2 connection
# carries every call, or several stand in for as many simulators.
CONNECTIONS = [1]
# Cores of the servers and of the load generator (--split-cores: the load generator alone on
# the last core, the servers on the others, as if it ran on a machine of its own); None: all.
SERVER_CPUS = [None]
LOAD_CPUS = [None]


def pinned(cpus, nice=0):
    """A preexec_fn that moves the child to `cpus` (when set) at `nice`."""
    def apply():
        if cpus is not None:
            os.sched_setaffinity(0, cpus)
        os.nice(nice)
    return apply


class Server:
    """One amp-server on its own ports, with an admin port for /metrics."""

    def __init__(self, index, *flags):
        # Below the kernel's ephemeral ports (32768-60999 by default): a load generator that
        # keeps calling a stopped server opens thousands of connections, and one of them bound
        # to the port the next server wants would keep that server from starting.
        base = 22000 + 10 * index
        self.grpc, self.http, self.admin = base, base + 1, base + 2
        self.log = open(ROOT / f"target/reliability-server-{index}.log", "w")
        self.process = subprocess.Popen(
            [str(SERVER[0]), "--grpc-addr", f"127.0.0.1:{self.grpc}", "--http-addr",
             f"127.0.0.1:{self.http}", "--admin-addr", f"127.0.0.1:{self.admin}", *SERVER_ARGS,
             *flags],
            stdout=self.log, stderr=subprocess.STDOUT, preexec_fn=pinned(SERVER_CPUS[0]))
        deadline = time.time() + 120
        while time.time() < deadline:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{self.http}/ready", timeout=1)
                return
            except OSError:
                time.sleep(0.5)
        raise RuntimeError(f"server {index} did not become ready (log: {self.log.name})")

    @property
    def endpoint(self):
        return f"http://127.0.0.1:{self.grpc}"

    def metrics(self):
        """Every sample of /metrics as {name{labels}: value}."""
        text = urllib.request.urlopen(f"http://127.0.0.1:{self.admin}/metrics", timeout=5).read()
        samples = {}
        for line in text.decode().splitlines():
            if line and not line.startswith("#"):
                key, _, value = line.rpartition(" ")
                samples[key] = float(value)
        return samples

    def requests_by_outcome(self):
        totals = {}
        for key, value in self.metrics().items():
            match = re.match(r'amp_requests_total\{(.*)\}', key)
            if match:
                outcome = re.search(r'outcome="([^"]*)"', match.group(1)).group(1)
                totals[outcome] = totals.get(outcome, 0) + int(value)
        return totals

    def gauges(self):
        metrics = self.metrics()
        return {name: metrics.get(name, 0.0)
                for name in ("amp_queue_size", "amp_active_scenes", "amp_active_sequences")}

    def rss_mib(self):
        for line in open(f"/proc/{self.process.pid}/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
        return 0.0

    def stop(self, sig=signal.SIGTERM):
        if self.process.poll() is None:
            self.process.send_signal(sig)
        return self.process.wait(timeout=60)


def start_load(endpoints, *args, retries=0):
    """Starts `amp load` (JSON report on stdout) against `endpoints`."""
    command = [str(AMP), "--timeout-ms", "60000", "--retries", str(retries),
               "--connections", str(CONNECTIONS[0])]
    for endpoint in endpoints:
        command += ["--endpoint", endpoint]
    command += ["load", "--scenarios", str(SCENES), *TICK, "--json", *args]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            preexec_fn=pinned(LOAD_CPUS[0], CLIENT_NICE[0]))


def finished(running):
    """The report of a started `amp load`, once it ends."""
    out = running.communicate()[0]
    if running.returncode != 0:
        raise RuntimeError(f"amp load exited {running.returncode}")
    return json.loads(out)


def load(endpoints, *args, retries=0):
    """Runs `amp load`; returns its report."""
    return finished(start_load(endpoints, *args, retries=retries))


def settle(server):
    """The gauges once the server has had a moment to retire what is left."""
    for _ in range(20):
        gauges = server.gauges()
        if not any(gauges.values()):
            break
        time.sleep(0.25)
    return gauges


def saturation():
    server = Server(0, "--queue-capacity", "4")
    closed = load([server.endpoint], "--concurrency", "8", "--duration", "20")
    rate = 4 * closed["throughput_rps"]
    report = load([server.endpoint], "--rate", f"{rate:.2f}", "--duration", "60")
    gauges = settle(server)
    outcomes = server.requests_by_outcome()
    server.stop()
    record = {"saturation_rps": closed["throughput_rps"], "rate_rps": rate, "load": report,
              "server_outcomes": outcomes, "gauges_after": gauges}
    print(f"saturation: S = {closed['throughput_rps']:.2f} req/s; open loop at {rate:.2f} req/s "
          f"for 60 s, queue 4: {report['sent']} sent, {report['accepted']} accepted, "
          f"{report['ok']} completed, {report['lost']} lost; refusals {report['refused_ms']['count']}, "
          f"p50 {report['refused_ms']['p50']:.2f} ms, p99 {report['refused_ms']['p99']:.2f} ms; "
          f"server: {outcomes}; gauges after {gauges}")
    return record


def disconnects():
    server = Server(1)
    report = load([server.endpoint], "--concurrency", "8", "--requests", "1000",
                  "--disconnect", "1")
    gauges = settle(server)
    after = load([server.endpoint], "--concurrency", "2", "--requests", "20")
    outcomes = server.requests_by_outcome()
    server.stop()
    record = {"load": report, "gauges_after": gauges, "server_outcomes": outcomes,
              "afterwards": after}
    print(f"disconnects: {report['disconnected']} streams dropped mid-way ({report['ok']} finished "
          f"before their drop, {report['failed']} failed); gauges after {gauges}; server: "
          f"{outcomes}; then {after['ok']}/{after['sent']} ok")
    return record


def sigterm():
    server = Server(2)
    # The load ends soon after the signal: callers whose server is gone fail at once, again
    # and again, which says nothing more.
    running = start_load([server.endpoint], "--concurrency", "8", "--duration", "12")
    time.sleep(10)
    signalled = time.time()
    code = server.stop()
    drain_s = time.time() - signalled
    report = finished(running)
    record = {"load": report, "exit_code": code, "drain_s": drain_s}
    completed = report["ok"] / max(report["accepted"], 1)
    print(f"sigterm: exit {code} after {drain_s:.2f} s; {report['accepted']} accepted, "
          f"{report['ok']} completed ({100 * completed:.1f}%), {report['lost']} lost; "
          f"errors {report['errors']}")
    return record


def failover():
    a, b = Server(3), Server(4)
    running = start_load([a.endpoint, b.endpoint], "--concurrency", "8", "--duration", "40",
                         retries=4)
    time.sleep(15)
    a.stop(signal.SIGKILL)
    report = finished(running)
    outcomes_b = b.requests_by_outcome()
    b.stop()
    record = {"load": report, "survivor_outcomes": outcomes_b}
    print(f"failover: kill -9 of one of two servers at 15 s: {report['sent']} sent, "
          f"{report['ok']} completed, {report['failed']} failed, {report['lost']} lost; "
          f"errors {report['errors']}; survivor: {outcomes_b}")
    return record


def soak(seconds):
    server = Server(5)
    running = start_load([server.endpoint], "--concurrency", "4", "--duration", str(seconds),
                         "--disconnect", "0.1")
    samples = []
    started = time.time()
    while running.poll() is None:
        samples.append((round(time.time() - started), round(server.rss_mib(), 1)))
        time.sleep(30)
    report = finished(running)
    gauges = settle(server)
    server.stop()
    # RSS moves by tens of MiB from sample to sample as the allocator keeps and returns
    # memory, so growth compares means: the first third after a 2-minute warm-up against the
    # last third, with the least-squares slope over the same span.
    warm = [(t, rss) for t, rss in samples if t >= 120] or samples
    third = max(len(warm) // 3, 1)
    first = sum(r for _, r in warm[:third]) / third
    last = sum(r for _, r in warm[-third:]) / third
    growth = 100 * (last - first) / first
    mean_t = sum(t for t, _ in warm) / len(warm)
    mean_r = sum(r for _, r in warm) / len(warm)
    spread = sum((t - mean_t) ** 2 for t, _ in warm) or 1
    slope = 600 * sum((t - mean_t) * (r - mean_r) for t, r in warm) / spread
    record = {"load": report, "rss_mib": samples, "growth_percent": growth,
              "slope_mib_per_10_min": slope, "gauges_after": gauges}
    print(f"soak: {seconds} s, {report['ok']} completed, {report['disconnected']} dropped, "
          f"{report['lost']} lost; RSS mean {first:.0f} MiB over the first third after 2 min, "
          f"{last:.0f} MiB over the last ({growth:+.1f}%), slope {slope:+.1f} MiB per 10 min, "
          f"max {max(r for _, r in samples):.0f} MiB; gauges after {gauges}")
    return record


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("phases", nargs="*",
                        default=["saturation", "disconnects", "sigterm", "failover", "soak"])
    parser.add_argument("--soak-s", type=int, default=1800)
    parser.add_argument("--out", default=str(ROOT / "target/reliability.json"))
    parser.add_argument("--server", type=Path, default=SERVER[0], help="the amp-server binary")
    parser.add_argument("--server-args", default="", help="more flags for every server")
    parser.add_argument("--client-nice", type=int, default=0,
                        help="nice value of amp load (below 0 needs root)")
    parser.add_argument("--connections", type=int, default=1,
                        help="connections of amp load to each server")
    parser.add_argument("--split-cores", action="store_true",
                        help="the load generator alone on the last core, the servers on the rest")
    args = parser.parse_args()
    if args.split_cores:
        cores = sorted(os.sched_getaffinity(0))
        if len(cores) < 2:
            sys.exit("--split-cores needs at least 2 cores")
        SERVER_CPUS[0], LOAD_CPUS[0] = set(cores[:-1]), {cores[-1]}
    SERVER_ARGS.extend(args.server_args.split())
    CLIENT_NICE[0] = args.client_nice
    CONNECTIONS[0] = args.connections
    SERVER[0] = args.server.resolve()
    for binary in (SERVER[0], AMP):
        if not binary.exists():
            sys.exit(f"{binary} is missing: cargo build --release -p amp-server -p amp-client")
    phases = {"saturation": saturation, "disconnects": disconnects, "sigterm": sigterm,
              "failover": failover, "soak": lambda: soak(args.soak_s)}
    record = {}
    for name in args.phases:
        record[name] = phases[name]()
    Path(args.out).write_text(json.dumps(record, indent=2))


if __name__ == "__main__":
    main()
