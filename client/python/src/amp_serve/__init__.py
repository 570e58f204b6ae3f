"""The Python client of AMP Serve: predictions and closed-loop rollouts over gRPC.

    from amp_serve import Client, rollout_request

    with Client("localhost:50051") as client:
        result = client.rollout(rollout_request(scene, rollouts=8, seed=1))
        for step in client.rollout_stream(rollout_request(scene)):
            ...

The messages are the server's own (`amp.v1`, generated from its protos when this package is
built): `from amp.v1 import prediction_pb2, scene_pb2, service_pb2`.
"""

from .client import AmpError, Client, from_json, rollout_request, to_json

__all__ = ["AmpError", "Client", "from_json", "rollout_request", "to_json"]
