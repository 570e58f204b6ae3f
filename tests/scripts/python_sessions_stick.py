#!/usr/bin/env python3
"""The Python client's sessions through a proxy: N sessions of the README's rollout scene opened
on TARGET and ticked 6 times each; prints how often each reopened (0 when every tick reached
the server that opened its session) and each one's last tick.

    python3 tests/scripts/python_sessions_stick.py HOST:PORT N
"""

import pathlib
import sys

from amp.v1 import service_pb2
from amp_serve import Client, from_json

ROOT = pathlib.Path(__file__).resolve().parents[2]


def main():
    target, count = sys.argv[1], int(sys.argv[2])
    rollout = from_json((ROOT / "server/examples/rollout.json").read_text(), service_pb2.RolloutRequest)
    with Client(target) as client:
        request = service_pb2.OpenSessionRequest(scene=rollout.scene)
        sessions = [client.open_session(request) for _ in range(count)]
        for _ in range(6):
            answers = [session.tick([]) for session in sessions]
        print(f"python sessions reopened {[s.reopened for s in sessions]}, "
              f"last ticks {[a.tick for a in answers]}")


if __name__ == "__main__":
    main()
