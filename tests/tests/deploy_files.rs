//! The deployment files are real: the Kubernetes manifests validate against the official
//! schemas (`kubernetes-validate`, from `requirements.txt`, strict: unknown fields fail), the
//! dashboard only charts metrics the server exports, and the scrape config, probes and image
//! name what the server really serves; the L7 proxy's config, run by nginx in front of two
//! servers, keeps every session of the Rust and the Python clients on the server that opened it.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_test_kit::{server as kit, tools};

use std::path::PathBuf;

use amp_proto::amp::v1 as pb;
use serde_json::Value;

fn deploy() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../deploy")
}

fn read(path: &str) -> String {
    std::fs::read_to_string(deploy().join(path)).unwrap()
}

/// `python3 -m kubernetes_validate --strict FILES`: (passed, output).
fn validate(files: &[PathBuf]) -> (bool, String) {
    let args = ["-m", "kubernetes_validate", "--strict", "--no-warn"].map(std::ffi::OsString::from);
    let files = files.iter().map(|f| f.as_os_str().to_owned());
    tools::python3(args.into_iter().chain(files), "kubernetes-validate")
}

#[test]
fn the_manifests_validate_against_the_kubernetes_schemas() {
    let kustomization = read("k8s/kustomization.yaml");
    let listed: Vec<PathBuf> = kustomization
        .lines()
        .filter_map(|l| l.trim().strip_prefix("- "))
        .filter(|l| l.ends_with(".yaml"))
        .map(|l| deploy().join("k8s").join(l))
        .collect();
    let mut present: Vec<PathBuf> = std::fs::read_dir(deploy().join("k8s"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file() && !p.ends_with("kustomization.yaml"))
        .collect();
    present.sort();
    let mut sorted = listed.clone();
    sorted.sort();
    assert_eq!(sorted, present, "kustomization.yaml lists every manifest");

    let (passed, output) = validate(&listed);
    assert!(passed, "{output}");
    assert_eq!(
        output.matches("passed for resource").count(),
        listed.len(),
        "{output}"
    );

    // The checker is strict for real: a misspelt field fails.
    let dir = tempfile::tempdir().unwrap();
    let broken = dir.path().join("pdb.yaml");
    std::fs::write(
        &broken,
        read("k8s/pdb.yaml").replace("maxUnavailable", "maxUnavailabel"),
    )
    .unwrap();
    let (passed, output) = validate(&[broken]);
    assert!(!passed && output.contains("maxUnavailabel"), "{output}");
}

#[test]
fn the_rollout_jobs_validate_and_shard_the_split_over_every_index() {
    let files = ["k8s/rollouts/job.yaml", "k8s/rollouts/merge-job.yaml"].map(|f| deploy().join(f));
    let (passed, output) = validate(&files);
    assert!(passed, "{output}");
    assert_eq!(output.matches("passed for resource").count(), 2, "{output}");
    let job = read("k8s/rollouts/job.yaml");
    let field = |name: &str| -> String {
        job.lines()
            .find_map(|l| l.trim().strip_prefix(name))
            .unwrap_or_else(|| panic!("job.yaml lacks {name}"))
            .trim()
            .to_owned()
    };
    assert_eq!(field("completionMode:"), "Indexed");
    let completions = field("completions:");
    assert!(
        job.contains(&format!("--shard ${{JOB_COMPLETION_INDEX}}/{completions}")),
        "every index shards the split in {completions} parts"
    );
    assert!(job.contains("--out /out/shard-${JOB_COMPLETION_INDEX}.binproto"));
    let merge = read("k8s/rollouts/merge-job.yaml");
    assert!(merge.contains("amp-model merge --inputs /out/shard-*.binproto"));
    assert!(read("Dockerfile").contains("target/release/amp-model"));
}

#[test]
fn probes_ports_and_image_match_the_server() {
    let deployment = read("k8s/deployment.yaml");
    for needle in [
        "path: /ready",
        "path: /health",
        "containerPort: 50051",
        "containerPort: 8080",
    ] {
        assert!(
            deployment.contains(needle),
            "deployment.yaml lacks {needle}"
        );
    }
    // Authentication on, and the scraper pointed at the admin port the config opens.
    let config = read("k8s/configmap.yaml");
    let admin_port = config
        .lines()
        .find_map(|l| l.trim().strip_prefix("AMP_ADMIN_ADDR: "))
        .and_then(|addr| addr.rsplit(':').next())
        .expect("the configmap opens an admin port")
        .to_owned();
    assert!(deployment.contains(&format!("containerPort: {admin_port}")));
    assert!(deployment.contains(&format!("prometheus.io/port: \"{admin_port}\"")));
    let keys = config
        .lines()
        .find_map(|l| l.trim().strip_prefix("AMP_API_KEYS: "))
        .expect("the configmap turns authentication on");
    let mount = deployment
        .lines()
        .find_map(|l| l.trim().strip_prefix("mountPath: "))
        .expect("the keys Secret is mounted");
    assert!(keys.starts_with(mount), "{keys} is not under {mount}");
    let dockerfile = read("Dockerfile");
    assert!(
        dockerfile.contains("target/release/amp-server")
            && dockerfile.contains("target/release/amp ")
    );
    assert!(dockerfile.contains("/src/model/weights/small.ampw"));
    assert!(deploy().join("../model/weights/small.ampw").exists());
    let drain: f64 = config
        .lines()
        .find_map(|l| l.trim().strip_prefix("AMP_DRAIN_TIMEOUT_S: "))
        .unwrap()
        .trim_matches('"')
        .parse()
        .unwrap();
    let grace: f64 = deployment
        .lines()
        .find_map(|l| l.trim().strip_prefix("terminationGracePeriodSeconds: "))
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        drain + 5.0 < grace,
        "the drain (plus preStop) ends before SIGKILL"
    );
    let scrape = read("monitoring/prometheus.yml");
    assert!(
        scrape.contains("localhost:8080"),
        "the local job scrapes the default HTTP port"
    );
}

/// Every `amp_*` series the dashboard queries, with histogram suffixes removed.
fn dashboard_metrics() -> Vec<String> {
    let dashboard: Value =
        serde_json::from_str(&read("monitoring/grafana-dashboard.json")).unwrap();
    let mut names = Vec::new();
    for panel in dashboard["panels"].as_array().unwrap() {
        for target in panel["targets"].as_array().unwrap() {
            let expr = target["expr"].as_str().unwrap();
            for (at, _) in expr.match_indices("amp_") {
                let name: String = expr[at..]
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                let base = ["_bucket", "_sum", "_count"]
                    .iter()
                    .find_map(|s| name.strip_suffix(s))
                    .unwrap_or(&name)
                    .to_owned();
                names.push(base);
            }
        }
    }
    names.sort();
    names.dedup();
    names
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_charts_only_metrics_the_server_exports() {
    let (server, _dir) = kit::server(&[]).await;
    let mut grpc = kit::grpc(&server).await;
    // A prediction by stored map, so the map cache's series exist too.
    let mut request = kit::request(1, 2);
    let map = kit::by_map_id(&mut request, "dash");
    grpc.put_map(pb::PutMapRequest {
        map_id: "dash".into(),
        map: Some(map),
    })
    .await
    .unwrap();
    grpc.predict(request).await.unwrap();
    let text = reqwest::get(kit::http_url(&server, "/metrics"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let names = dashboard_metrics();
    assert!(names.len() >= 8, "{names:?}");
    for name in &names {
        assert!(
            text.lines().any(|l| l.starts_with(name.as_str())),
            "the dashboard charts {name}, which /metrics does not export:\n{text}"
        );
    }
    server.shutdown().await.unwrap();
}

/// nginx: on the PATH, else where Debian puts it (`tests/setup.sh` installs it).
fn nginx() -> PathBuf {
    let sbin = PathBuf::from("/usr/sbin/nginx");
    if sbin.exists() {
        sbin
    } else {
        PathBuf::from("nginx")
    }
}

/// `deploy/proxy/nginx.conf` with its addresses replaced by `backends` and `listen`, and
/// nginx's temporary files under `prefix` (so that it runs without root).
fn proxy_config(backends: [&str; 2], listen: &str, prefix: &str) -> String {
    let mut config = read("proxy/nginx.conf");
    let temporary = ["client_body", "proxy", "fastcgi", "uwsgi", "scgi"]
        .map(|kind| format!("{kind}_temp_path {prefix}/{kind};"))
        .join(" ");
    for (written, real) in [
        ("server 10.0.0.1:50051;", format!("server {};", backends[0])),
        ("server 10.0.0.2:50051;", format!("server {};", backends[1])),
        ("listen 50050 http2;", format!("listen {listen} http2;")),
        ("http {", format!("http {{ {temporary}")),
    ] {
        assert!(config.contains(written), "nginx.conf has `{written}`");
        config = config.replace(written, &real);
    }
    config
}

/// A running nginx, stopped when dropped: by SIGTERM, so that its master stops its workers
/// (SIGKILL would leave them running, holding the test's output open).
struct Proxy(std::process::Child);

impl Drop for Proxy {
    fn drop(&mut self) {
        let _ = std::process::Command::new("kill")
            .args(["-TERM", &self.0.id().to_string()])
            .status();
        let _ = self.0.wait();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_proxy_keeps_each_session_on_the_server_that_opened_it() {
    let (first, _d1) = kit::server(&[]).await;
    let (second, _d2) = kit::server(&[]).await;
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let dir = tempfile::tempdir().unwrap();
    let backends = [first.grpc_addr.to_string(), second.grpc_addr.to_string()];
    let prefix = dir.path().display().to_string();
    let config = proxy_config(
        [backends[0].as_str(), backends[1].as_str()],
        &format!("127.0.0.1:{port}"),
        &prefix,
    );
    let file = dir.path().join("nginx.conf");
    std::fs::write(&file, config).unwrap();
    let globals = format!("daemon off; pid {prefix}/nginx.pid; error_log stderr;");
    let args = [
        "-p",
        &prefix,
        "-c",
        &file.display().to_string(),
        "-g",
        &globals,
    ];
    let checked = std::process::Command::new(nginx())
        .args(args)
        .arg("-t")
        .output()
        .expect("nginx runs (tests/setup.sh installs it)");
    assert!(
        checked.status.success(),
        "{}",
        String::from_utf8_lossy(&checked.stderr)
    );
    let _proxy = Proxy(
        std::process::Command::new(nginx())
            .args(args)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap(),
    );
    let endpoint = format!("http://127.0.0.1:{port}");
    for _ in 0..100 {
        if tokio::net::TcpStream::connect(("127.0.0.1", port))
            .await
            .is_ok()
        {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    let client = amp_client::Client::connect(amp_client::ClientConfig::new([endpoint]))
        .await
        .unwrap();
    let size = amp_scene::synthetic::SceneSize {
        focal: 1,
        others: 3,
        polylines: 12,
    };
    let mut sessions = Vec::new();
    for seed in 0..16 {
        let mut scene = amp_scene::synthetic::womd_like_scene(seed, size).to_proto();
        scene.focal_agent_ids.clear();
        let open = pb::OpenSessionRequest {
            scene: Some(scene),
            ..Default::default()
        };
        sessions.push(client.open_session(open).await.unwrap());
    }
    // Ticks through the proxy, past a decoded boundary: every one reaches its session's server
    // (a tick on the other server would be NOT_FOUND and the session reopened).
    for t in 1..=6 {
        for session in &mut sessions {
            let answer = session.tick(Vec::new()).await.unwrap();
            assert_eq!(answer.tick, t);
        }
    }
    let mut held = [0, 0];
    for session in &sessions {
        assert_eq!(session.reopened(), 0, "session {} moved", session.id());
        let mut on = Vec::new();
        for (k, backend) in backends.iter().enumerate() {
            let mut direct = pb::motion_predictor_client::MotionPredictorClient::connect(format!(
                "http://{backend}"
            ))
            .await
            .unwrap();
            let request = pb::SessionRequest {
                session_id: session.id().to_owned(),
            };
            if let Ok(found) = direct.get_session(request).await {
                assert_eq!(found.into_inner().tick, 6);
                on.push(k);
            }
        }
        assert_eq!(on.len(), 1, "session {} is on one server", session.id());
        held[on[0]] += 1;
    }
    assert!(
        held[0] > 0 && held[1] > 0,
        "the keys spread sessions over both servers: {held:?}"
    );
    // The Python client's sessions stick through the proxy as well.
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scripts/python_sessions_stick.py");
    let args = [
        script.display().to_string(),
        format!("127.0.0.1:{port}"),
        "8".into(),
    ];
    let (ok, text) = tools::python3(args, "the Python client (amp-serve)");
    assert!(ok, "{text}");
    let stuck =
        "python sessions reopened [0, 0, 0, 0, 0, 0, 0, 0], last ticks [6, 6, 6, 6, 6, 6, 6, 6]";
    assert!(text.contains(stuck), "{text}");
    first.shutdown().await.unwrap();
    second.shutdown().await.unwrap();
}
