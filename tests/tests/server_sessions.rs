//! Simulator sessions through a real server: a session nobody drives is the served rollout
//! tick by tick, and goes on past the model's 8 s by re-anchoring; the caller's agents are
//! teacher-forced (their own predictions fed back change nothing, other states change the
//! model's agents from the next token on); every hostile tick is refused with its field and
//! leaves the session as it was (in a session stream too, which closes its session with it);
//! agents enter and leave mid-session;
//! a session's re-anchor period; sessions of one inline map count it once; limits, idle closing, closing and the metrics, over
//! gRPC and HTTP.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::time::Duration;

use amp_proto::amp::v1 as pb;
use amp_scene::synthetic::{SceneSize, womd_like_scene};
use amp_test_kit::server::{grpc, http_url, metric, server};
use tonic::Code;

const SEED: u64 = 11;

/// The session metrics are the process's, one recorder for every server of this binary: each
/// test holds this while its servers run, so the counts it reads are its own.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// A generated scene of a few drivable agents, none named.
fn scene() -> pb::Scene {
    let mut scene = womd_like_scene(
        3,
        SceneSize {
            focal: 1,
            others: 5,
            polylines: 24,
        },
    )
    .to_proto();
    scene.focal_agent_ids.clear();
    scene
}

fn open(callers: &[i32]) -> pb::OpenSessionRequest {
    pb::OpenSessionRequest {
        scene: Some(scene()),
        caller_agent_ids: callers.to_vec(),
        options: Some(pb::SessionOptions {
            seed: SEED,
            temperature: None,
            anchor_tokens: None,
        }),
    }
}

/// The served rollout of the same scene and seed: one rollout, every agent's 80 states.
async fn rollout(client: &mut Grpc) -> pb::SimulatedScene {
    let request = pb::RolloutRequest {
        scene: Some(scene()),
        options: Some(pb::RolloutOptions {
            rollouts: Some(1),
            seed: SEED,
            ..Default::default()
        }),
    };
    let mut result = client.rollout(request).await.unwrap().into_inner();
    result.rollouts.swap_remove(0)
}

fn state(agent_id: i32, s: &pb::Pose) -> pb::TickState {
    pb::TickState {
        agent_id,
        x: s.x,
        y: s.y,
        heading: s.heading,
    }
}

fn tick(session: &pb::Session, tick: u32, agents: Vec<pb::TickState>) -> pb::TickRequest {
    pb::TickRequest {
        session_id: session.session_id.clone(),
        tick,
        agents,
        ..pb::TickRequest::default()
    }
}

/// The largest distance between a tick's model states and the rollout's states at that tick.
fn off_rollout(answer: &pb::TickResponse, rollout: &pb::SimulatedScene) -> f64 {
    answer
        .agents
        .iter()
        .map(|a| {
            let agent = rollout
                .agents
                .iter()
                .find(|r| r.agent_id == a.agent_id)
                .expect("the rollout simulates every model agent");
            let s = &agent.states[answer.tick as usize - 1];
            (s.x - a.x).hypot(s.y - a.y)
        })
        .fold(0.0, f64::max)
}

type Grpc = pb::motion_predictor_client::MotionPredictorClient<tonic::transport::Channel>;

/// A server, a gRPC client of it, the served rollout, and a session of the same scene and seed
/// whose caller drives the rollout's first agent.
struct Driven {
    server: amp_server::RunningServer,
    _dir: tempfile::TempDir,
    client: Grpc,
    rollout: pb::SimulatedScene,
    session: pb::Session,
}

async fn driven() -> Driven {
    let (server, _dir) = server(&[]).await;
    let mut client = grpc(&server).await;
    let rollout = rollout(&mut client).await;
    let session = client
        .open_session(open(&[rollout.agents[0].agent_id]))
        .await
        .unwrap()
        .into_inner();
    Driven {
        server,
        _dir,
        client,
        rollout,
        session,
    }
}

/// Tick `t` of `session`, the caller reporting no agent, answered.
async fn unattended_tick(client: &mut Grpc, session: &pb::Session, t: u32) -> pb::TickResponse {
    client
        .tick(tick(session, t, Vec::new()))
        .await
        .unwrap()
        .into_inner()
}

/// The session as the server holds it.
async fn held_session(client: &mut Grpc, session: &pb::Session) -> pb::Session {
    let request = pb::SessionRequest {
        session_id: session.session_id.clone(),
    };
    client.get_session(request).await.unwrap().into_inner()
}

/// The server's `/metrics` text.
async fn metrics_text(http: &reqwest::Client, server: &amp_server::RunningServer) -> String {
    let answer = http.get(http_url(server, "/metrics")).send().await.unwrap();
    answer.text().await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_nobody_drives_is_the_rollout_and_runs_past_the_models_horizon() {
    let _serial = SERIAL.lock().await;
    let (server, _dir) = server(&[]).await;
    let mut client = grpc(&server).await;
    let rollout = rollout(&mut client).await;
    let session = client.open_session(open(&[])).await.unwrap().into_inner();
    assert!(session.caller_agent_ids.is_empty());
    let mut ids: Vec<i32> = rollout.agents.iter().map(|a| a.agent_id).collect();
    let mut model = session.model_agent_ids.clone();
    ids.sort();
    model.sort();
    assert_eq!(model, ids, "the model drives every drivable agent");
    assert_eq!(session.session_id.len(), 32);
    // Its first anchor is 9 to 16 tokens long (by the seed): the rollout's for 45 ticks at least.
    let followed = rollout.agents[0].agent_id;
    let mut previous = (f64::NAN, f64::NAN);
    for t in 1..=80 {
        let answer = unattended_tick(&mut client, &session, t).await;
        assert_eq!(answer.tick, t);
        assert_eq!(answer.decoded, t % 5 == 0, "tick {t}");
        if t <= 45 {
            let off = off_rollout(&answer, &rollout);
            assert!(off < 1e-4, "tick {t}: {off} m from the served rollout");
        }
        let own = answer
            .agents
            .iter()
            .find(|a| a.agent_id == followed)
            .unwrap();
        previous = (own.x, own.y);
    }
    let held = held_session(&mut client, &session).await;
    assert_eq!(
        (held.tick, held.anchors, held.open),
        (80, 1, true),
        "its first anchor used up by tick 80, the next one prefilled"
    );
    assert!(held.cache_bytes > 0);
    for t in 81..=95 {
        let answer = unattended_tick(&mut client, &session, t).await;
        let own = answer
            .agents
            .iter()
            .find(|a| a.agent_id == followed)
            .unwrap();
        let step = (own.x - previous.0).hypot(own.y - previous.1);
        assert!(step.is_finite() && step < 5.0, "tick {t}: a {step} m jump");
        previous = (own.x, own.y);
    }
    let held = held_session(&mut client, &session).await;
    assert_eq!((held.tick, held.anchors), (95, 1), "re-anchored once");
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_re_anchors_every_anchor_tokens_and_refuses_a_period_out_of_range() {
    let _serial = SERIAL.lock().await;
    let (server, _dir) = server(&[]).await;
    let mut client = grpc(&server).await;
    let periodic = |k: u32| {
        let mut request = open(&[]);
        if let Some(options) = request.options.as_mut() {
            options.anchor_tokens = Some(k);
        }
        request
    };
    for k in [0, 16] {
        let refused = client.open_session(periodic(k)).await.unwrap_err();
        assert_eq!(refused.code(), Code::InvalidArgument);
        assert!(
            refused.message().contains("options.anchor_tokens")
                && refused.message().contains("1 to 15"),
            "{}",
            refused.message()
        );
    }
    let mut anchors = Vec::new();
    for k in [2, 5] {
        let session = client.open_session(periodic(k)).await.unwrap().into_inner();
        for t in 1..=80 {
            let answer = unattended_tick(&mut client, &session, t).await;
            assert_eq!(answer.agents.len(), session.model_agent_ids.len());
            assert!(
                answer
                    .agents
                    .iter()
                    .all(|a| a.x.is_finite() && a.y.is_finite()),
                "period {k}, tick {t}"
            );
        }
        anchors.push(held_session(&mut client, &session).await.anchors);
    }
    // 16 tokens: a first anchor of 2 or 3 tokens (by the seed), then one every 2, re-anchors
    // 7 or 8 times by tick 80; a first of 2 to 6, then one every 5, 3 times; without the
    // option, once (the first test).
    assert!(
        (7..=8).contains(&anchors[0]) && anchors[1] == 3,
        "anchors by tick 80 with periods 2 and 5: {anchors:?}"
    );
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_callers_agents_are_teacher_forced() {
    let _serial = SERIAL.lock().await;
    // Its own predicted states fed back: nothing changes.
    let Driven {
        server,
        _dir,
        mut client,
        rollout,
        session: echo,
    } = driven().await;
    let driven = &rollout.agents[0];
    assert_eq!(echo.caller_agent_ids, [driven.agent_id]);
    assert!(!echo.model_agent_ids.contains(&driven.agent_id));
    // Held where it stands: the others see it from the second token on.
    let still = client
        .open_session(open(&[driven.agent_id]))
        .await
        .unwrap()
        .into_inner();
    let start = scene()
        .agents
        .into_iter()
        .find(|a| a.id == driven.agent_id)
        .unwrap()
        .history
        .pop()
        .map(|s| pb::TickState {
            agent_id: driven.agent_id,
            x: s.x,
            y: s.y,
            heading: s.heading,
        })
        .unwrap();
    let mut moved = 0.0f64;
    for t in 1..=20u32 {
        let own = state(driven.agent_id, &driven.states[t as usize - 1]);
        let a = client
            .tick(tick(&echo, t, vec![own]))
            .await
            .unwrap()
            .into_inner();
        let off = off_rollout(&a, &rollout);
        assert!(off < 1e-5, "tick {t}: {off} m from the rollout");
        let b = client
            .tick(tick(&still, t, vec![start]))
            .await
            .unwrap()
            .into_inner();
        let apart = off_rollout(&b, &rollout);
        if t <= 5 {
            assert!(
                apart < 1e-3,
                "tick {t}: the first chunk is decoded before any tick"
            );
        }
        moved = moved.max(apart);
    }
    // Random tiny weights: agents move each other by millimetres, far above the echo's 10 um.
    assert!(moved > 1e-4, "the held agent changed nothing ({moved} m)");
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_hostile_tick_is_refused_by_field_and_leaves_the_session_intact() {
    let _serial = SERIAL.lock().await;
    let Driven {
        server,
        _dir,
        mut client,
        rollout,
        session,
    } = driven().await;
    let driven = &rollout.agents[0];
    let own = |t: usize| state(driven.agent_id, &driven.states[t - 1]);
    let good = client
        .tick(tick(&session, 1, vec![own(1)]))
        .await
        .unwrap()
        .into_inner();
    // The caller missed the answer and asks again: the same answer, nothing advanced.
    let again = client.tick(tick(&session, 1, vec![own(1)])).await.unwrap();
    assert_eq!(again.into_inner(), good);
    let mut nan = own(2);
    nan.x = f64::NAN;
    let mut teleport = own(2);
    teleport.x += 1000.0;
    let mut stranger = own(2);
    stranger.agent_id = 987_654;
    let hostile: Vec<(pb::TickRequest, &str)> = vec![
        (tick(&session, 3, vec![own(2)]), "tick"),
        (tick(&session, 0, vec![own(2)]), "tick"),
        (tick(&session, 2, Vec::new()), "agents"),
        (
            tick(&session, 2, vec![own(2), own(2)]),
            "agents[1].agent_id",
        ),
        (tick(&session, 2, vec![stranger]), "agents[0].agent_id"),
        (tick(&session, 2, vec![nan]), "agents[0].x"),
        (tick(&session, 2, vec![teleport]), "agents[0]"),
    ];
    for (request, field) in hostile {
        let status = client.tick(request.clone()).await.unwrap_err();
        assert_eq!(status.code(), Code::InvalidArgument, "{request:?}");
        assert!(
            status.message().starts_with(field),
            "{field}: {}",
            status.message()
        );
    }
    let unknown = client
        .tick(pb::TickRequest {
            session_id: "no-such-session".into(),
            ..tick(&session, 2, vec![own(2)])
        })
        .await
        .unwrap_err();
    assert_eq!(unknown.code(), Code::NotFound);
    assert!(
        unknown.message().contains("no-such-session"),
        "{}",
        unknown.message()
    );
    for t in 2..=6 {
        let answer = client.tick(tick(&session, t, vec![own(t as usize)])).await;
        let off = off_rollout(&answer.unwrap().into_inner(), &rollout);
        assert!(
            off < 1e-3,
            "tick {t}: the refused ticks changed the session ({off} m)"
        );
    }
    assert_eq!(good.tick, 1);
    // A caller that gives up on a decoding tick (its deadline passes mid-step): the tick still
    // runs to its end, so the session is not left busy, and asking again answers it.
    for t in 7..=10 {
        let mut impatient = tonic::Request::new(tick(&session, t, vec![own(t as usize)]));
        if t == 10 {
            impatient.set_timeout(Duration::from_millis(1));
        }
        let _ = client.tick(impatient).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let asked_again = client.tick(tick(&session, 10, vec![own(10)])).await;
    let answer = asked_again.expect("tick 10, asked again").into_inner();
    assert_eq!((answer.tick, answer.decoded), (10, true));
    let next = client
        .tick(tick(&session, 11, vec![own(11)]))
        .await
        .unwrap();
    assert_eq!(next.into_inner().tick, 11);
    server.shutdown().await.unwrap();
}

/// Agent `id` entering a session: the scene's first agent's last 1.1 s, 4 m to its side.
fn newcomer(id: i32, caller_drives: bool) -> pb::AppearingAgent {
    let mut agent = scene().agents.swap_remove(0);
    agent.id = id;
    for state in &mut agent.history {
        state.y += 4.0;
    }
    pb::AppearingAgent {
        agent: Some(agent),
        caller_drives,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn agents_enter_and_leave_mid_session_and_bad_changes_leave_it_intact() {
    let _serial = SERIAL.lock().await;
    let Driven {
        server,
        _dir,
        mut client,
        rollout,
        session,
    } = driven().await;
    let driven = &rollout.agents[0];
    let own = |t: u32| state(driven.agent_id, &driven.states[t as usize - 1]);
    for t in 1..=2 {
        client.tick(tick(&session, t, vec![own(t)])).await.unwrap();
    }
    // At tick 3, off a boundary: agent 900 enters driven by the model, 901 by the caller, and
    // one of the model's agents leaves.
    let leaving = session.model_agent_ids[0];
    let (walker, car) = (newcomer(900, false), newcomer(901, true));
    let car_now = car.agent.as_ref().unwrap().history[10];
    let changed = pb::TickRequest {
        appeared: vec![walker.clone(), car.clone()],
        left_agent_ids: vec![leaving],
        ..tick(&session, 3, vec![own(3)])
    };
    let answer = client.tick(changed).await.unwrap().into_inner();
    assert!(answer.decoded, "the session re-encodes at a change");
    let mut expected: Vec<i32> = session.model_agent_ids[1..].to_vec();
    expected.push(900);
    let answered: Vec<i32> = answer.agents.iter().map(|a| a.agent_id).collect();
    assert_eq!(answered, expected);
    let held = held_session(&mut client, &session).await;
    assert_eq!(held.caller_agent_ids, vec![driven.agent_id, 901]);
    assert_eq!(held.model_agent_ids, expected);
    // The car's states from tick 4 on: 0.5 m further along x each tick.
    let car_at = |t: u32| pb::TickState {
        agent_id: 901,
        x: car_now.x + 0.5 * f64::from(t - 3),
        y: car_now.y,
        heading: car_now.heading,
    };
    let hostile: Vec<(pb::TickRequest, &str)> = vec![
        (tick(&session, 4, vec![own(4)]), "agents"),
        (
            pb::TickRequest {
                left_agent_ids: vec![leaving],
                ..tick(&session, 4, vec![own(4), car_at(4)])
            },
            "left_agent_ids[0]",
        ),
        (
            pb::TickRequest {
                appeared: vec![walker.clone()],
                ..tick(&session, 4, vec![own(4), car_at(4)])
            },
            "appeared[0].agent.id",
        ),
        (
            pb::TickRequest {
                left_agent_ids: vec![901],
                ..tick(&session, 4, vec![own(4), car_at(4)])
            },
            "agents[1].agent_id",
        ),
        (
            pb::TickRequest {
                left_agent_ids: expected.clone(),
                ..tick(&session, 4, vec![own(4), car_at(4)])
            },
            "left_agent_ids",
        ),
    ];
    for (request, field) in hostile {
        let status = client.tick(request.clone()).await.unwrap_err();
        assert_eq!(status.code(), Code::InvalidArgument, "{request:?}");
        assert!(
            status.message().starts_with(field),
            "{field}: {}",
            status.message()
        );
    }
    let mut walked = Vec::new();
    for t in 4..=14 {
        let answer = client
            .tick(tick(&session, t, vec![own(t), car_at(t)]))
            .await
            .expect("the refused changes left the session as it was")
            .into_inner();
        assert_eq!(
            answer.decoded,
            (t - 3) % 5 == 0,
            "tick {t}: chunks start at 3"
        );
        let ids: Vec<i32> = answer.agents.iter().map(|a| a.agent_id).collect();
        assert_eq!(ids, expected, "tick {t}");
        let walker = answer.agents.last().unwrap();
        assert!(walker.x.is_finite() && walker.y.is_finite());
        walked.push((walker.x, walker.y));
    }
    assert!(
        walked
            .windows(2)
            .all(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1) < 5.0),
        "the entering agent moves smoothly: {walked:?}"
    );
    // The caller's car leaves: the ticks after give only the caller's first agent.
    let gone = pb::TickRequest {
        left_agent_ids: vec![901],
        ..tick(&session, 15, vec![own(15)])
    };
    client.tick(gone).await.unwrap();
    let next = client
        .tick(tick(&session, 16, vec![own(16)]))
        .await
        .unwrap();
    assert_eq!(next.into_inner().agents.len(), expected.len());
    let held = held_session(&mut client, &session).await;
    assert_eq!(held.caller_agent_ids, vec![driven.agent_id]);
    server.shutdown().await.unwrap();
}

/// One message of a session stream.
fn streamed(event: pb::session_stream_request::Event) -> pb::SessionStreamRequest {
    pb::SessionStreamRequest { event: Some(event) }
}

/// The next answer of a session stream, which must come.
async fn next_answer(
    answers: &mut tonic::Streaming<pb::SessionStreamResponse>,
) -> pb::session_stream_response::Event {
    let answer = answers.message().await.unwrap().expect("an answer");
    answer.event.expect("an event")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_on_one_stream_refuses_bad_ticks_in_the_stream_and_closes_with_it() {
    use pb::{session_stream_request::Event as In, session_stream_response::Event as Out};
    let _serial = SERIAL.lock().await;
    let Driven {
        server,
        _dir,
        mut client,
        rollout,
        session: joined,
    } = driven().await;
    let driven = &rollout.agents[0];
    let own = |t: usize| state(driven.agent_id, &driven.states[t - 1]);
    let (requests, incoming) = futures::channel::mpsc::unbounded();
    let send = |event| requests.unbounded_send(streamed(event)).unwrap();
    send(In::Open(open(&[driven.agent_id])));
    let mut answers = client.session_stream(incoming).await.unwrap().into_inner();
    let Out::Session(session) = next_answer(&mut answers).await else {
        panic!("the first answer is the session")
    };
    assert_eq!(session.caller_agent_ids, vec![driven.agent_id]);
    assert!(session.open);
    let mut stranger = own(2);
    stranger.agent_id = 987_654;
    for t in 1..=6 {
        if t == 2 {
            // Hostile messages, each answered in the stream with its field; the stream goes on.
            let hostile = [
                (In::Tick(tick(&session, 3, vec![own(2)])), 3, "tick"),
                (
                    In::Tick(tick(&session, 2, vec![stranger])),
                    2,
                    "agents[0].agent_id",
                ),
                (
                    In::Tick(tick(&joined, 2, vec![own(2)])),
                    2,
                    "tick.session_id",
                ),
                (In::Open(open(&[])), 0, "event"),
            ];
            for (message, number, field) in hostile {
                send(message);
                let Out::Error(refused) = next_answer(&mut answers).await else {
                    panic!("{field}: refused in the stream")
                };
                assert_eq!(refused.code, Code::InvalidArgument as i32, "{refused:?}");
                assert_eq!(refused.tick, number, "{refused:?}");
                assert!(refused.message.starts_with(field), "{field}: {refused:?}");
            }
        }
        // The stream's own session by an empty session_id.
        send(In::Tick(pb::TickRequest {
            session_id: String::new(),
            ..tick(&session, t, vec![own(t as usize)])
        }));
        let Out::Tick(answer) = next_answer(&mut answers).await else {
            panic!("tick {t} answered")
        };
        assert_eq!((answer.tick, answer.decoded), (t, t % 5 == 0));
        let off = off_rollout(&answer, &rollout);
        assert!(off < 1e-3, "tick {t}: {off} m from the served rollout");
    }
    // Half-closing the stream ends it, and closes the session it opened.
    drop(requests);
    assert!(
        answers.message().await.unwrap().is_none(),
        "the stream ends"
    );
    let request = pb::SessionRequest {
        session_id: session.session_id.clone(),
    };
    let gone = client.get_session(request).await.unwrap_err();
    assert_eq!(gone.code(), Code::NotFound);

    // A stream may join a session opened by a unary call: it stays open after the stream.
    let (requests, incoming) = futures::channel::mpsc::unbounded();
    let join = pb::SessionRequest {
        session_id: joined.session_id.clone(),
    };
    requests.unbounded_send(streamed(In::Join(join))).unwrap();
    let tick_one = In::Tick(tick(&joined, 1, vec![own(1)]));
    requests.unbounded_send(streamed(tick_one)).unwrap();
    let mut answers = client.session_stream(incoming).await.unwrap().into_inner();
    assert!(
        matches!(next_answer(&mut answers).await, Out::Session(s) if s.session_id == joined.session_id)
    );
    assert!(matches!(next_answer(&mut answers).await, Out::Tick(a) if a.tick == 1));
    drop(requests);
    assert!(answers.message().await.unwrap().is_none());
    let held = held_session(&mut client, &joined).await;
    assert_eq!((held.tick, held.open), (1, true));

    // A stream that starts with a tick has no session: it ends with the error.
    let first_tick = streamed(In::Tick(tick(&joined, 2, vec![own(2)])));
    let mut answers = client
        .session_stream(futures::stream::iter([first_tick]))
        .await
        .unwrap()
        .into_inner();
    let refused = answers.message().await.unwrap_err();
    assert_eq!(refused.code(), Code::InvalidArgument);
    assert!(
        refused.message().starts_with("event"),
        "{}",
        refused.message()
    );
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sessions_of_one_inline_map_count_it_once_against_the_budget() {
    let _serial = SERIAL.lock().await;
    let (server, _dir) = server(&[]).await;
    let http = reqwest::Client::new();
    let mut client = grpc(&server).await;
    let held = |metrics: &str| metric(metrics, "amp_session_cache_bytes", "").unwrap();
    let first = client.open_session(open(&[])).await.unwrap().into_inner();
    let alone = held(&metrics_text(&http, &server).await);
    let map = alone - first.cache_bytes as f64;
    assert!(
        map > 0.0,
        "the inline map is not counted: {alone} bytes held, {} of them the engine's",
        first.cache_bytes
    );
    let second = client.open_session(open(&[])).await.unwrap().into_inner();
    // A tick puts the first session back with its share as it is now: half the map.
    client.tick(tick(&first, 1, Vec::new())).await.unwrap();
    let both = held(&metrics_text(&http, &server).await);
    let engines = (first.cache_bytes + second.cache_bytes) as f64;
    assert!(
        (both - engines - map).abs() <= 1.0,
        "two sessions of one map hold {both} bytes: engines {engines}, the map {map}"
    );
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sessions_are_limited_closed_when_idle_and_served_over_http() {
    let _serial = SERIAL.lock().await;
    let (server, _dir) = server(&["--max-sessions=2", "--session-idle-timeout-s=1.5"]).await;
    let http = reqwest::Client::new();
    // The process's counts before this test, which the other tests' servers added to.
    let evicted = |metrics: &str, reason: &str| {
        let label = format!("reason=\"{reason}\"");
        metric(metrics, "amp_session_evictions_total", &label).unwrap_or(0.0)
    };
    let before = metrics_text(&http, &server).await;
    let before = (evicted(&before, "idle"), evicted(&before, "closed"));
    let body = serde_json::to_value(open(&[])).unwrap();
    let opened: pb::Session = http
        .post(http_url(&server, "/v1/sessions"))
        .json(&body)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let ticks = format!("/v1/sessions/{}/ticks", opened.session_id);
    let answer = http
        .post(http_url(&server, &ticks))
        .json(&serde_json::json!({"tick": 1}))
        .send()
        .await
        .unwrap();
    assert_eq!(answer.status(), 200);
    let answer: pb::TickResponse = answer.json().await.unwrap();
    assert_eq!(answer.agents.len(), opened.model_agent_ids.len());
    let mismatch = http
        .post(http_url(&server, &ticks))
        .json(&serde_json::json!({"tick": 2, "sessionId": "other"}))
        .send()
        .await
        .unwrap();
    assert_eq!(mismatch.status(), 422);
    let mut client = grpc(&server).await;
    let second = client.open_session(open(&[])).await.unwrap().into_inner();
    let full = client.open_session(open(&[])).await.unwrap_err();
    assert_eq!(full.code(), Code::ResourceExhausted);
    assert!(
        full.message().contains("--max-sessions"),
        "{}",
        full.message()
    );
    let metrics = metrics_text(&http, &server).await;
    assert_eq!(metric(&metrics, "amp_sessions_active", ""), Some(2.0));
    let session = format!("/v1/sessions/{}", second.session_id);
    let closed = http
        .delete(http_url(&server, &session))
        .send()
        .await
        .unwrap();
    assert_eq!(closed.status(), 200);
    let closed: pb::Session = closed.json().await.unwrap();
    assert!(!closed.open);
    let gone = http.get(http_url(&server, &session)).send().await.unwrap();
    assert_eq!(gone.status(), 404);
    // The first session, untouched, is closed by the idle timeout without any call.
    tokio::time::sleep(Duration::from_millis(3000)).await;
    let idle = http
        .post(http_url(&server, &ticks))
        .json(&serde_json::json!({"tick": 2}))
        .send()
        .await
        .unwrap();
    assert_eq!(idle.status(), 404);
    let metrics = metrics_text(&http, &server).await;
    assert_eq!(metric(&metrics, "amp_sessions_active", ""), Some(0.0));
    let after = (evicted(&metrics, "idle"), evicted(&metrics, "closed"));
    assert_eq!((after.0 - before.0, after.1 - before.1), (1.0, 1.0));
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_client_reopens_a_session_whose_server_went_away_and_the_simulation_goes_on() {
    let _serial = SERIAL.lock().await;
    let (first, _d1) = server(&[]).await;
    let (second, _d2) = server(&[]).await;
    let config = amp_client::ClientConfig::new([
        amp_test_kit::server::grpc_endpoint(&first),
        amp_test_kit::server::grpc_endpoint(&second),
    ]);
    let client = amp_client::Client::connect(config).await.unwrap();
    let mut raw = grpc(&first).await;
    let rollout = rollout(&mut raw).await;
    let driven = &rollout.agents[0];
    let mut session = client.open_session(open(&[driven.agent_id])).await.unwrap();
    let opened_on = session.endpoint().to_owned();
    assert_eq!(opened_on, amp_test_kit::server::grpc_endpoint(&first));
    let mut last = Vec::new();
    // At tick 5 agent 900 enters and one of the model's agents leaves: the reopened session
    // keeps both.
    let leaving = session.model_agent_ids()[0];
    for t in 1..=7 {
        let own = state(driven.agent_id, &driven.states[t - 1]);
        let (entering, left) = if t == 5 {
            (vec![newcomer(900, false)], vec![leaving])
        } else {
            (Vec::new(), Vec::new())
        };
        let answer = session.tick_with_changes(vec![own], entering, left).await;
        last = answer.unwrap().agents;
    }
    assert!(session.model_agent_ids().contains(&900));
    assert!(!session.model_agent_ids().contains(&leaving));
    first.shutdown().await.unwrap();
    for t in 8..=20 {
        let own = state(driven.agent_id, &driven.states[t - 1]);
        let answer = session.tick(vec![own]).await.unwrap();
        assert_eq!(answer.tick, t as u32, "the client numbers on");
        assert_eq!(answer.agents.len(), last.len());
        for (now, before) in answer.agents.iter().zip(&last) {
            assert_eq!(now.agent_id, before.agent_id);
            let step = (now.x - before.x).hypot(now.y - before.y);
            assert!(
                step < 5.0,
                "tick {t}: agent {} jumped {step} m",
                now.agent_id
            );
        }
        last = answer.agents;
    }
    assert_eq!(session.reopened(), 1);
    assert_eq!(
        session.endpoint(),
        amp_test_kit::server::grpc_endpoint(&second)
    );
    assert_eq!(session.last_tick(), 20);
    let closed = session.close().await.unwrap();
    assert_eq!(closed.tick, 13, "the reopened session ticked 13 times");
    second.shutdown().await.unwrap();
}
