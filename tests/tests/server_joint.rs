//! Joint prediction of a pair through a real server: gRPC and HTTP, unary and stream, give the
//! same joint futures; the stream carries every joint mode's steps, which add up to the
//! returned joint futures; asking for a pair changes no marginal trajectory; a bad pair gets an
//! error naming its field.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_proto::amp::v1::{self as pb, predict_stream_response::Event};
use amp_test_kit::server::{difference, grpc, http_url, request, server, sse_events};

/// A 3-focal scene asking for 4 trajectories over 3 tokens, the pair (third focal, first focal).
fn joint_request() -> (pb::PredictRequest, [i32; 2]) {
    let mut req = request(11, 3);
    let focal = req.scene.as_ref().unwrap().focal_agent_ids.clone();
    let pair = [focal[2], focal[0]];
    req.options = Some(pb::PredictOptions {
        num_trajectories: Some(4),
        horizon_tokens: Some(3),
        decode_modes: Some(10),
        joint: vec![pb::AgentPair {
            first_agent_id: pair[0],
            second_agent_id: pair[1],
        }],
        ..Default::default()
    });
    (req, pair)
}

/// The joint answer: 4 scored joint futures of the pair, distinct joint modes, best first.
fn assert_joint(prediction: &pb::Prediction, pair: [i32; 2]) {
    assert_eq!(prediction.joint.len(), 1);
    let joint = &prediction.joint[0];
    let asked = joint.pair.unwrap();
    assert_eq!([asked.first_agent_id, asked.second_agent_id], pair);
    assert_eq!(
        joint.trajectories.len(),
        4,
        "num_trajectories joint futures"
    );
    let total: f32 = joint.trajectories.iter().map(|t| t.probability).sum();
    assert!((total - 1.0).abs() < 1e-5, "{total}");
    assert!(
        joint
            .trajectories
            .windows(2)
            .all(|w| w[0].probability >= w[1].probability)
    );
    let picks: Vec<(u32, u32)> = joint
        .trajectories
        .iter()
        .map(|t| (t.agents[0].mode, t.agents[1].mode))
        .collect();
    for (i, pick) in picks.iter().enumerate() {
        assert!(
            !picks[i + 1..].contains(pick),
            "distinct mode pairs: {picks:?}"
        );
    }
    for t in &joint.trajectories {
        assert_eq!(t.agents.len(), 2);
        assert!(
            t.agents.iter().all(|a| a.states.len() == 15),
            "3 tokens of 5 states"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_joint_pair_comes_back_the_same_from_every_protocol() {
    let (server, _dir) = server(&[]).await;
    let mut client = grpc(&server).await;
    let http = reqwest::Client::new();
    let (req, pair) = joint_request();

    let unary = client.predict(req.clone()).await.unwrap().into_inner();
    assert_joint(&unary, pair);

    // The stream: every step carries the 12 decoded joint modes (3 per returned future).
    let mut stream = client
        .predict_stream(req.clone())
        .await
        .unwrap()
        .into_inner();
    let (mut steps, mut last) = (Vec::new(), None);
    while let Some(item) = stream.message().await.unwrap() {
        match item.event.unwrap() {
            Event::Step(step) => {
                assert_eq!(step.joint.len(), 12);
                assert!(step.agents.iter().all(|a| a.modes.len() == 4), "top 4 each");
                steps.push(step);
            }
            Event::Prediction(p) => last = Some(p),
        }
    }
    assert_eq!(steps.len(), 3);
    let streamed = last.unwrap();
    assert_eq!(streamed.joint, unary.joint);
    // Each returned joint future is its joint mode's streamed steps, end to end.
    for future in &streamed.joint[0].trajectories {
        for (k, agent) in future.agents.iter().enumerate() {
            let streamed_states: Vec<pb::Pose> = steps
                .iter()
                .flat_map(|s| {
                    let mode = &s.joint[future.joint_mode as usize];
                    assert_eq!(mode.joint_mode, future.joint_mode);
                    assert_eq!(mode.agents[k].mode, agent.mode);
                    mode.agents[k].states.clone()
                })
                .collect();
            assert_eq!(streamed_states, agent.states);
        }
    }

    // HTTP JSON, the pair in lowerCamelCase, and SSE.
    let body = serde_json::to_value(&req).unwrap();
    assert_eq!(
        body["options"]["joint"][0]["firstAgentId"],
        serde_json::json!(pair[0])
    );
    let response = http
        .post(http_url(&server, "/v1/predict"))
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 200);
    let json: pb::Prediction = response.json().await.unwrap();
    assert!(difference(&json, &unary) < 1e-9);
    assert_eq!(json.joint, unary.joint);
    let sse = http
        .post(http_url(&server, "/v1/predict/stream"))
        .json(&body)
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let (event, data) = sse_events(&sse).pop().unwrap();
    assert_eq!(event, "prediction");
    let sse: pb::Prediction = serde_json::from_str(&data).unwrap();
    assert_eq!(sse.joint, unary.joint);

    // Without a pair there is no joint answer.
    let mut marginal = req.clone();
    marginal.options.as_mut().unwrap().joint.clear();
    let plain = client.predict(marginal).await.unwrap().into_inner();
    assert!(plain.joint.is_empty());
    assert!(
        difference(&plain, &unary) < 1e-9,
        "asking for a pair changes no marginal"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bad_pair_is_refused_with_its_field_on_both_protocols() {
    let (server, _dir) = server(&[]).await;
    let mut client = grpc(&server).await;
    let http = reqwest::Client::new();
    let (req, pair) = joint_request();
    let not_focal = req
        .scene
        .as_ref()
        .unwrap()
        .agents
        .iter()
        .map(|a| a.id)
        .find(|id| !req.scene.as_ref().unwrap().focal_agent_ids.contains(id))
        .unwrap();
    let with = |pairs: Vec<[i32; 2]>| {
        let mut r = req.clone();
        r.options.as_mut().unwrap().joint = pairs
            .into_iter()
            .map(|[first_agent_id, second_agent_id]| pb::AgentPair {
                first_agent_id,
                second_agent_id,
            })
            .collect();
        r
    };
    // Each field as gRPC names it (the .proto's names) and as HTTP does (proto3 JSON's).
    let cases = [
        (
            with(vec![[pair[0], not_focal]]),
            (
                "options.joint[0].second_agent_id",
                "options.joint[0].secondAgentId",
            ),
            format!("agent {not_focal} is not among scene.focal_agent_ids"),
        ),
        (
            with(vec![[pair[1], pair[1]]]),
            (
                "options.joint[0].second_agent_id",
                "options.joint[0].secondAgentId",
            ),
            format!("got agent {} twice", pair[1]),
        ),
        (
            with(vec![pair, [pair[1], pair[0]]]),
            ("options.joint", "options.joint"),
            "at most 1 pair per request, got 2".to_owned(),
        ),
    ];
    for (bad, (field, json_field), problem) in cases {
        let status = client.predict(bad.clone()).await.unwrap_err();
        assert_eq!(status.code(), tonic::Code::InvalidArgument);
        assert!(
            status.message().starts_with(&format!("{field}: "))
                && status.message().contains(&problem),
            "{}",
            status.message()
        );
        let response = http
            .post(http_url(&server, "/v1/predict"))
            .json(&bad)
            .send()
            .await
            .unwrap();
        assert_eq!(response.status(), 422);
        let error: serde_json::Value = response.json().await.unwrap();
        assert_eq!(error["error"]["field"], json_field, "{error}");
        assert!(
            error["error"]["message"]
                .as_str()
                .unwrap()
                .contains(&problem),
            "{error}"
        );
    }
}
