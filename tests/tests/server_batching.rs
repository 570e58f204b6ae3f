//! The batching scheduler seen from outside: concurrent clients are batched together and each
//! gets exactly its own answer, a client that hangs up leaves the batch, and an overloaded
//! server refuses at once while completing everything it accepted.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::time::{Duration, Instant};

use amp_test_kit::server::{difference, grpc, http_url, metric, request, server};

async fn metrics(http: &reqwest::Client, server: &amp_server::RunningServer) -> String {
    http.get(http_url(server, "/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn concurrent_clients_are_batched_get_their_own_answers_and_overload_is_refused() {
    let (server, _dir) = server(&[
        "--queue-capacity=32",
        "--max-active-sequences=2048",
        "--max-prefill-scenes=16",
    ])
    .await;
    let http = reqwest::Client::new();
    let mut client = grpc(&server).await;

    // Alone, one by one.
    let requests: Vec<_> = (0..16)
        .map(|i| request(100 + i, 1 + (i as usize % 4)))
        .collect();
    let mut alone = Vec::new();
    for r in &requests {
        alone.push(client.predict(r.clone()).await.unwrap().into_inner());
    }
    let before = metrics(&http, &server).await;
    let decode_calls = metric(&before, "amp_batch_scenes_count", "decode").unwrap_or(0.0);
    let decode_scenes = metric(&before, "amp_batch_scenes_sum", "decode").unwrap_or(0.0);

    // Together: 16 clients at once.
    let together = futures::future::join_all(requests.iter().map(|r| {
        let mut c = client.clone();
        let r = r.clone();
        async move { c.predict(r).await.unwrap().into_inner() }
    }))
    .await;
    for (a, b) in alone.iter().zip(&together) {
        assert!(
            difference(a, b) < 1e-5,
            "a client got a different answer in a batch"
        );
    }
    let after = metrics(&http, &server).await;
    let calls = metric(&after, "amp_batch_scenes_count", "decode").unwrap() - decode_calls;
    let scenes = metric(&after, "amp_batch_scenes_sum", "decode").unwrap() - decode_scenes;
    assert!(
        scenes / calls > 4.0,
        "mean decode batch {:.1} scenes: not batched",
        scenes / calls
    );
    // Each of these maps was encoded when its request came alone: now its tokens are found
    // in the engine's map token cache (and the answers above are the same).
    let map_tokens =
        |text: &str, result: &str| metric(text, "amp_map_tokens_total", result).unwrap_or(0.0);
    assert!(map_tokens(&before, "encoded") > 0.0);
    assert!(
        map_tokens(&after, "cached") - map_tokens(&before, "cached") >= 16.0,
        "the repeated maps were encoded again"
    );
    assert_eq!(
        map_tokens(&after, "encoded"),
        map_tokens(&before, "encoded"),
        "a map token seen before was encoded again"
    );

    // A client that hangs up mid-stream leaves the batch.
    let mut stream = client
        .predict_stream(request(200, 8))
        .await
        .unwrap()
        .into_inner();
    assert!(stream.message().await.unwrap().is_some());
    drop(stream);
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let text = metrics(&http, &server).await;
        if metric(&text, "amp_active_sequences", "").unwrap_or(1.0) == 0.0 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the abandoned scene never left the batch"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn beyond_the_queue_bound_requests_are_refused_at_once_and_the_rest_complete() {
    let (server, _dir) = server(&[
        "--queue-capacity=2",
        "--max-active-sequences=512",
        "--max-prefill-scenes=1",
    ])
    .await;
    let http = reqwest::Client::new();
    let req = request(300, 8);
    let expected = grpc(&server)
        .await
        .predict(req.clone())
        .await
        .unwrap()
        .into_inner();
    let results = futures::future::join_all((0..24).map(|_| {
        let http = http.clone();
        let url = http_url(&server, "/v1/predict");
        let req = req.clone();
        async move {
            let started = Instant::now();
            let r = http.post(url).json(&req).send().await.unwrap();
            let status = r.status().as_u16();
            let retry = r
                .headers()
                .get("retry-after")
                .map(|v| v.to_str().unwrap().to_owned());
            let body = r.text().await.unwrap();
            (status, retry, body, started.elapsed())
        }
    }))
    .await;
    let refused: Vec<_> = results.iter().filter(|r| r.0 == 429).collect();
    let accepted: Vec<_> = results.iter().filter(|r| r.0 == 200).collect();
    assert_eq!(
        refused.len() + accepted.len(),
        24,
        "only 200 or 429: {:?}",
        results.iter().map(|r| r.0).collect::<Vec<_>>()
    );
    assert!(!refused.is_empty() && !accepted.is_empty());
    for (_, retry, body, took) in &refused {
        assert_eq!(retry.as_deref(), Some("1"));
        assert!(body.contains("RESOURCE_EXHAUSTED"), "{body}");
        assert!(*took < Duration::from_secs(2), "refused late: {took:?}");
    }
    for (_, _, body, _) in &accepted {
        let p: amp_proto::amp::v1::Prediction = serde_json::from_str(body).unwrap();
        assert!(difference(&expected, &p) < 1e-5);
    }
    let mut client = grpc(&server).await;
    let statuses = futures::future::join_all((0..24).map(|_| {
        let mut c = client.clone();
        let r = req.clone();
        async move { c.predict(r).await.map(|_| ()).map_err(|s| s.code()) }
    }))
    .await;
    assert!(statuses.contains(&Err(tonic::Code::ResourceExhausted)));
    assert!(
        statuses
            .iter()
            .all(|s| s.is_ok() || *s == Err(tonic::Code::ResourceExhausted))
    );
    assert!(client.predict(req).await.is_ok(), "healthy after the burst");
    server.shutdown().await.unwrap();
}

/// A prediction call whose body starts but never ends, over gRPC's HTTP/2 or HTTP/1.1: it is
/// answered only if the server answers from the headers. Its HTTP status and `grpc-status`,
/// or `None` if nothing came within `wait`.
async fn half_sent(url: String, grpc: bool, wait: Duration) -> Option<(u16, Option<String>)> {
    let builder = reqwest::Client::builder();
    let client = if grpc {
        builder.http2_prior_knowledge()
    } else {
        builder
    }
    .build()
    .unwrap();
    let (mut sender, body) = futures::channel::mpsc::channel::<Result<Vec<u8>, std::io::Error>>(1);
    sender.try_send(Ok(vec![0; 64])).unwrap();
    let (content_type, te) = if grpc {
        ("application/grpc", "trailers")
    } else {
        ("application/json", "")
    };
    let call = client
        .post(url)
        .header("content-type", content_type)
        .header("te", te)
        .body(reqwest::Body::wrap_stream(body))
        .send();
    let answer = tokio::time::timeout(wait, call).await.ok()?.ok()?;
    drop(sender);
    let grpc_status = answer
        .headers()
        .get("grpc-status")
        .map(|v| v.to_str().unwrap().to_owned());
    Some((answer.status().as_u16(), grpc_status))
}
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_full_server_refuses_from_the_headers_without_reading_the_body() {
    let (server, _dir) = server(&["--queue-capacity=1", "--max-prefill-scenes=1"]).await;
    let http = reqwest::Client::new();
    let client = grpc(&server).await;
    let (mut http_refused, mut grpc_refused) = (None, None);
    // Streams keep the queue full; the probes' bodies never finish, so only a refusal from
    // the headers answers them. The queue may drain between the gauge and a probe: try again.
    for _ in 0..10 {
        let fillers: Vec<_> = (0..12)
            .map(|seed| {
                let mut c = client.clone();
                tokio::spawn(async move { c.predict(request(400 + seed, 8)).await.map(|_| ()) })
            })
            .collect();
        let started = Instant::now();
        while metric(&metrics(&http, &server).await, "amp_queue_size", "").unwrap_or(0.0) < 1.0
            && started.elapsed() < Duration::from_secs(5)
        {
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        let wait = Duration::from_secs(3);
        if http_refused.is_none() {
            http_refused = half_sent(http_url(&server, "/v1/predict"), false, wait).await;
        }
        if grpc_refused.is_none() {
            let url = format!("http://{}/amp.v1.MotionPredictor/Predict", server.grpc_addr);
            grpc_refused = half_sent(url, true, wait).await;
        }
        for filler in fillers {
            let done = filler.await.unwrap();
            assert!(
                done.is_ok() || done.as_ref().unwrap_err().code() == tonic::Code::ResourceExhausted,
                "{done:?}"
            );
        }
        if http_refused.is_some() && grpc_refused.is_some() {
            break;
        }
    }
    assert_eq!(
        http_refused,
        Some((429, None)),
        "HTTP: no refusal from the headers"
    );
    assert_eq!(
        grpc_refused,
        Some((200, Some("8".to_owned()))),
        "gRPC: no RESOURCE_EXHAUSTED from the headers"
    );
    let text = metrics(&http, &server).await;
    assert!(
        metric(
            &text,
            "amp_requests_total",
            "protocol=\"http\",outcome=\"queue_full\""
        )
        .unwrap()
            >= 1.0
    );
    server.shutdown().await.unwrap();
}
