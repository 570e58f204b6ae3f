//! The OpenAPI document is typed and true: `openapi-spec-validator` (from `requirements.txt`)
//! accepts it, every `amp.v1` message a route names has a schema (made from the descriptor
//! set, in the proto3 JSON mapping), the README's example request and a real answer and step
//! validate against their schemas, and a request with a misspelt enum does not.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_test_kit::{
    server::{http_url, server, sse_events},
    tools::{self, repository_root as root},
};
use serde_json::Value;

/// Every `$ref` under `value`.
fn references(value: &Value, out: &mut Vec<String>) {
    match value {
        Value::Object(map) => {
            if let Some(Value::String(target)) = map.get("$ref") {
                out.push(target.clone());
            }
            map.values().for_each(|v| references(v, out));
        }
        Value::Array(items) => items.iter().for_each(|v| references(v, out)),
        _ => {}
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_reference_names_a_schema_and_the_routes_name_their_messages() {
    let (server, _dir) = server(&[]).await;
    let url = http_url(&server, "/openapi.json");
    let doc: Value = reqwest::get(url).await.unwrap().json().await.unwrap();
    // Every documented route and method is served: none answers the unknown-route 404 or 405.
    let http = reqwest::Client::new();
    for (path, methods) in doc["paths"].as_object().unwrap() {
        let concrete = path
            .replace("{id}", "some-id")
            .replace("{name}", "some-name");
        let operations = methods.as_object().unwrap().keys();
        for method in operations.filter(|key| *key != "parameters") {
            let method = reqwest::Method::from_bytes(method.to_uppercase().as_bytes()).unwrap();
            let r = http
                .request(method.clone(), http_url(&server, &concrete))
                .send()
                .await
                .unwrap();
            let status = r.status();
            let text = r.text().await.unwrap();
            assert_ne!(status, 405, "{method} {path}: {text}");
            assert!(!text.contains("no route"), "{method} {path}: {text}");
        }
    }
    server.shutdown().await.unwrap();
    for (path, method) in [
        ("/v1/examples", "get"),
        ("/v1/examples/{name}", "get"),
        ("/v1/scenes/from-womd", "post"),
        ("/v1/model", "get"),
        ("/metrics", "get"),
    ] {
        assert!(doc["paths"][path][method].is_object(), "{method} {path}");
    }
    let maps = &doc["paths"]["/v1/maps/{id}"];
    assert!(maps["delete"]["responses"]["404"].is_object(), "{maps}");
    for code in ["401", "415"] {
        assert!(maps["put"]["responses"][code].is_object(), "PUT {code}");
    }
    let schemas = doc["components"]["schemas"].as_object().unwrap();
    let mut refs = Vec::new();
    references(&doc, &mut refs);
    assert!(refs.len() > 30, "{} references", refs.len());
    for target in &refs {
        let name = target
            .strip_prefix("#/components/schemas/")
            .unwrap_or_else(|| panic!("{target} is not a local schema"));
        assert!(schemas.contains_key(name), "{target} has no schema");
    }
    let body = |path: &str, method: &str| {
        doc["paths"][path][method]["requestBody"]["content"]["application/json"]["schema"]["$ref"]
            .clone()
    };
    let predict_request = "#/components/schemas/amp.v1.PredictRequest";
    assert_eq!(body("/v1/predict", "post"), predict_request);
    assert_eq!(body("/v1/predict/stream", "post"), predict_request);
    assert_eq!(
        body("/v1/maps/{id}", "put"),
        "#/components/schemas/amp.v1.Map"
    );
    let ok = &doc["paths"]["/v1/predict"]["post"]["responses"]["200"]["content"];
    assert_eq!(
        ok["application/json"]["schema"]["$ref"],
        "#/components/schemas/amp.v1.Prediction"
    );
    // The proto3 JSON mapping: lowerCamelCase names, enums by name, comments carried over.
    let options = &schemas["amp.v1.PredictOptions"]["properties"];
    assert!(options["horizonTokens"].is_object(), "{options}");
    assert!(options.get("horizon_tokens").is_none());
    let modes = &schemas["amp.v1.StepModes"]["enum"];
    assert!(modes.as_array().unwrap().contains(&"STEP_MODES_ALL".into()));
    assert!(
        options["horizonTokens"]["description"]
            .as_str()
            .unwrap()
            .contains("1 to 16")
    );
    let timeout = &doc["paths"]["/v1/predict"]["post"]["parameters"][0];
    assert_eq!(timeout["name"], "X-Timeout-Ms");
    assert_eq!(timeout["in"], "header");
    for code in ["413", "422", "429", "504"] {
        assert!(
            doc["paths"]["/v1/predict"]["post"]["responses"][code].is_object(),
            "no {code}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_served_document_validates_and_so_do_real_requests_and_answers() {
    let (server, dir) = server(&[]).await;
    let http = reqwest::Client::new();
    let get = |path: &str| http.get(http_url(&server, path)).send();
    let doc = get("/openapi.json").await.unwrap().text().await.unwrap();
    let example = std::fs::read_to_string(root().join("server/examples/predict.json")).unwrap();
    // Each answer's status and body, to a JSON body.
    let post = |path: &str, body: &str| {
        let call = http
            .post(http_url(&server, path))
            .header("content-type", "application/json")
            .body(body.to_owned())
            .send();
        async move {
            let answer = call.await.unwrap();
            (answer.status().as_u16(), answer.text().await.unwrap())
        }
    };
    let (status, prediction) = post("/v1/predict", &example).await;
    assert_eq!(status, 200, "{prediction}");
    let (_, stream) = post("/v1/predict/stream", &example).await;
    let (name, step) = sse_events(&stream).into_iter().next().unwrap();
    assert_eq!(name, "step");
    let misspelt = example.replacen("AGENT_TYPE_VEHICLE", "AGENT_TYPE_BUS", 1);
    assert_ne!(misspelt, example);
    let (status, bad_error) = post("/v1/predict", &misspelt).await;
    assert_eq!(status, 400, "{bad_error}");
    let files = [
        ("openapi", doc),
        ("prediction", prediction),
        ("step", step),
        ("misspelt", misspelt),
        ("error", bad_error),
    ];
    for (name, text) in &files {
        std::fs::write(dir.path().join(format!("{name}.json")), text).unwrap();
    }
    let file = |name: &str| {
        dir.path()
            .join(format!("{name}.json"))
            .display()
            .to_string()
    };
    let (ok, text) = tools::python3(
        [
            root()
                .join("tests/scripts/openapi_check.py")
                .display()
                .to_string(),
            file("openapi"),
            format!(
                "amp.v1.PredictRequest={}",
                root().join("server/examples/predict.json").display()
            ),
            format!("amp.v1.Prediction={}", file("prediction")),
            format!("amp.v1.StepEvent={}", file("step")),
            format!("Error={}", file("error")),
            format!("!amp.v1.PredictRequest={}", file("misspelt")),
        ],
        "openapi-spec-validator or jsonschema",
    );
    assert!(ok, "{text}");
    assert!(text.contains("valid OpenAPI 3.1.0"), "{text}");
    assert_eq!(text.matches(": valid as").count(), 4, "{text}");
    assert!(text.contains("refused as amp.v1.PredictRequest"), "{text}");
    server.shutdown().await.unwrap();
}
