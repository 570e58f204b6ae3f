"""A thin client over the `amp.v1.MotionPredictor` service: one method per call, a deadline per
call, a bearer token, and errors that keep the server's code and message (which names the
field at fault)."""

from __future__ import annotations

import secrets
from typing import Callable, Iterable, Iterator, List, Optional, Sequence, Type, TypeVar, Union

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
    """A connection to AMP Serve gRPC endpoints (``host:port``, or several of them: replicas of
    one model), usable as a context manager. Calls go to one endpoint; when it cannot be
    reached (UNAVAILABLE) a call is tried once on each other endpoint, and the one that answered
    is used from then on. A session sticks to the endpoint that opened it. ``timeout`` is each
    call's deadline in seconds (None: none); ``token`` the bearer token of a server started
    with ``--api-keys``."""

    def __init__(
        self,
        target: Union[str, Sequence[str]] = "localhost:50051",
        *,
        timeout: Optional[float] = 30.0,
        token: Optional[str] = None,
    ):
        targets = [target] if isinstance(target, str) else list(target)
        if not targets:
            raise ValueError("target: give at least one host:port")
        self.targets: List[str] = targets
        self._channels = [
            grpc.insecure_channel(t, options=[("grpc.max_receive_message_length", -1)])
            for t in targets
        ]
        self._stubs = [service_pb2_grpc.MotionPredictorStub(c) for c in self._channels]
        self._current = 0
        self._timeout = timeout
        self._metadata = [("authorization", f"Bearer {token}")] if token else []

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Closes every connection."""
        for channel in self._channels:
            channel.close()

    def _on(self, endpoint: int, name: str, request, extra: Sequence = ()):
        """One unary call ``name`` on endpoint number ``endpoint``, ``extra`` metadata added."""
        method = getattr(self._stubs[endpoint], name)
        try:
            return method(request, timeout=self._timeout, metadata=self._metadata + list(extra))
        except grpc.RpcError as error:
            raise _raised(error) from None

    def _unary(self, name: str, request, extra: Sequence = ()):
        """One unary call on the current endpoint, or on the next ones while it is unreachable;
        answers ``(endpoint, answer)``."""
        for step in range(len(self._stubs)):
            endpoint = (self._current + step) % len(self._stubs)
            try:
                answer = self._on(endpoint, name, request, extra)
            except AmpError as error:
                if error.code != grpc.StatusCode.UNAVAILABLE or step == len(self._stubs) - 1:
                    raise
                continue
            self._current = endpoint
            return endpoint, answer
        raise AssertionError("unreachable: the last endpoint answers or raises")

    def _stream(self, name: str, request, event: str):
        method = getattr(self._stubs[self._current], name)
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
        return self._unary("Predict", request)[1]

    def predict_stream(
        self, request: service_pb2.PredictRequest
    ) -> Iterator[Union[prediction_pb2.StepEvent, prediction_pb2.Prediction]]:
        """Every decoded step (`StepEvent`) as it comes, then the `Prediction`."""
        return self._stream("PredictStream", request, "prediction")

    def rollout(self, request: service_pb2.RolloutRequest) -> prediction_pb2.RolloutResult:
        """Rolls a scene forward in closed loop: every rollout of every simulated agent."""
        return self._unary("Rollout", request)[1]

    def rollout_stream(
        self, request: service_pb2.RolloutRequest
    ) -> Iterator[Union[prediction_pb2.RolloutStep, prediction_pb2.RolloutResult]]:
        """Every decoded token of every rollout (`RolloutStep`) as it comes, then the
        `RolloutResult`."""
        return self._stream("RolloutStream", request, "result")

    def put_map(self, map_id: str, map: scene_pb2.Map) -> service_pb2.PutMapResponse:
        """Stores a map under `map_id`, for scenes that name it instead of sending it."""
        request = service_pb2.PutMapRequest(map_id=map_id, map=map)
        return self._unary("PutMap", request)[1]

    def model_info(self) -> service_pb2.ModelInfo:
        """The served model and the limits a request must respect."""
        return self._unary("GetModelInfo", service_pb2.GetModelInfoRequest())[1]

    def open_session(self, request: service_pb2.OpenSessionRequest) -> "Session":
        """Opens a simulator session: the model drives ``request.scene.focal_agent_ids`` (every
        drivable agent the caller does not drive when empty), the caller
        ``request.caller_agent_ids``."""
        return Session(self, request)


#: Seconds between two ticks of a session.
TICK_SECONDS = 0.1

#: The metadata key of a session's affinity key: one random value sent with every call of the
#: session, reopens included, so that an L7 proxy hashing it consistently sends them all to the
#: same server (``deploy/proxy/``).
SESSION_KEY_HEADER = "x-amp-session-key"

# Codes after which a tick's session is gone from its server, or the server could not be asked.
_LOST = {
    grpc.StatusCode.NOT_FOUND,
    grpc.StatusCode.INTERNAL,
    grpc.StatusCode.UNAVAILABLE,
}


class Session:
    """A simulator session (``Client.open_session``): ``tick`` sends where the caller's agents
    are now and answers where the model's are at the same tick; ``run`` is the whole tick loop.

    Its ticks go to the endpoint that opened it (``endpoint``). When that server loses the
    session (it restarted, or the idle timeout closed it) or cannot be reached, the session
    reopens itself once per tick from what it keeps, the scene's last 1.1 s (the caller's
    agents as sent, the model's as answered), on the same endpoint or, if that one is
    unreachable, the next; and sends the tick again, numbering ticks on as before.
    ``reopened`` counts the times. Every call carries the session's affinity key ``key``
    (metadata ``x-amp-session-key``), for a proxy in front of several servers."""

    def __init__(self, client: Client, request: service_pb2.OpenSessionRequest):
        self._client = client
        self.key = secrets.token_hex(16)
        self._keyed = [(SESSION_KEY_HEADER, self.key)]
        self._request = service_pb2.OpenSessionRequest()
        self._request.CopyFrom(request)
        self._window = scene_pb2.Scene()
        self._window.CopyFrom(request.scene)
        self.tick_count = 0
        self.reopened = 0
        self._offset = 0
        opened = self._open(self._request)
        self.caller_agent_ids: List[int] = list(opened.caller_agent_ids)
        self.model_agent_ids: List[int] = list(opened.model_agent_ids)

    @property
    def session_id(self) -> str:
        """The server's id of the session (a new one after each reopen)."""
        return self._id

    @property
    def endpoint(self) -> str:
        """The ``host:port`` the session ticks on."""
        return self._client.targets[self._endpoint]

    def _open(self, request: service_pb2.OpenSessionRequest) -> service_pb2.Session:
        self._endpoint, opened = self._client._unary("OpenSession", request, self._keyed)
        self._id = opened.session_id
        return opened

    def tick(
        self,
        states: Iterable[service_pb2.TickState],
        appeared: Iterable[service_pb2.AppearingAgent] = (),
        left: Iterable[int] = (),
    ) -> service_pb2.TickResponse:
        """The next tick: every caller agent's state now, each once; ``appeared`` the agents
        entering the scene now (each with its last 1.1 s, driven by the model unless
        ``caller_drives``), ``left`` the ids of those leaving it (give no state of them). From
        this tick on ``caller_agent_ids`` and ``model_agent_ids`` are the new ones."""
        states, appeared, left = list(states), list(appeared), list(left)
        for attempt in range(2):
            request = service_pb2.TickRequest(
                session_id=self._id,
                tick=self.tick_count + 1 - self._offset,
                agents=states,
                appeared=appeared,
                left_agent_ids=left,
            )
            try:
                answer = self._client._on(self._endpoint, "Tick", request, self._keyed)
            except AmpError as error:
                if error.code not in _LOST or attempt == 1:
                    raise
                self._reopen()
                continue
            answer.tick += self._offset
            self._slide(states, answer)
            self._rearrange(appeared, left)
            return answer
        raise AssertionError("unreachable: the second attempt returns or raises")

    def run(
        self,
        ticks: int,
        caller: Callable[[int, Optional[service_pb2.TickResponse]], Iterable[service_pb2.TickState]],
    ) -> Iterator[service_pb2.TickResponse]:
        """Ticks ``ticks`` times: ``caller(tick, last_answer)`` gives the caller's agents' states
        at ``tick`` (``last_answer`` None at the first); yields each answer."""
        answer = None
        for _ in range(ticks):
            answer = self.tick(caller(self.tick_count + 1, answer))
            yield answer

    def close(self) -> service_pb2.Session:
        """Closes it on its server."""
        request = service_pb2.SessionRequest(session_id=self._id)
        return self._client._on(self._endpoint, "CloseSession", request, self._keyed)

    def _reopen(self) -> None:
        request = service_pb2.OpenSessionRequest()
        request.CopyFrom(self._request)
        request.scene.ClearField("agents")
        # An agent out of view for the whole window is refused: it is left out, here too.
        self._drop_agents(lambda a: not any(s.valid for s in a.history))
        request.scene.agents.extend(self._window.agents)
        del request.scene.focal_agent_ids[:]
        request.scene.focal_agent_ids.extend(self.model_agent_ids)
        del request.caller_agent_ids[:]
        request.caller_agent_ids.extend(self.caller_agent_ids)
        # Its own server first (it may only have closed the session), then the next ones.
        self._client._current = self._endpoint
        self._open(request)
        self._offset = self.tick_count
        self.reopened += 1

    def _slide(self, sent: List[service_pb2.TickState], answer: service_pb2.TickResponse) -> None:
        """Every agent's history one tick on: the driven ones to their new states (velocity by
        the difference), the others held where they are, still."""
        driven = {s.agent_id: s for s in sent}
        driven.update({s.agent_id: s for s in answer.agents})
        for agent in self._window.agents:
            now = agent.history[-1]
            new = scene_pb2.AgentState()
            if agent.id in driven:
                s = driven[agent.id]
                new.x, new.y, new.heading, new.valid = s.x, s.y, s.heading, True
                new.vx = (s.x - now.x) / TICK_SECONDS
                new.vy = (s.y - now.y) / TICK_SECONDS
            else:
                new.CopyFrom(now)
                new.vx = new.vy = 0.0
            del agent.history[0]
            agent.history.append(new)
        self.tick_count = answer.tick

    def _rearrange(self, appeared: List[service_pb2.AppearingAgent], left: List[int]) -> None:
        """The agents that entered and left at the tick just answered, as the server took them:
        the leaving ones gone, the entering ones driven by the caller after its own, by the
        model after its own."""
        gone = set(left)
        self._drop_agents(lambda a: a.id in gone)
        self._window.agents.extend(a.agent for a in appeared)
        self.caller_agent_ids = [i for i in self.caller_agent_ids if i not in gone] + [
            a.agent.id for a in appeared if a.caller_drives
        ]
        self.model_agent_ids = [i for i in self.model_agent_ids if i not in gone] + [
            a.agent.id for a in appeared if not a.caller_drives
        ]

    def _drop_agents(self, unwanted: Callable[[scene_pb2.Agent], bool]) -> None:
        """Removes the window's agents for which ``unwanted`` is true."""
        for index in reversed(range(len(self._window.agents))):
            if unwanted(self._window.agents[index]):
                del self._window.agents[index]
