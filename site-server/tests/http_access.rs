//! The HTTP side over real sockets: tokens and scopes, a control that a cross-site form
//! cannot trigger, the Host allow-list, and the limits (connection cap with the header
//! timeout, live-stream clients, export range).

// Setup failures in tests and their helpers panic with the error.
#![allow(clippy::unwrap_used)]

mod common;

use std::io::{Read as _, Write as _};
use std::time::Duration;

use common::*;
use site_server::auth::{Scope, create_token};
use site_server::demo::Demo;
use site_server::{Server, ServerConfig};

fn token(server: &Server, scopes: &[Scope]) -> String {
    let now = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
    create_token(server.store().as_ref(), "tester", &["demo".into()], scopes, now).unwrap().0
}

fn problem_status(api: &Api, method: &str, path: &str, headers: &[(&str, &str)], body: &str) -> u16 {
    let (status, content_type, text) = request(api, method, path, headers, body);
    if status >= 400 {
        assert_eq!(content_type, "application/problem+json", "{method} {path}: {text}");
    }
    status
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn tokens_scopes_and_the_demo_control() {
    let dir = tempfile::tempdir().unwrap();
    let demo = Demo::start(&demo_options(1, dir.path())).await.unwrap();
    let admin = Api { addr: demo.server.http_addr(), token: Some(demo.admin_token.clone()) };
    let nobody = admin.anonymous();
    let reader = Api { token: Some(token(&demo.server, &[Scope::Read])), ..nobody.clone() };
    let stop = "/api/v1/demo/robots/robot-1/stop";
    let json = [("Content-Type", "application/json")];

    // Open: health, the OpenAPI document, the dashboard. Everything else needs a token.
    for path in ["/api/v1/health", "/api/v1/openapi.json", "/", "/app.js"] {
        assert_eq!(get(&nobody, path).0, 200, "{path}");
    }
    for path in ["/api/v1/robots", "/api/v1/tracks/live", "/api/v1/stream", "/metrics", "/api/v1/tracks.csv"] {
        assert_eq!(problem_status(&nobody, "GET", path, &[], ""), 401, "{path}");
    }
    let bad = Api { token: Some("st_0123456789abcdef_forged".into()), ..nobody.clone() };
    assert_eq!(problem_status(&bad, "GET", "/api/v1/robots", &[], ""), 401);
    assert_eq!(get(&reader, "/api/v1/robots").0, 200);
    // read is not export.
    assert_eq!(problem_status(&reader, "GET", "/api/v1/tracks.csv", &[], ""), 403);

    // A robot's map-to-site transform for its current run: admin only, checked, stored
    // and shown in /robots.
    let transform = "/api/v1/robots/robot-1/transform";
    let body = r#"{"x_m": 1.5, "y_m": -2.0, "yaw_deg": 10.0}"#;
    assert_eq!(problem_status(&reader, "PUT", transform, &json, body), 403);
    assert_eq!(problem_status(&admin, "PUT", transform, &json, r#"{"x_m": 1.5}"#), 400);
    assert_eq!(problem_status(&admin, "PUT", transform, &json, r#"{"x_m": 1.5, "y_m": 0, "yaw_deg": 1e9}"#), 400);
    assert_eq!(problem_status(&admin, "PUT", "/api/v1/robots/robot-9/transform", &json, body), 404);
    let run = wait_for(Duration::from_secs(20), || get_json(&admin, "/api/v1/robots")[0]["run_id"].as_u64()).await.expect("a run");
    let (status, _, text) = request(&admin, "PUT", transform, &json, body);
    assert_eq!(status, 200, "{text}");
    let set: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(set["run_id"].as_u64(), Some(run));
    assert!((set["yaw_deg"].as_f64().unwrap() - 10.0).abs() < 1e-9 && !set["set_by"].as_str().unwrap().is_empty(), "{set}");
    let shown = wait_for(Duration::from_secs(10), || {
        let t = get_json(&admin, "/api/v1/robots")[0]["transform"].clone();
        (t["run_id"].as_u64() == Some(run)).then_some(t)
    })
    .await
    .expect("/robots shows the run's transform");
    assert!((shown["x_m"].as_f64().unwrap() - 1.5).abs() < 1e-9, "{shown}");

    // The site plan: GeoJSON in site coordinates, admin sets it, read gets it.
    let plan_path = "/api/v1/site/plan";
    assert_eq!(problem_status(&nobody, "GET", plan_path, &[], ""), 401);
    assert_eq!(problem_status(&reader, "GET", plan_path, &[], ""), 404, "no plan yet");
    let plan = serde_json::json!({ "type": "FeatureCollection", "features": [
        { "type": "Feature", "properties": { "kind": "wall", "name": "north wall" },
          "geometry": { "type": "LineString", "coordinates": [[0.0, 10.5], [10.5, 10.5]] } },
        { "type": "Feature", "properties": { "kind": "area", "name": "bricks" },
          "geometry": { "type": "Polygon", "coordinates": [[[1.0, 1.0], [3.0, 1.0], [3.0, 2.0], [1.0, 1.0]]] } },
    ] })
    .to_string();
    assert_eq!(problem_status(&reader, "PUT", plan_path, &json, &plan), 403);
    let (status, _, text) = request(&admin, "PUT", plan_path, &json, r#"{"type": "Feature"}"#);
    assert!(status == 400 && text.contains("FeatureCollection"), "{status} {text}");
    let far = plan.replace("[10.5,10.5]", "[-8500000.0,10.5]");
    assert_ne!(far, plan);
    assert_eq!(problem_status(&admin, "PUT", plan_path, &json, &far), 400, "longitude-like coordinates");
    let (status, _, text) = request(&admin, "PUT", plan_path, &json, &plan);
    assert_eq!(status, 200, "{text}");
    let got = get_json(&reader, plan_path);
    assert_eq!(got["plan"], serde_json::from_str::<serde_json::Value>(&plan).unwrap());
    assert_eq!((got["features"].as_u64(), got["vertices"].as_u64()), (Some(2), Some(6)));
    assert!(!got["set_by"].as_str().unwrap().is_empty() && got["set_at"].is_string(), "{got}");

    // A plan image: a PNG (its header is what the server reads) placed by two points.
    let image_path = "/api/v1/site/plan/image";
    assert_eq!(problem_status(&reader, "GET", image_path, &[], ""), 404, "no image yet");
    let mut png = vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A, 0, 0, 0, 13];
    png.extend_from_slice(b"IHDR");
    png.extend_from_slice(&400u32.to_be_bytes());
    png.extend_from_slice(&300u32.to_be_bytes());
    png.extend_from_slice(&[8, 6, 0, 0, 0, 1, 2, 3, 4]);
    let encoded = {
        use base64::Engine as _;
        base64::engine::general_purpose::STANDARD.encode(&png)
    };
    let upload = |media_type: &str, data: &str, points: &str| {
        format!(r#"{{"media_type": "{media_type}", "data_base64": "{data}", "points": {points}}}"#)
    };
    let two = r#"[{"pixel": [0, 0], "site": [0, 15]}, {"pixel": [200, 0], "site": [10, 15]}]"#;
    assert_eq!(problem_status(&reader, "PUT", image_path, &json, &upload("image/png", &encoded, two)), 403);
    for (body, why) in [
        (upload("image/png", "***", two), "base64"),
        (upload("image/gif", &encoded, two), "media type"),
        (upload("image/jpeg", &encoded, two), "not a JPEG"),
        (upload("image/png", &encoded, r#"[{"pixel": [0, 0], "site": [0, 15]}]"#), "one point"),
        (upload("image/png", &encoded, r#"[{"pixel": [0, 0], "site": [0, 15]}, {"pixel": [900, 0], "site": [10, 15]}]"#), "off the image"),
    ] {
        assert_eq!(problem_status(&admin, "PUT", image_path, &json, &body), 400, "{why}");
    }
    let (status, _, text) = request(&admin, "PUT", image_path, &json, &upload("image/png", &encoded, two));
    assert_eq!(status, 200, "{text}");
    let placed = get_json(&reader, image_path);
    assert_eq!(
        (placed["width"].as_u64(), placed["height"].as_u64(), placed["bytes"].as_u64()),
        (Some(400), Some(300), Some(png.len() as u64))
    );
    assert!((placed["metres_per_pixel"].as_f64().unwrap() - 0.05).abs() < 1e-12, "{placed}");
    let (status, content_type, body) = request(&reader, "GET", "/api/v1/site/plan/image/data", &[], "");
    assert_eq!((status, content_type.as_str()), (200, "image/png"));
    assert_eq!(body, String::from_utf8_lossy(&png), "the bytes as uploaded (compared as the helper's lossy text)");

    // Where the robots were at an instant, from their stored frames (the time bar's robots).
    let poses = wait_for(Duration::from_secs(20), || {
        let p = get_json(&reader, "/api/v1/robots/poses");
        p["robots"].as_array().is_some_and(|r| r.iter().any(|r| r["robot_id"] == "robot-1")).then_some(p)
    })
    .await
    .expect("robot-1's pose is stored");
    let robot1 = poses["robots"].as_array().unwrap().iter().find(|r| r["robot_id"] == "robot-1").unwrap().clone();
    assert!(robot1["pose"]["x"].is_f64() && robot1["stamp"].is_string(), "{robot1}");
    let stamp = robot1["stamp"].as_str().unwrap();
    let earlier = get_json(&reader, &format!("/api/v1/robots/poses?at={stamp}&within_s=5"));
    assert_eq!(earlier["robots"][0]["stamp_ns"], robot1["stamp_ns"], "the latest pose at or before the instant: {earlier}");
    let long_ago = get_json(&reader, "/api/v1/robots/poses?at=2020-01-01T00:00:00Z");
    assert_eq!(long_ago["robots"].as_array().map(Vec::len), Some(0), "no pose before the robot ran");
    for bad in ["within_s=0", "within_s=x", "at=yesterday", "nope=1"] {
        assert_eq!(problem_status(&reader, "GET", &format!("/api/v1/robots/poses?{bad}"), &[], ""), 400, "{bad}");
    }

    // The stop control: read is refused; a cross-site form (no Authorization header, form
    // encoding) is refused; so is the admin token with a form body. JSON with admin works.
    assert_eq!(problem_status(&reader, "POST", stop, &json, "{}"), 403);
    let form = [("Content-Type", "application/x-www-form-urlencoded")];
    assert_eq!(problem_status(&nobody, "POST", stop, &form, "a=1"), 401);
    assert_eq!(problem_status(&admin, "POST", stop, &form, "a=1"), 415);
    let (status, _, body) = request(&admin, "POST", stop, &json, "{}");
    assert_eq!(status, 200, "{body}");

    // A Host that is not this server's (DNS rebinding) is refused, token or not.
    let (status, _, _) = request(&admin, "GET", "/api/v1/robots", &[("Host", "evil.example")], "");
    assert!(status == 421 || status == 400, "{status}");

    // The certificate expiry and the refusals are in /metrics.
    let (_, _, metrics) = get(&reader, "/metrics");
    let expiry = metric(&metrics, "sitetrack_tls_certificate_expiry_timestamp_seconds{certificate=\"zenoh_server\"}").unwrap();
    assert!(expiry > 1.7e9, "{metrics}");
    assert!(metric(&metrics, "sitetrack_http_auth_refused_total{status=\"401\"}").unwrap() >= 6.0);
    demo.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn idle_connections_do_not_lock_out_a_new_client_and_caps_answer_503_or_400() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = loopback_config(dir.path());
    config.http.max_connections = 64;
    config.http.header_read_timeout_ms = 500;
    config.http.max_stream_clients = 1;
    config.http.export_max_rows = 0;
    let server = Server::start(config).await.unwrap();
    let api = Api::for_server(&server);

    // 100 connections that start a request and never finish its headers: 64 take every
    // slot, 36 wait in the backlog.
    let idle: Vec<std::net::TcpStream> = (0..100)
        .map(|_| {
            let mut s = std::net::TcpStream::connect(api.addr).unwrap();
            s.write_all(b"GET /api/v1/health HTTP/1.1\r\nHost: localhost\r\nX-Slow: ").unwrap();
            s
        })
        .collect();
    // A new client is still answered: the header timeout frees the slots.
    let health = tokio::task::spawn_blocking({
        let api = api.anonymous();
        move || get(&api, "/api/v1/health").0
    });
    assert_eq!(health.await.unwrap(), 200);
    // The idle ones were closed by the server (they read EOF or a 408).
    let mut closed = 0;
    for mut s in idle {
        s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
        let mut buf = Vec::new();
        if s.read_to_end(&mut buf).is_ok() {
            closed += 1;
        }
    }
    assert_eq!(closed, 100);

    // One stream client at most: the second gets 503.
    let token = api.token.clone().unwrap();
    let mut first = std::net::TcpStream::connect(api.addr).unwrap();
    write!(first, "GET /api/v1/stream HTTP/1.1\r\nHost: localhost\r\nAuthorization: Bearer {token}\r\n\r\n").unwrap();
    let mut head = [0u8; 12];
    first.read_exact(&mut head).unwrap();
    assert_eq!(&head, b"HTTP/1.1 200");
    assert_eq!(problem_status(&api, "GET", "/api/v1/stream", &[], ""), 503);
    drop(first);

    // An export range over the cap is a 400, not a short file: one row stored, cap 0.
    let now = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
    let row = site_server::SiteTrack {
        id: 1,
        stamp_ns: now,
        first_seen_ns: now,
        position: nalgebra::Vector2::new(1.0, 1.0),
        velocity: nalgebra::Vector2::zeros(),
        covariance: nalgebra::Matrix2::identity(),
        label: sitetrack_proto::Label::Person,
        confidence: 0.9,
        state: sitetrack_proto::MotionState::Moving,
        half_width: 0.25,
        robots: vec![sitetrack_proto::Id::parse("robot-1").unwrap()],
    };
    server.store().append(&[site_server::Record::SiteTracks(vec![row])]).unwrap();
    let (status, _, body) = request(&api, "GET", "/api/v1/tracks.csv", &[], "");
    assert_eq!(status, 400, "{body}");
    assert!(body.contains("export_max_rows"), "{body}");
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn https_with_the_site_certificate() {
    use tokio::io::{AsyncReadExt as _, AsyncWriteExt as _};
    let dir = tempfile::tempdir().unwrap();
    let options = demo_options(1, dir.path());
    let pki = site_server::demo::provision(&options).unwrap();
    let files = pki.server_files();
    let mut config = ServerConfig {
        http_listen: "127.0.0.1:0".into(),
        data_dir: dir.path().join("data"),
        zenoh: site_server::ServerZenohConfig { listen: vec!["tcp/127.0.0.1:0".into()], ..Default::default() },
        ..ServerConfig::default()
    };
    config.http.tls = Some(site_server::HttpTlsConfig { certificate: files.certificate.clone(), private_key: files.private_key.clone() });
    let server = Server::start(config).await.unwrap();
    let addr = server.http_addr();

    let mut roots = rustls::RootCertStore::empty();
    let ca = std::fs::read(&files.root_ca_certificate).unwrap();
    for cert in rustls::pki_types::pem::PemObject::pem_slice_iter(&ca) {
        roots.add(cert.unwrap()).unwrap();
    }
    #[allow(deprecated)]
    let provider = std::sync::Arc::new(rustls::crypto::ring::default_provider());
    let client = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots)
        .with_no_client_auth();
    let connector = tokio_rustls::TlsConnector::from(std::sync::Arc::new(client));
    let tcp = tokio::net::TcpStream::connect(addr).await.unwrap();
    let name = rustls::pki_types::ServerName::try_from("localhost").unwrap();
    let mut tls = connector.connect(name, tcp).await.unwrap();
    tls.write_all(b"GET /api/v1/health HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n").await.unwrap();
    let mut response = Vec::new();
    let _ = tls.read_to_end(&mut response).await;
    let text = String::from_utf8_lossy(&response);
    assert!(text.starts_with("HTTP/1.1 200"), "{text}");
    assert!(text.contains("\"status\":\"ok\""), "{text}");

    // Plain HTTP to the HTTPS port gets no answer: the handshake fails and is counted.
    let plain = tokio::task::spawn_blocking(move || {
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        s.write_all(b"GET /api/v1/health HTTP/1.1\r\nHost: localhost\r\n\r\n").unwrap();
        let mut buf = Vec::new();
        let _ = s.read_to_end(&mut buf);
        String::from_utf8_lossy(&buf).to_string()
    })
    .await
    .unwrap();
    assert!(!plain.contains("200 OK"), "{plain}");
    let counted = wait_for(Duration::from_secs(10), || {
        server.metrics().render().contains("sitetrack_http_refused_total{reason=\"tls_handshake\"} 1").then_some(())
    });
    assert!(counted.await.is_some(), "the failed handshake is counted");
    server.shutdown().await.unwrap();
}
