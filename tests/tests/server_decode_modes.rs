//! Goal-mode pruning through a real server: the server's default and cap, a request's own
//! choice, and the errors for what breaks them.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_proto::amp::v1::{self as pb, predict_stream_response::Event};
use amp_server::config::ServerConfig;
use amp_test_kit::server::{grpc, request, server};
use clap::Parser;

/// The modes each agent's first streamed step carries, with every mode asked for.
async fn first_step_modes(
    client: &mut pb::motion_predictor_client::MotionPredictorClient<tonic::transport::Channel>,
    decode_modes: Option<u32>,
) -> Result<Vec<Vec<u32>>, tonic::Status> {
    let mut req = request(4, 2);
    req.options = Some(pb::PredictOptions {
        horizon_tokens: Some(2),
        step_modes: pb::StepModes::All as i32,
        decode_modes,
        ..Default::default()
    });
    let mut stream = client.predict_stream(req).await?.into_inner();
    let mut first = None;
    while let Some(item) = stream.message().await? {
        if let (None, Some(Event::Step(step))) = (&first, item.event) {
            first = Some(
                step.agents
                    .iter()
                    .map(|a| a.modes.iter().map(|m| m.mode).collect())
                    .collect(),
            );
        }
    }
    Ok(first.expect("a first step"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn requests_decode_the_default_or_their_own_modes_within_the_cap() {
    // The tiny test model has 16 modes.
    let (server, _dir) = server(&["--decode-modes=8", "--max-decode-modes=12"]).await;
    let mut client = grpc(&server).await;

    let default = first_step_modes(&mut client, None).await.unwrap();
    assert!(default.iter().all(|modes| modes.len() == 8), "{default:?}");
    let own = first_step_modes(&mut client, Some(12)).await.unwrap();
    assert!(own.iter().all(|modes| modes.len() == 12));
    for (few, more) in default.iter().zip(&own) {
        assert!(
            few.iter().all(|m| more.contains(m)),
            "the best 8 are among the best 12"
        );
        assert!(
            few.windows(2).all(|w| w[0] < w[1]),
            "modes come in mode order"
        );
    }

    let over = first_step_modes(&mut client, Some(13)).await.unwrap_err();
    assert_eq!(over.code(), tonic::Code::InvalidArgument);
    assert!(
        over.message().contains(
            "options.decode_modes: must be at most 12 (the server's --max-decode-modes), got 13"
        ),
        "{}",
        over.message()
    );
    let under = first_step_modes(&mut client, Some(3)).await.unwrap_err();
    assert_eq!(under.code(), tonic::Code::InvalidArgument);
    assert!(
        under
            .message()
            .contains("options.decode_modes: must be in 6..=64")
    );

    // Unary predictions still return 6 trajectories from the pruned candidates.
    let mut req = request(5, 3);
    req.options = Some(pb::PredictOptions {
        decode_modes: Some(6),
        horizon_tokens: Some(3),
        ..Default::default()
    });
    let prediction = client.predict(req).await.unwrap().into_inner();
    assert!(prediction.agents.iter().all(|a| a.trajectories.len() == 6));
    server.shutdown().await.unwrap();
}

#[test]
fn decode_mode_flags_are_checked_against_each_other_and_the_model() {
    let model = amp_scene::config::AmpConfig::small();
    let check = |flags: &[&str]| {
        let mut args = vec!["amp-server"];
        args.extend_from_slice(flags);
        ServerConfig::try_parse_from(args).unwrap().validate(&model)
    };
    assert!(check(&[]).is_ok());
    let modes = ServerConfig::try_parse_from(["amp-server"])
        .unwrap()
        .decode_modes(&model);
    assert_eq!(
        (modes.default, modes.max),
        (32, 64),
        "32 of 64 modes by default"
    );
    let capped = ServerConfig::try_parse_from(["amp-server", "--max-decode-modes=16"])
        .unwrap()
        .decode_modes(&model);
    assert_eq!(
        (capped.default, capped.max),
        (16, 16),
        "the default never exceeds the cap"
    );
    assert!(check(&["--decode-modes=16"]).is_ok());
    let error = check(&["--decode-modes=5"]).unwrap_err();
    assert!(
        error.contains("--decode-modes must be in 6..=64"),
        "{error}"
    );
    let error = check(&["--decode-modes=32", "--max-decode-modes=16"]).unwrap_err();
    assert!(
        error.contains("--decode-modes must be in 6..=16"),
        "{error}"
    );
    let error = check(&["--max-decode-modes=65"]).unwrap_err();
    assert!(
        error.contains("--max-decode-modes must be in 6..=64"),
        "{error}"
    );
}
