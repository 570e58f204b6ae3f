#!/usr/bin/env python3
"""Drives the viewer (`GET /`) in headless Chromium as a person would, and checks what they see.

Usage: viewer_check.py BASE_URL SCREENSHOT [--example-index N] [--file PATH] [--invalid PATH]
                       [--docs] [--session]

Playwright (pip) drives Debian's Chromium ($AMP_CHROMIUM, default /usr/bin/chromium): its own
browser download cannot work here. For the scene chosen (an example by its index in the list, or
a dropped file: a WOMD TFRecord or a PredictRequest JSON) it presses Predict, waits for the
stream to end and checks: one drawn trajectory per returned trajectory, 6 per focal agent, each
starting within 1 px of its agent's box; hovering a focal agent shows it; the replay slider cuts
the paths. Then the screenshot. With --invalid, that request file
is opened and predicted too: the page must show the server's own error, naming the field.
With --docs, `/docs` must render every route and schema of /openapi.json and answer a tried
call. With --session, a session opened over HTTP is followed as it is ticked: the page must draw
every agent at each new tick, moving, until the session is closed and the page says so. Prints one line per check; exits non-zero on the first failure.
"""

import argparse
import json
import math
import os
import sys
import urllib.error
import urllib.request
from pathlib import Path

from playwright.sync_api import sync_playwright

STREAM_TIMEOUT_MS = 180_000
ROOT = Path(__file__).resolve().parents[2]


def distance_to_polygon(point, polygon):
    """0 inside the polygon, else the distance to its nearest edge (screen pixels)."""
    x, y = point
    inside = False
    nearest = math.inf
    for (x1, y1), (x2, y2) in zip(polygon, polygon[1:] + polygon[:1]):
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
        dx, dy = x2 - x1, y2 - y1
        t = max(0.0, min(1.0, ((x - x1) * dx + (y - y1) * dy) / (dx * dx + dy * dy or 1.0)))
        nearest = min(nearest, math.hypot(x - x1 - t * dx, y - y1 - t * dy))
    return 0.0 if inside else nearest


# What a person sees, read from the page: the focal agents, each drawn trajectory's first point
# and each agent box's corners, in screen pixels.
DRAWN = """() => {
  const screen = (el, p) => { const q = p.matrixTransform(el.getScreenCTM()); return [q.x, q.y]; };
  const boxes = {};
  for (const box of document.querySelectorAll('polygon.agent')) {
    boxes[box.dataset.agentId] = [...box.points].map((p) => screen(box, p));
  }
  const trajectories = [...document.querySelectorAll('polyline.trajectory')].map((line) => ({
    agent: line.dataset.agentId, first: screen(line, line.points[0]),
  }));
  const prediction = window.viewer.prediction;
  return {
    focal: (window.viewer.request.scene.focalAgentIds || []).map(String),
    returned: prediction.agents.reduce((n, a) => n + a.trajectories.length, 0),
    boxes, trajectories,
  };
}"""


def wait_for(page, state):
    """Waits until the page reaches `state`; fails with the page's error if it shows one."""
    page.wait_for_function(
        f"['{state}', 'error'].includes(document.body.dataset.state)", timeout=STREAM_TIMEOUT_MS)
    if page.evaluate("document.body.dataset.state") == "error" and state != "error":
        sys.exit(f"the page failed: {page.inner_text('#error')}")


def choose(page, act):
    """Does `act` (which loads a scene) and waits for the scene to be drawn."""
    page.evaluate("document.body.dataset.state = 'choosing'")
    act()
    wait_for(page, "scene")


def predict(page):
    page.evaluate("document.body.dataset.state = 'asked'")
    page.click("#predict")


def check_drawn(page):
    drawn = page.evaluate(DRAWN)
    count, focal = len(drawn["trajectories"]), len(drawn["focal"])
    if count != drawn["returned"] or count != 6 * focal:
        sys.exit(f"{count} trajectories drawn, {drawn['returned']} returned, {focal} focal agents")
    worst = 0.0
    for line in drawn["trajectories"]:
        box = drawn["boxes"].get(line["agent"])
        if box is None:
            sys.exit(f"a trajectory of agent {line['agent']}, who has no box")
        worst = max(worst, distance_to_polygon(line["first"], box))
    if worst > 1.0:
        sys.exit(f"a trajectory starts {worst:.2f} px from its agent's box")
    print(f"drawn: {count} trajectories = 6 x {focal} focal agents, each starting "
          f"{worst:.2f} px or less from its agent's box")


def check_rollout(page):
    """Rolls the scene out: one path per rollout and simulated agent, played by the slider."""
    page.fill("#rollouts", "3")
    page.evaluate("document.body.dataset.state = 'asked'")
    page.click("#rollout")
    wait_for(page, "done")
    drawn = page.evaluate("""() => {
      const result = window.viewer.rollout;
      const lines = [...document.querySelectorAll('#layer-paths polyline.rollout')];
      return {
        rollouts: result.rollouts.length,
        agents: result.rollouts[0].agents.length,
        lines: lines.length,
        points: lines.map((l) => l.points.length),
      };
    }""")
    if drawn["rollouts"] != 3 or drawn["lines"] != 3 * drawn["agents"]:
        sys.exit(f"rollout: {drawn['lines']} paths for {drawn['rollouts']} rollouts "
                 f"of {drawn['agents']} agents")
    if min(drawn["points"]) != 1 + 5 * 16:
        sys.exit(f"rollout paths of {set(drawn['points'])} points, not the current one + 80")
    page.eval_on_selector("#step", "s => { s.value = 2; s.dispatchEvent(new Event('input')); }")
    shown = page.eval_on_selector_all("polyline.rollout", "ls => ls.map(l => l.points.length)")
    if set(shown) != {1 + 5 * 2}:
        sys.exit(f"at 1.0 s the rollouts show {set(shown)} points, not 11")
    print(f"rollout: {drawn['lines']} paths = 3 rollouts x {drawn['agents']} agents, "
          f"replayed to 1.0 s by the slider")


def check_docs(page, base):
    """`/docs` renders every operation and schema of the document, with no network."""
    with urllib.request.urlopen(base + "/openapi.json", timeout=30) as answer:
        document = json.load(answer)
    operations = sum(len([m for m in item if m != "parameters"])
                     for item in document["paths"].values())
    schemas = len(document["components"]["schemas"])
    page.goto(base + "/docs")
    page.wait_for_function("document.body.dataset.state === 'ready'", timeout=30_000)
    routes = page.locator("details[id^=route-]").count()
    shown = page.locator("details[id^=schema-]").count()
    if (routes, shown) != (operations, schemas):
        sys.exit(f"/docs shows {routes} routes and {shown} schemas of {operations} and {schemas}")
    page.click("summary:has-text('/v1/model')")
    page.locator("details[open] button:has-text('Send')").click()
    page.wait_for_function("[...document.querySelectorAll('details[open] pre')]"
                           ".some((p) => p.textContent.startsWith('200'))", timeout=30_000)
    print(f"/docs: {routes} routes and {shown} schemas rendered; GET /v1/model tried: 200")


def check_hover_and_replay(page):
    """Hovering a focal agent names it with its speed and its trajectories' probabilities;
    the replay slider at token 1 cuts every trajectory to the agent plus one token's states."""
    box = page.locator("polygon.agent.focal").first
    agent = box.get_attribute("data-agent-id")
    box.hover(force=True)
    tip = page.inner_text("#tooltip")
    if f"agent {agent}" not in tip or "km/h" not in tip or tip.count("%") != 6:
        sys.exit(f"hovering agent {agent} shows {tip!r}")
    page.eval_on_selector("#step", "s => { s.value = 1; s.dispatchEvent(new Event('input')); }")
    lengths = page.eval_on_selector_all("polyline.trajectory", "ls => ls.map(l => l.points.length)")
    if set(lengths) != {6}:
        sys.exit(f"at token 1 the trajectories have {sorted(set(lengths))} points, not 1 + 5")
    page.eval_on_selector("#step", "s => { s.value = s.max; s.dispatchEvent(new Event('input')); }")
    print(f"hover: agent {agent} with 6 probabilities; replay at token 1: 1 + 5 points each")


def http(base, method, path, body=None):
    """One JSON call to the server; its parsed answer."""
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(base + path, data=data, method=method,
                                     headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=60) as response:
        return json.loads(response.read())


def check_follow(page, base):
    """Follows a live session: every agent drawn at each tick, the model's agents moving, and
    the page saying so when the session closes."""
    request = json.loads((ROOT / "server/examples/predict.json").read_text())
    scene = request["scene"]
    scene.pop("focalAgentIds", None)
    session = http(base, "POST", "/v1/sessions", {"scene": scene})
    page.goto(base + "/")
    wait_for(page, "scene")
    sid, model = session["sessionId"], [str(a) for a in session["modelAgentIds"]]
    page.fill("#session", sid)
    page.evaluate("document.body.dataset.state = 'asked'")
    page.click("#follow")
    wait_for(page, "following")
    boxes = "() => Object.fromEntries([...document.querySelectorAll('polygon.agent')]" \
        ".map((b) => [b.dataset.agentId, b.getAttribute('points')]))"
    first = page.evaluate(boxes)
    if page.eval_on_selector_all("polyline.map", "ls => ls.length") == 0:
        sys.exit("following: the session's map is not drawn")
    for tick in range(1, 13):
        http(base, "POST", f"/v1/sessions/{sid}/ticks", {"tick": tick})
        page.wait_for_function(f"document.getElementById('status').textContent.includes('tick {tick}:')",
                               timeout=30_000)
    last = page.evaluate(boxes)
    focal = page.eval_on_selector_all("polygon.agent.focal", "bs => bs.map((b) => b.dataset.agentId)")
    if sorted(focal) != sorted(model) or not set(model) <= set(last):
        sys.exit(f"following: model agents {model}, drawn focal {focal}, drawn {sorted(last)}")
    moved = [a for a in model if first.get(a) != last.get(a)]
    if not moved:
        sys.exit("following: no model agent moved in 12 ticks")
    http(base, "DELETE", f"/v1/sessions/{sid}")
    wait_for(page, "error")
    shown = page.inner_text("#error")
    if "unknown session" not in shown or sid not in shown:
        sys.exit(f"following a closed session shows {shown!r}")
    print(f"session: followed 12 ticks, {len(moved)} of {len(model)} model agents moved; "
          "closed, the page says so")


def server_error(base, path):
    """The error the server itself gives for the request in `path`."""
    with open(path, "rb") as f:
        body = f.read()
    request = urllib.request.Request(base + "/v1/predict", data=body,
                                     headers={"Content-Type": "application/json"})
    try:
        urllib.request.urlopen(request, timeout=60)
    except urllib.error.HTTPError as e:
        return json.loads(e.read())["error"]
    sys.exit(f"{path} was predicted: it was meant to be invalid")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("base")
    parser.add_argument("screenshot")
    parser.add_argument("--example-index", type=int, default=0)
    parser.add_argument("--file")
    parser.add_argument("--invalid")
    parser.add_argument("--docs", action="store_true", help="check /docs too")
    parser.add_argument("--session", action="store_true", help="follow a live session too")
    args = parser.parse_args()
    chromium = os.environ.get("AMP_CHROMIUM", "/usr/bin/chromium")
    if not os.path.exists(chromium):
        sys.exit(f"no Chromium at {chromium}: apt-get install chromium (or set AMP_CHROMIUM)")
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1280, "height": 860})
        page.goto(args.base + "/")
        wait_for(page, "scene")
        options = page.eval_on_selector_all("#example option", "os => os.map(o => o.value)")
        print(f"examples offered: {options}")
        if args.file:
            choose(page, lambda: page.set_input_files("#file", args.file))
        else:
            choose(page, lambda: page.select_option("#example", options[args.example_index]))
        scene = page.evaluate("window.viewer.request.scene.sceneId")
        predict(page)
        wait_for(page, "done")
        print(f"scene {scene}: streamed to the end ({page.inner_text('#status')})")
        check_drawn(page)
        check_hover_and_replay(page)
        page.screenshot(path=args.screenshot)
        check_rollout(page)
        print(f"screenshot: {args.screenshot}")
        if args.invalid:
            expected = server_error(args.base, args.invalid)
            choose(page, lambda: page.set_input_files("#file", args.invalid))
            predict(page)
            wait_for(page, "error")
            shown = page.inner_text("#error")
            wanted = f"{expected['status']} {expected['code']}: {expected['message']}"
            if wanted not in shown or f"(field: {expected['field']})" not in shown:
                sys.exit(f"the page shows {shown!r}, the server said {expected}")
            print(f"invalid request: the page shows the server's error naming {expected['field']}")
        if args.docs:
            check_docs(page, args.base)
        if args.session:
            check_follow(page, args.base)
        browser.close()


if __name__ == "__main__":
    main()
