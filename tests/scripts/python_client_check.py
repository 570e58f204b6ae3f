#!/usr/bin/env python3
"""The Python client (`pip install ./client/python`) against a running server: a prediction and
its stream, a rollout and its stream on the same seed (equal), the model's limits, a stored map,
a refused rollout whose error names the field, and a session ticked along the rollout (equal to
it), refusing a bad tick, and reopened after it was closed behind its back.

    python3 tests/scripts/python_client_check.py HOST:PORT
"""

import pathlib
import sys

from amp.v1 import prediction_pb2, scene_pb2, service_pb2
from amp_serve import AmpError, Client, from_json, rollout_request

ROOT = pathlib.Path(__file__).resolve().parents[2]


def example(name, message):
    return from_json((ROOT / "server/examples" / name).read_text(), message)


def fail(what):
    sys.exit(f"python client: {what}")


def main():
    with Client(sys.argv[1]) as client:
        info = client.model_info()
        if info.limits.max_simulated_agents != 128:
            fail(f"the limits say {info.limits.max_simulated_agents} simulated agents, not 128")
        print(f"model {info.name}: at most {info.limits.max_simulated_agents} simulated agents")

        predict = example("predict.json", service_pb2.PredictRequest)
        prediction = client.predict(predict)
        if [len(a.trajectories) for a in prediction.agents] != [6, 6]:
            fail(f"the prediction holds {[len(a.trajectories) for a in prediction.agents]}")
        events = list(client.predict_stream(predict))
        steps = [e for e in events if isinstance(e, prediction_pb2.StepEvent)]
        if len(steps) != 16 or not isinstance(events[-1], prediction_pb2.Prediction):
            fail(f"the prediction stream: {len(steps)} steps, then {type(events[-1]).__name__}")
        print(f"predict: 2 agents x 6 trajectories; the stream: {len(steps)} steps, then the prediction")

        rollout = example("rollout.json", service_pb2.RolloutRequest)
        result = client.rollout(rollout)
        shape = [(len(r.agents), {len(a.states) for a in r.agents}) for r in result.rollouts]
        if shape != [(3, {80})] * 4:
            fail(f"the rollouts' shape is {shape}")
        events = list(client.rollout_stream(rollout))
        steps = events[:-1]
        streamed = events[-1]
        if len(steps) != 16 or not isinstance(streamed, prediction_pb2.RolloutResult):
            fail(f"the rollout stream: {len(steps)} steps, then {type(streamed).__name__}")
        if [len(r.agents) for r in streamed.rollouts] != [len(r.agents) for r in result.rollouts]:
            fail("the streamed rollouts are not the unary ones' shape")
        for r, (whole, again) in enumerate(zip(result.rollouts, streamed.rollouts)):
            for a, b in zip(whole.agents, again.agents):
                worst = max(abs(p.x - q.x) + abs(p.y - q.y) for p, q in zip(a.states, b.states))
                if a.mode != b.mode or worst > 1e-4:
                    fail(f"rollout {r} agent {a.agent_id}: the same seed moved it {worst} m")
        first = steps[0].rollouts[0].agents[0].states[0].x
        if abs(first - result.rollouts[0].agents[0].states[0].x) > 1e-4:
            fail("the first streamed step is not the rollout's first state")
        print(f"rollout: 4 rollouts x 3 agents x 80 states; the stream: {len(steps)} steps, "
              "then the same rollouts")

        scene = rollout.scene
        stored = client.put_map("python-check", scene.map)
        by_id = scene_pb2.Scene()
        by_id.CopyFrom(scene)
        by_id.map_id = "python-check"
        again = client.rollout(rollout_request(by_id, rollouts=4, seed=rollout.options.seed))
        if len(again.rollouts) != 4 or [r.agents[0].states[-1].x for r in again.rollouts] != [
            r.agents[0].states[-1].x for r in result.rollouts
        ]:
            fail("a stored map rolls out differently from the inline one")
        print(f"map: stored ({stored.tokens} tokens), the same rollouts by its id")

        try:
            client.rollout(rollout_request(scene, rollouts=65))
        except AmpError as error:
            if error.code.name != "INVALID_ARGUMENT" or "options.rollouts" not in error.message:
                fail(f"the refusal says {error}")
            print(f"refused: {error}")
        else:
            fail("65 rollouts were accepted")

        check_session(client, rollout, result.rollouts[0])


def check_session(client, rollout, first):
    """A session nobody drives on the rollout's scene and seed is rollout 0, tick by tick."""
    request = service_pb2.OpenSessionRequest(scene=rollout.scene)
    request.options.seed = rollout.options.seed
    session = client.open_session(request)
    if sorted(session.model_agent_ids) != sorted(a.agent_id for a in first.agents):
        fail(f"the session drives {session.model_agent_ids}")
    expected = {a.agent_id: a.states for a in first.agents}

    def compare(answer):
        for state in answer.agents:
            want = expected[state.agent_id][answer.tick - 1]
            if abs(state.x - want.x) + abs(state.y - want.y) > 1e-3:
                fail(f"tick {answer.tick}: agent {state.agent_id} is off the rollout")

    for answer in session.run(12, lambda tick, last: []):
        compare(answer)
    try:
        session.tick([service_pb2.TickState(agent_id=12345)])
    except AmpError as error:
        if error.code.name != "INVALID_ARGUMENT" or "agents[0].agent_id" not in error.message:
            fail(f"the bad tick's refusal says {error}")
    else:
        fail("a tick naming an agent nobody drives was accepted")
    compare(session.tick([]))
    closed = client._stubs[0].CloseSession(service_pb2.SessionRequest(session_id=session.session_id))
    if closed.open or closed.tick != 13:
        fail(f"closing answered {closed}")
    answer = session.tick([])
    if session.reopened != 1 or answer.tick != 14 or len(answer.agents) != len(first.agents):
        fail(f"after the server lost it: reopened {session.reopened}, tick {answer.tick}")
    check_entering_and_leaving(client, session, rollout, len(first.agents))
    session.close()
    print(
        "session: 13 ticks equal to rollout 0, a bad tick refused, reopened at tick 14; an agent"
        " entered and one left at tick 15, and the reopen at tick 18 kept them"
    )


def check_entering_and_leaving(client, session, rollout, model_agents):
    """At tick 15 agent 7777 enters, driven by the caller, and one of the model's leaves; the
    session, reopened after the server loses it again, keeps both changes."""
    leaving = session.model_agent_ids[0]
    car = scene_pb2.Agent()
    car.CopyFrom(rollout.scene.agents[0])
    car.id = 7777
    for state in car.history:
        state.y += 4.0
    now = car.history[-1]
    entering = service_pb2.AppearingAgent(agent=car, caller_drives=True)
    answer = session.tick([], appeared=[entering], left=[leaving])
    ids = [a.agent_id for a in answer.agents]
    if not answer.decoded or leaving in ids or len(ids) != model_agents - 1:
        fail(f"tick 15 with a change answered {ids}, decoded {answer.decoded}")
    if session.caller_agent_ids != [7777] or session.model_agent_ids != ids:
        fail(f"after the change the session holds {session.caller_agent_ids} and {session.model_agent_ids}")

    def car_at(tick):
        x = now.x + 0.3 * (tick - 15)
        return service_pb2.TickState(agent_id=7777, x=x, y=now.y, heading=now.heading)

    for tick in (16, 17):
        session.tick([car_at(tick)])
    client._stubs[0].CloseSession(service_pb2.SessionRequest(session_id=session.session_id))
    answer = session.tick([car_at(18)])
    held = client._stubs[0].GetSession(service_pb2.SessionRequest(session_id=session.session_id))
    if session.reopened != 2 or answer.tick != 18 or list(held.caller_agent_ids) != [7777]:
        fail(f"reopened {session.reopened} at tick {answer.tick}, holding {held}")
    if sorted(held.model_agent_ids) != sorted(ids):
        fail(f"the reopened session drives {list(held.model_agent_ids)}, not {ids}")


if __name__ == "__main__":
    main()
