"""The Python client of AMP Serve: predictions, closed-loop rollouts and simulator sessions
over gRPC.

    from amp_serve import Client, rollout_request

    with Client("localhost:50051") as client:
        result = client.rollout(rollout_request(scene, rollouts=8, seed=1))
        for step in client.rollout_stream(rollout_request(scene)):
            ...
        session = client.open_session(OpenSessionRequest(scene=scene, caller_agent_ids=[sdc]))
        for answer in session.run(80, lambda tick, last: my_simulator(tick, last)):
            ...

The messages are the server's own (`amp.v1`, generated from its protos when this package is
built): `from amp.v1 import prediction_pb2, scene_pb2, service_pb2`.
"""

from .client import SESSION_KEY_HEADER, TICK_SECONDS, AmpError, Client, Session, from_json, rollout_request, to_json

__all__ = [
    "SESSION_KEY_HEADER",
    "TICK_SECONDS",
    "AmpError",
    "Client",
    "Session",
    "from_json",
    "rollout_request",
    "to_json",
]
