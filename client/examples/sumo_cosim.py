#!/usr/bin/env python3
"""SUMO driving among model traffic: SUMO drives a city through TraCI, and after a warm-up one
vehicle (the ego) stays SUMO's while the model drives the vehicles and cyclists around it
through one session of the server (gRPC, `amp_serve.Session`): every 0.1 s the states of the
agents SUMO drives go up, the model's agents' states come back and are put into SUMO (TraCI
`moveToXY`), so SUMO's traffic reacts to them and they to the ego. The same run with SUMO
driving everyone is the reference: same city, seed, warm-up, ego and agents.

    cargo run --release --bin amp-model -- sumo-city --out runs/city --seed 3
    cargo run --release -p amp-server &
    python3 client/examples/sumo_cosim.py --city runs/city --server localhost:50051 --duration 300

SUMO keeps the ego and the pedestrians near it at the opening: they are the session's caller
agents, their states sent every tick (SUMO 1.28 closes the connection on `person.moveToXY`, so
the model cannot place pedestrians in SUMO). Road users that come within `--radius` of the ego
later join the session as caller agents (SUMO drives them, the model sees them), and caller
agents that SUMO removes or that drive beyond 1.25 x `--radius` leave it, both every
`--join-every` seconds (each change re-anchors the session; 0: the opening's agents only). A
caller agent that SUMO teleports (over 5 m in a tick) stays where it was last sent.

Prints, per run, over the ego and the agents the model drives in the model run: the share of
them that collided (oriented boxes overlapping) with an agent of the session's opening, and
with anyone;
the share of their vehicle ticks off the road (box centre over 2.5 m from every lane centre of
the map); progress (mean speed, and the ego's distance); and the wall time per tick (the whole
loop, and the session's tick alone). Needs `traci`, `eclipse-sumo` and the Python client
(`python3 -m pip install -r requirements.txt`).
"""

import argparse
import json
import math
import os
import sys
import time

import traci

from amp.v1 import scene_pb2, service_pb2
from amp_serve import Client, from_json
from sumo_in_the_loop import HISTORY, STEP, observe_all, percentile, start_sumo

# A vehicle whose box centre is farther than this from every lane centre is off the road.
OFF_ROAD_M = 2.5
# A caller agent that moves farther than this in one tick was teleported by SUMO: it is held.
MAX_CALLER_STEP_M = 5.0
# Grid cell of the spatial look-ups, metres: larger than any box's half diagonal and OFF_ROAD_M.
CELL = 8.0


def cell(x, y):
    return int(math.floor(x / CELL)), int(math.floor(y / CELL))


def neighbours(grid, x, y):
    """What `grid` holds in the 3 x 3 cells around (x, y)."""
    cx, cy = cell(x, y)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            yield from grid.get((cx + dx, cy + dy), ())


def lane_grid(city_map):
    """Every lane centre point of the map (0.5 m apart), by grid cell."""
    grid = {}
    for polyline in city_map.polylines:
        if polyline.type not in (1, 2, 3, 4):
            continue
        points = polyline.points
        for i in range(0, len(points) - 1, 2):
            grid.setdefault(cell(points[i], points[i + 1]), []).append((points[i], points[i + 1]))
    return grid


def off_road(lanes, x, y):
    return all(math.hypot(px - x, py - y) > OFF_ROAD_M for px, py in neighbours(lanes, x, y))


def corners(x, y, heading, length, width):
    c, s = math.cos(heading), math.sin(heading)
    return [
        (x + c * dl - s * dw, y + s * dl + c * dw)
        for dl, dw in ((length / 2, width / 2), (length / 2, -width / 2), (-length / 2, -width / 2), (-length / 2, width / 2))
    ]


def overlap(a, b):
    """Whether two oriented boxes (x, y, heading, length, width) overlap (separating axes)."""
    ca, cb = corners(*a), corners(*b)
    for heading in (a[2], a[2] + math.pi / 2, b[2], b[2] + math.pi / 2):
        ux, uy = math.cos(heading), math.sin(heading)
        pa = [px * ux + py * uy for px, py in ca]
        pb = [px * ux + py * uy for px, py in cb]
        if max(pa) < min(pb) or max(pb) < min(pa):
            return False
    return True


def remaining_route(vehicle):
    """Metres of route a SUMO vehicle has left."""
    route = traci.vehicle.getRoute(vehicle)
    index = traci.vehicle.getRouteIndex(vehicle)
    return sum(traci.lane.getLength(edge + "_0") for edge in route[index:])


def keep_driving(ego_id, edges, step):
    """Gives the ego a new destination before it arrives, so it drives the whole run."""
    route = traci.vehicle.getRoute(ego_id)
    if traci.vehicle.getRouteIndex(ego_id) >= len(route) - 2:
        target = edges[(step * 7919) % len(edges)]
        try:
            traci.vehicle.changeTarget(ego_id, target)
        except traci.TraCIException:
            pass


def choose(agents, present, now, count, radius):
    """The ego (the moving passenger car with the longest route left), the `count` vehicles
    and cyclists nearest it within `radius` and the pedestrians within `radius`, each seen for
    the whole history."""
    seen = [k for k in sorted(present) if agents[k].complete(now)]
    cars = [k for k in seen if agents[k].kind == "AGENT_TYPE_VEHICLE" and agents[k].history[-1][4] > 1.0]
    if not cars:
        sys.exit("no moving vehicle after the warm-up: lengthen --warmup")
    ego = max(cars, key=lambda k: (remaining_route(k.split(":", 1)[1]), k))
    ex, ey = agents[ego].history[-1][1:3]
    near = sorted(
        (math.hypot(agents[k].history[-1][1] - ex, agents[k].history[-1][2] - ey), k) for k in seen if k != ego
    )
    near = [k for d, k in near if d <= radius]
    walking = [k for k in near if agents[k].kind == "AGENT_TYPE_PEDESTRIAN"]
    return ego, [k for k in near if k not in walking][:count], walking


def agent_json(agent, now):
    """A road user as the API's `Agent`, with its last 1.1 s up to `now`."""
    return {"id": agent.number, "type": agent.kind, "length": agent.length, "width": agent.width,
            "history": agent.states(now)}


def scene_of(agents, keys, now):
    return {
        "sceneId": f"cosim-{now}",
        "mapId": "sumo-city",
        "agents": [agent_json(agents[k], now) for k in keys],
    }


def roster_change(agents, present, now, ego, callers, members, radius, room):
    """Who joins the session now as a caller agent (road users within `radius` of the ego seen
    for the whole history, nearest first, at most `room` more than leave) and which caller
    agents leave it (gone from SUMO, or beyond 1.25 x `radius`; never the ego)."""
    ex, ey = agents[ego].history[-1][1:3]

    def distance(k):
        return math.hypot(agents[k].history[-1][1] - ex, agents[k].history[-1][2] - ey)

    leaving = [k for k in callers if k != ego and (k not in present or distance(k) > 1.25 * radius)]
    candidates = sorted(
        (distance(k), k) for k in present if k not in members and agents[k].complete(now)
    )
    joining = [k for d, k in candidates if d <= radius][: max(room + len(leaving), 0)]
    return joining, leaving


def put_into_sumo(key, agent, state):
    """Moves a SUMO vehicle to a model state (by its front bumper, as SUMO places them);
    nothing when SUMO no longer has it."""
    x = state.x + math.cos(state.heading) * agent.length / 2
    y = state.y + math.sin(state.heading) * agent.length / 2
    angle = 90.0 - math.degrees(state.heading)
    try:
        traci.vehicle.moveToXY(key.split(":", 1)[1], "", -1, x, y, angle=angle, keepRoute=2)
    except traci.TraCIException:
        pass


def run(args, model_drives, city_map, lanes):
    """One run; returns its report."""
    # SUMO's own collision handling off: collisions are counted here, for both runs alike.
    start_sumo(args.city, args.seed, "--collision.action", "none")
    agents, numbers = {}, {}
    warmup = int(round(args.warmup / STEP))
    ticks = int(round(args.duration / STEP))
    loop_ms, tick_ms = [], []
    try:
        for step in range(warmup + 1):
            traci.simulationStep()
            present = observe_all(agents, step, numbers)
        edges = [e for e in traci.edge.getIDList() if not e.startswith(":")]
        ego, chosen, walking = choose(agents, present, warmup, args.agents, args.radius)
        ego_id = ego.split(":", 1)[1]
        scored = [ego] + chosen
        callers = [ego] + walking
        opening = set(callers + chosen)
        join_ticks = int(round(args.join_every / STEP))
        joined = left = 0
        session = None
        if model_drives:
            client = Client(args.server, timeout=args.timeout)
            client.put_map("sumo-city", city_map)
            request = from_json(
                json.dumps({"scene": scene_of(agents, callers + chosen, warmup),
                            "callerAgentIds": [agents[k].number for k in callers],
                            "options": {"seed": str(args.seed)}}),
                service_pb2.OpenSessionRequest,
            )
            request.scene.focal_agent_ids.extend(agents[k].number for k in chosen)
            session = client.open_session(request)
            by_number = {agents[k].number: k for k in chosen}
            sent = {}
            for k in callers:
                _, x, y, heading, _ = agents[k].history[-1]
                sent[k] = service_pb2.TickState(agent_id=agents[k].number, x=x, y=y, heading=heading)
        collided, collided_in_session, off_ticks, vehicle_ticks = set(), set(), 0, 0
        travelled = {k: 0.0 for k in scored}
        alive_ticks = 0
        last = {k: agents[k].history[-1][1:3] for k in scored}
        started = time.perf_counter()
        for t in range(1, ticks + 1):
            step = warmup + t
            began = time.perf_counter()
            traci.simulationStep()
            keep_driving(ego_id, edges, step)
            present = observe_all(agents, step, numbers)
            # Every road user's box at this tick: SUMO's, and the model's answers for its agents.
            boxes = {}
            for k in present:
                _, x, y, heading, _ = agents[k].history[-1]
                boxes[k] = (x, y, heading, agents[k].length, agents[k].width)
            if ego not in present:
                sys.exit(f"the ego left SUMO at tick {t}")
            if session is not None:
                joining, leaving = [], []
                if join_ticks and t % join_ticks == 0:
                    room = args.max_agents - len(callers) - len(chosen)
                    joining, leaving = roster_change(
                        agents, present, step, ego, callers, set(callers + chosen), args.radius, room
                    )
                callers = [k for k in callers if k not in leaving]
                for k in callers:
                    _, x, y, heading, _ = agents[k].history[-1]
                    before = sent[k]
                    # A caller agent teleported by SUMO stays where it was.
                    if math.hypot(x - before.x, y - before.y) <= MAX_CALLER_STEP_M:
                        sent[k] = service_pb2.TickState(agent_id=agents[k].number, x=x, y=y, heading=heading)
                mine = [sent[k] for k in callers]
                appeared = [
                    service_pb2.AppearingAgent(
                        agent=from_json(json.dumps(agent_json(agents[k], step)), scene_pb2.Agent),
                        caller_drives=True,
                    )
                    for k in joining
                ]
                asked = time.perf_counter()
                answer = session.tick(mine, appeared=appeared, left=[agents[k].number for k in leaving])
                tick_ms.append((time.perf_counter() - asked) * 1000)
                for k in joining:
                    _, x, y, heading, _ = agents[k].history[-1]
                    sent[k] = service_pb2.TickState(agent_id=agents[k].number, x=x, y=y, heading=heading)
                callers += joining
                joined += len(joining)
                left += len(leaving)
                for state in answer.agents:
                    key = by_number[state.agent_id]
                    agent = agents[key]
                    boxes[key] = (state.x, state.y, state.heading, agent.length, agent.width)
                    put_into_sumo(key, agent, state)
            loop_ms.append((time.perf_counter() - began) * 1000)
            grid = {}
            for k, box in boxes.items():
                grid.setdefault(cell(box[0], box[1]), []).append(k)
            for k in scored:
                if k not in boxes:
                    continue
                box = boxes[k]
                alive_ticks += 1
                travelled[k] += math.hypot(box[0] - last[k][0], box[1] - last[k][1])
                last[k] = box[:2]
                hit = [o for o in neighbours(grid, box[0], box[1]) if o != k and overlap(box, boxes[o])]
                if hit:
                    collided.add(k)
                if any(o in opening for o in hit):
                    collided_in_session.add(k)
                if agents[k].kind != "AGENT_TYPE_PEDESTRIAN":
                    vehicle_ticks += 1
                    off_ticks += off_road(lanes, box[0], box[1])
        wall = time.perf_counter() - started
    finally:
        traci.close()
    if session is not None:
        session.close()
        client.close()
    report = {
        "driven_by": "model" if model_drives else "sumo",
        "ticks": ticks,
        "agents": len(chosen),
        "pedestrians": len(walking),
        "collided_in_session": round(len(collided_in_session) / len(scored), 4),
        "collided": round(len(collided) / len(scored), 4),
        "off_road": round(off_ticks / max(vehicle_ticks, 1), 4),
        "mean_speed_mps": round(sum(travelled.values()) / max(alive_ticks * STEP, STEP), 3),
        "ego_distance_m": round(travelled[ego], 1),
        "ms_per_tick": {"p50": round(percentile(loop_ms, 0.5), 2), "p99": round(percentile(loop_ms, 0.99), 2)},
        "wall_s": round(wall, 2),
    }
    if session is not None:
        report["session_tick_ms"] = {"p50": round(percentile(tick_ms, 0.5), 2), "p99": round(percentile(tick_ms, 0.99), 2)}
        report["reopened"] = session.reopened
        report["joined"] = joined
        report["left"] = left
    return report


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--city", required=True, help="a directory written by `amp-model sumo-city`")
    parser.add_argument("--server", default="localhost:50051", help="the server's gRPC host:port")
    parser.add_argument("--duration", type=float, default=300.0, help="simulated seconds after the warm-up")
    parser.add_argument("--warmup", type=float, default=60.0, help="simulated seconds of SUMO alone first")
    parser.add_argument("--agents", type=int, default=31, help="vehicles and cyclists the model drives")
    parser.add_argument("--radius", type=float, default=150.0, help="metres around the ego they are chosen in")
    parser.add_argument("--join-every", type=float, default=1.0,
                        help="seconds between changes of the session's caller agents (0: never)")
    parser.add_argument("--max-agents", type=int, default=64, help="the session's agents at most")
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds per call")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", action="store_true", help="print the reports as one JSON line")
    args = parser.parse_args()
    if args.warmup < HISTORY * STEP:
        sys.exit(f"--warmup: at least {HISTORY * STEP:.1f} s, the history a session opens with")

    with open(os.path.join(args.city, "map.json")) as f:
        city_map = from_json(f.read(), scene_pb2.Map)
    lanes = lane_grid(city_map)
    reports = [run(args, False, city_map, lanes), run(args, True, city_map, lanes)]
    if args.json:
        print(json.dumps(reports))
        return
    print(f"{'driven by':10} {'agents':>6} {'collided: session':>17} {'anyone':>7} {'off-road':>9} {'m/s':>6} "
          f"{'ego m':>7} {'ms/tick p50':>11} {'p99':>6} {'tick p50':>8} {'p99':>6}")
    for r in reports:
        session = r.get("session_tick_ms", {"p50": float("nan"), "p99": float("nan")})
        print(f"{r['driven_by']:10} {r['agents']:>6} {r['collided_in_session']:>17.3f} {r['collided']:>7.3f} "
              f"{r['off_road']:>9.3f} "
              f"{r['mean_speed_mps']:>6.2f} {r['ego_distance_m']:>7.1f} {r['ms_per_tick']['p50']:>11.2f} "
              f"{r['ms_per_tick']['p99']:>6.2f} {session['p50']:>8.2f} {session['p99']:>6.2f}")


if __name__ == "__main__":
    main()
