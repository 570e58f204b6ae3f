#!/usr/bin/env python3
"""A simulator in the loop: SUMO drives a city through TraCI, and every 0.5 s of simulated
time this client sends the server every road user's last 11 states (1.1 s at 10 Hz) and asks
for the futures of up to 8 moving ones. Each prediction is scored online against what SUMO
then does (minADE / minFDE over the 6 trajectories at 8 s, next to a constant-velocity
guess), and every call's round-trip time is kept.

    cargo run --release --bin amp-model -- sumo-city --out runs/city --seed 3
    cargo run --release -p amp-server &
    python3 client/examples/sumo_in_the_loop.py --city runs/city --server http://localhost:8080

The map goes up once (`PUT /v1/maps/{id}`, made by `amp-model sumo-city` exactly as the
training maps are); every tick then sends agents only. Needs `traci` and `eclipse-sumo`
(`python3 -m pip install -r requirements.txt`) and nothing else: HTTP through urllib.
"""

import argparse
import collections
import json
import math
import os
import shutil
import sys
import time
import urllib.error
import urllib.request

import traci

HISTORY = 11
FUTURE = 80
STEP = 0.1
TICK_STEPS = 5


def sumo_binary():
    """`sumo` from the eclipse-sumo package (pip may put it off the PATH), else the PATH."""
    try:
        import sumo

        path = os.path.join(sumo.SUMO_HOME, "bin", "sumo")
        if os.path.exists(path):
            return path
    except ImportError:
        pass
    path = shutil.which("sumo")
    if path is None:
        sys.exit("sumo not found: python3 -m pip install -r requirements.txt")
    return path


def start_sumo(city, seed, *options):
    """Starts SUMO on a city written by `amp-model sumo-city`, stepping 0.1 s, under TraCI."""
    traci.start([
        sumo_binary(), "--net-file", os.path.join(city, "net.net.xml"),
        "--route-files", os.path.join(city, "routes.rou.xml"),
        "--additional-files", os.path.join(city, "types.add.xml"),
        "--step-length", str(STEP), "--seed", str(seed),
        "--no-step-log", "--no-warnings", "--duration-log.disable", *options,
    ])


def call(server, method, path, body, timeout):
    """One JSON call; returns (status, parsed body, seconds)."""
    request = urllib.request.Request(
        server + path,
        data=json.dumps(body).encode(),
        method=method,
        headers={"content-type": "application/json", "x-timeout-ms": str(int(timeout * 1000))},
    )
    started = time.perf_counter()
    try:
        with urllib.request.urlopen(request, timeout=timeout + 5) as response:
            payload = json.loads(response.read() or b"null")
            return response.status, payload, time.perf_counter() - started
    except urllib.error.HTTPError as error:
        return error.code, json.loads(error.read() or b"null"), time.perf_counter() - started


class Agent:
    """A road user's recent states and whole observed path."""

    def __init__(self, number, kind, length, width):
        self.number = number
        self.kind = kind
        self.length = length
        self.width = width
        self.history = collections.deque(maxlen=HISTORY)
        self.path = {}

    def observe(self, step, x, y, heading, speed):
        self.history.append((step, x, y, heading, speed))
        self.path[step] = (x, y)

    def states(self, now):
        """The last 11 steps up to `now`, invalid where the agent was not seen."""
        seen = {s[0]: s for s in self.history}
        out = []
        for step in range(now - HISTORY + 1, now + 1):
            s = seen.get(step)
            if s is None:
                out.append({"valid": False})
            else:
                _, x, y, h, v = s
                out.append({"x": x, "y": y, "heading": h, "vx": v * math.cos(h), "vy": v * math.sin(h), "valid": True})
        return out

    def complete(self, now):
        return all(step in self.path for step in range(now - HISTORY + 1, now + 1))


def observe_all(agents, step, numbers):
    """Reads every vehicle and person from SUMO (box centres, headings in radians)."""
    present = set()
    for kind, domain in (("vehicle", traci.vehicle), ("person", traci.person)):
        for sumo_id in domain.getIDList():
            key = kind + ":" + sumo_id
            present.add(key)
            if key not in agents:
                if kind == "person":
                    agent_type, length, width = "AGENT_TYPE_PEDESTRIAN", 0.5, 0.5
                else:
                    bicycle = traci.vehicle.getVehicleClass(sumo_id) == "bicycle"
                    agent_type = "AGENT_TYPE_CYCLIST" if bicycle else "AGENT_TYPE_VEHICLE"
                    length, width = domain.getLength(sumo_id), domain.getWidth(sumo_id)
                numbers[key] = len(numbers) + 1
                agents[key] = Agent(numbers[key], agent_type, length, width)
            agent = agents[key]
            x, y = domain.getPosition(sumo_id)
            heading = math.radians(90.0 - domain.getAngle(sumo_id))
            if kind == "vehicle":
                # SUMO reports the front bumper; the model's boxes are centred.
                x -= math.cos(heading) * agent.length / 2
                y -= math.sin(heading) * agent.length / 2
            agent.observe(step, x, y, heading, domain.getSpeed(sumo_id))
    return present


def focal_agents(agents, present, now, limit):
    """Up to `limit` road users seen for the whole history and moving, vehicles first."""
    order = {"AGENT_TYPE_VEHICLE": 0, "AGENT_TYPE_CYCLIST": 1, "AGENT_TYPE_PEDESTRIAN": 2}
    moving = [
        agents[k] for k in sorted(present)
        if agents[k].complete(now) and agents[k].history[-1][4] > 1.0
    ]
    moving.sort(key=lambda a: (order[a.kind], a.number))
    return moving[:limit]


def percentile(values, q):
    if not values:
        return 0.0
    ordered = sorted(values)
    return ordered[max(1, math.ceil(q * len(ordered))) - 1]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--city", required=True, help="a directory written by `amp-model sumo-city`")
    parser.add_argument("--server", default="http://localhost:8080", help="the server's HTTP address")
    parser.add_argument("--duration", type=float, default=120.0, help="simulated seconds")
    parser.add_argument("--warmup", type=float, default=20.0, help="simulated seconds before the first call")
    parser.add_argument("--max-focal", type=int, default=8)
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds per call")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", action="store_true", help="print the final report as JSON")
    args = parser.parse_args()

    with open(os.path.join(args.city, "map.json")) as f:
        city_map = json.load(f)
    status, reply, _ = call(args.server, "PUT", "/v1/maps/sumo-city", city_map, args.timeout)
    if status != 200:
        sys.exit(f"map upload failed: {status} {reply}")
    print(f"map uploaded: {reply.get('tokens')} tokens", file=sys.stderr)

    start_sumo(args.city, args.seed)
    agents, numbers, pending = {}, {}, []
    latencies, errors, scores = [], collections.Counter(), []
    last_step = int(round(args.duration / STEP))
    warmup = int(round(args.warmup / STEP))
    ticks = 0
    started = time.perf_counter()
    try:
        for step in range(last_step + 1):
            traci.simulationStep()
            present = observe_all(agents, step, numbers)
            if step >= warmup and step % TICK_STEPS == 0 and step + FUTURE <= last_step:
                focal = focal_agents(agents, present, step, args.max_focal)
                if focal:
                    ticks += 1
                    scene = {
                        "sceneId": f"tick-{step}",
                        "agents": [
                            {"id": agents[k].number, "type": agents[k].kind, "length": agents[k].length,
                             "width": agents[k].width, "history": agents[k].states(step)}
                            for k in sorted(present)
                        ],
                        "mapId": "sumo-city",
                        "focalAgentIds": [a.number for a in focal],
                    }
                    status, reply, seconds = call(args.server, "POST", "/v1/predict", {"scene": scene}, args.timeout)
                    latencies.append(seconds * 1000)
                    if status == 200:
                        now = [(a, a.history[-1]) for a in focal]
                        pending.append((step, {a["agentId"]: a["trajectories"] for a in reply["agents"]}, now))
                    else:
                        errors[str(status)] += 1
            # Score every prediction whose 8 s have now been simulated.
            while pending and pending[0][0] + FUTURE <= step:
                at, predicted, focal = pending.pop(0)
                for agent, (_, x0, y0, h0, v0) in focal:
                    future = [agent.path.get(at + t) for t in range(1, FUTURE + 1)]
                    if None in future or agent.number not in predicted:
                        continue
                    ade, fde = [], []
                    for trajectory in predicted[agent.number]:
                        states = trajectory["states"]
                        d = [math.hypot(s.get("x", 0.0) - x, s.get("y", 0.0) - y) for s, (x, y) in zip(states, future)]
                        ade.append(sum(d) / len(d))
                        fde.append(d[-1])
                    cv = math.hypot(x0 + v0 * math.cos(h0) * FUTURE * STEP - future[-1][0],
                                    y0 + v0 * math.sin(h0) * FUTURE * STEP - future[-1][1])
                    scores.append((min(ade), min(fde), cv))
                if ticks and scores:
                    mean = [sum(s[i] for s in scores) / len(scores) for i in range(3)]
                    print(f"t={step * STEP:6.1f} s  calls {len(latencies)}  last {latencies[-1]:7.1f} ms  "
                          f"scored {len(scores)}  minADE {mean[0]:.2f}  minFDE {mean[1]:.2f}  (cv FDE {mean[2]:.2f})",
                          file=sys.stderr)
    finally:
        traci.close()

    mean = lambda i: sum(s[i] for s in scores) / len(scores) if scores else None
    report = {
        "simulated_s": args.duration,
        "wall_s": round(time.perf_counter() - started, 2),
        "ticks": ticks,
        "calls": len(latencies),
        "errors": dict(errors),
        "latency_ms": {q: round(percentile(latencies, v), 1) for q, v in (("p50", 0.5), ("p90", 0.9), ("p99", 0.99))},
        "scored_predictions": len(scores),
        "min_ade_m": mean(0),
        "min_fde_m": mean(1),
        "constant_velocity_fde_m": mean(2),
    }
    if args.json:
        print(json.dumps(report))
    else:
        print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
