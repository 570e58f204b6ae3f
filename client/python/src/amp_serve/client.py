"""A thin client over the `amp.v1.MotionPredictor` service: one method per call, a deadline per
call, a bearer token, and errors that keep the server's code and message (which names the
field at fault)."""

from __future__ import annotations

from typing import Iterator, Optional, Type, TypeVar, Union

import grpc
from google.protobuf import json_format
from google.protobuf.message import Message

from amp.v1 import prediction_pb2, scene_pb2, service_pb2, service_pb2_grpc

M = TypeVar("M", bound=Message)


class AmpError(Exception):
    """A call the server refused or failed: its gRPC status code (e.g. ``INVALID_ARGUMENT``)
    and its message, which names the offending field and the limit."""

    def __init__(self, code: grpc.StatusCode, message: str):
        super().__init__(f"{code.name}: {message}")
        self.code = code
        self.message = message


def _raised(error: grpc.RpcError) -> AmpError:
    return AmpError(error.code(), error.details() or "")


def from_json(text: str, message: Type[M]) -> M:
    """A message from its proto3 JSON (what the HTTP API and grpcurl read and write)."""
    return json_format.Parse(text, message())


def to_json(message: Message) -> str:
    """A message as proto3 JSON."""
    return json_format.MessageToJson(message)


def rollout_request(
    scene: scene_pb2.Scene,
    rollouts: Optional[int] = None,
    horizon_tokens: Optional[int] = None,
    seed: int = 0,
    temperature: Optional[float] = None,
) -> service_pb2.RolloutRequest:
    """A rollout of `scene` (its `focal_agent_ids` the simulated agents; none named: every
    agent the model drives); unset options take the server's defaults (32 rollouts, 16 tokens,
    temperature 1)."""
    options = prediction_pb2.RolloutOptions(seed=seed)
    if rollouts is not None:
        options.rollouts = rollouts
    if horizon_tokens is not None:
        options.horizon_tokens = horizon_tokens
    if temperature is not None:
        options.temperature = temperature
    return service_pb2.RolloutRequest(scene=scene, options=options)


class Client:
    """A connection to one AMP Serve gRPC endpoint (``host:port``), usable as a context
    manager. ``timeout`` is each call's deadline in seconds (None: none); ``token`` the bearer
    token of a server started with ``--api-keys``."""

    def __init__(
        self,
        target: str = "localhost:50051",
        *,
        timeout: Optional[float] = 30.0,
        token: Optional[str] = None,
    ):
        self._channel = grpc.insecure_channel(
            target,
            options=[("grpc.max_receive_message_length", -1)],
        )
        self._stub = service_pb2_grpc.MotionPredictorStub(self._channel)
        self._timeout = timeout
        self._metadata = [("authorization", f"Bearer {token}")] if token else []

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Closes the connection."""
        self._channel.close()

    def _unary(self, method, request):
        try:
            return method(request, timeout=self._timeout, metadata=self._metadata)
        except grpc.RpcError as error:
            raise _raised(error) from None

    def _stream(self, method, request, event: str):
        try:
            for message in method(request, timeout=self._timeout, metadata=self._metadata):
                kind = message.WhichOneof("event")
                if kind is None:
                    raise AmpError(grpc.StatusCode.UNKNOWN, "the server sent an empty event")
                yield getattr(message, kind)
                if kind == event:
                    return
        except grpc.RpcError as error:
            raise _raised(error) from None
        raise AmpError(grpc.StatusCode.UNKNOWN, f"the stream ended before its {event}")

    def predict(self, request: service_pb2.PredictRequest) -> prediction_pb2.Prediction:
        """Predicts a scene: the final trajectories of its focal agents."""
        return self._unary(self._stub.Predict, request)

    def predict_stream(
        self, request: service_pb2.PredictRequest
    ) -> Iterator[Union[prediction_pb2.StepEvent, prediction_pb2.Prediction]]:
        """Every decoded step (`StepEvent`) as it comes, then the `Prediction`."""
        return self._stream(self._stub.PredictStream, request, "prediction")

    def rollout(self, request: service_pb2.RolloutRequest) -> prediction_pb2.RolloutResult:
        """Rolls a scene forward in closed loop: every rollout of every simulated agent."""
        return self._unary(self._stub.Rollout, request)

    def rollout_stream(
        self, request: service_pb2.RolloutRequest
    ) -> Iterator[Union[prediction_pb2.RolloutStep, prediction_pb2.RolloutResult]]:
        """Every decoded token of every rollout (`RolloutStep`) as it comes, then the
        `RolloutResult`."""
        return self._stream(self._stub.RolloutStream, request, "result")

    def put_map(self, map_id: str, map: scene_pb2.Map) -> service_pb2.PutMapResponse:
        """Stores a map under `map_id`, for scenes that name it instead of sending it."""
        request = service_pb2.PutMapRequest(map_id=map_id, map=map)
        return self._unary(self._stub.PutMap, request)

    def model_info(self) -> service_pb2.ModelInfo:
        """The served model and the limits a request must respect."""
        return self._unary(self._stub.GetModelInfo, service_pb2.GetModelInfoRequest())
