#!/usr/bin/env python3
"""The Python client's session when its server is killed: a session of the README's rollout
scene opened on the first of two servers, ticked, the first server killed (SIGKILL, process
PID), and ticked on: the session reopens on the second server and the simulation goes on,
ticks numbered on and no agent jumping.

    python3 tests/scripts/python_session_kill.py FIRST_HOST:PORT SECOND_HOST:PORT PID
"""

import math
import os
import pathlib
import signal
import sys

from amp.v1 import service_pb2
from amp_serve import Client, from_json

ROOT = pathlib.Path(__file__).resolve().parents[2]


def fail(what):
    sys.exit(f"python session kill: {what}")


def main():
    first, second, pid = sys.argv[1], sys.argv[2], int(sys.argv[3])
    rollout = from_json((ROOT / "server/examples/rollout.json").read_text(), service_pb2.RolloutRequest)
    with Client([first, second], timeout=30.0) as client:
        session = client.open_session(service_pb2.OpenSessionRequest(scene=rollout.scene))
        if session.endpoint != first:
            fail(f"opened on {session.endpoint}, not the first server {first}")
        last = None
        for last in session.run(7, lambda tick, answer: []):
            pass
        os.kill(pid, signal.SIGKILL)
        for t in range(8, 16):
            answer = session.tick([])
            if answer.tick != t:
                fail(f"tick {t} answered as {answer.tick}")
            if len(answer.agents) != len(last.agents):
                fail(f"tick {t}: {len(answer.agents)} agents, not {len(last.agents)}")
            for now, before in zip(answer.agents, last.agents):
                step = math.hypot(now.x - before.x, now.y - before.y)
                if not step < 5.0:
                    fail(f"tick {t}: agent {now.agent_id} jumped {step} m")
            last = answer
        if session.reopened != 1 or session.endpoint != second:
            fail(f"reopened {session.reopened} times, on {session.endpoint}")
        session.close()
        print(f"killed at tick 7: reopened once on the second server, ticks 8 to 15 answered")


if __name__ == "__main__":
    main()
