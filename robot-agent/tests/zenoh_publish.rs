//! robot-agent publishes over Zenoh on loopback (explicit endpoints, scouting off):
//! contiguous `TrackFrame` seqs, decodable payloads, status messages and a liveliness
//! token that goes away when the agent stops.

mod common;

use std::process::Command;
use std::time::Duration;

use sitetrack_proto as wire;
use zenoh::sample::SampleKind;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn agent_binary_publishes_frames_status_and_liveliness() {
    let (session, endpoint) = common::listener().await;
    let site = wire::Id::parse("test-site").expect("id");
    let frames = session.declare_subscriber(wire::keys::all_tracks(&site)).await.expect("subscriber");
    let status = session.declare_subscriber(wire::keys::all_status(&site)).await.expect("subscriber");
    let alive = session.liveliness().declare_subscriber(wire::keys::all_liveliness(&site)).await.expect("liveliness");

    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = dir.path().join("agent.toml");
    std::fs::write(
        &cfg,
        format!(
            "[agent]\nsite_id = \"test-site\"\nrobot_id = \"r7\"\nstatus_period_ms = 500\n\
             [source]\nkind = \"sim\"\nrealtime = true\n[source.sim]\nduration_secs = 4.0\nseed = 3\n\
             [zenoh]\nconnect = [\"{endpoint}\"]\nlisten = [\"tcp/127.0.0.1:0\"]\n"
        ),
    )
    .expect("write config");
    let agent =
        tokio::task::spawn_blocking(move || Command::new(env!("CARGO_BIN_EXE_robot-agent")).arg("run").arg("--config").arg(&cfg).output());

    let mut seqs = Vec::new();
    let mut persons = 0;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    while seqs.len() < 40 {
        let Ok(Ok(sample)) = tokio::time::timeout_at(deadline, frames.recv_async()).await else { break };
        assert_eq!(sample.key_expr().as_str(), "sitetrack/test-site/robot/r7/tracks");
        let f = wire::TrackFrame::decode(&sample.payload().to_bytes()).expect("a valid TrackFrame");
        assert_eq!((f.site_id.as_str(), f.robot_id.as_str()), ("test-site", "r7"));
        persons += f.tracks.iter().filter(|t| t.label == wire::Label::Person).count();
        seqs.push(f.seq);
    }
    let out = agent.await.expect("join").expect("agent ran");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // The agent's own listener (port 0 in its config) is announced with the port it bound.
    let stdout = String::from_utf8_lossy(&out.stdout);
    let announced: Vec<&str> = stdout
        .lines()
        .filter_map(|l| l.strip_prefix("listening zenoh=tcp/127.0.0.1:"))
        .filter(|p| p.parse::<u16>().is_ok_and(|p| p != 0))
        .collect();
    assert_eq!(announced.len(), 1, "one listening line with a bound port: {stdout}");
    assert!(seqs.len() >= 30, "received {} of 40 frames", seqs.len());
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "seq not contiguous: {seqs:?}");
    assert!(persons > 0, "no person track in 4 s of the experiment");

    let mut statuses = 0;
    while let Ok(Some(s)) = status.try_recv() {
        let st = wire::RobotStatus::decode(&s.payload().to_bytes()).expect("a valid RobotStatus");
        assert_eq!(st.robot_id.as_str(), "r7");
        assert!(st.frame_rate_hz.is_finite() && st.frame_rate_hz >= 0.0, "{st:?}");
        statuses += 1;
    }
    assert!(statuses >= 4, "{statuses} status messages");

    let mut kinds = Vec::new();
    while let Ok(Ok(s)) = tokio::time::timeout(Duration::from_secs(3), alive.recv_async()).await {
        assert_eq!(s.key_expr().as_str(), "sitetrack/test-site/robot/r7");
        kinds.push(s.kind());
        if s.kind() == SampleKind::Delete {
            break;
        }
    }
    assert_eq!(kinds.first(), Some(&SampleKind::Put), "token seen alive: {kinds:?}");
    assert_eq!(kinds.last(), Some(&SampleKind::Delete), "token gone after the agent stopped: {kinds:?}");
    session.close().await.expect("close");
}

/// The safety state is the robot's own: with the site server gone, a subscriber on board
/// (connected to the agent's own listener) keeps getting one per scan.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn safety_states_keep_coming_on_board_with_the_site_server_gone() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;

    let (server, endpoint) = common::listener().await;
    let site = wire::Id::parse("test-site").expect("id");
    let at_server = server.declare_subscriber(wire::keys::all_safety(&site)).await.expect("subscriber");
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = dir.path().join("agent.toml");
    std::fs::write(
        &cfg,
        format!(
            "[agent]\nsite_id = \"test-site\"\nrobot_id = \"r8\"\n\
             [source]\nkind = \"sim\"\nrealtime = true\n[source.sim]\nduration_secs = 8.0\nseed = 3\n\
             [zenoh]\nconnect = [\"{endpoint}\"]\nlisten = [\"tcp/127.0.0.1:0\"]\n"
        ),
    )
    .expect("write config");
    let mut agent = std::process::Command::new(env!("CARGO_BIN_EXE_robot-agent"))
        .arg("run")
        .arg("--config")
        .arg(&cfg)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("agent starts");
    let stdout = agent.stdout.take().expect("stdout");
    // Read stdout to its end (a closed pipe would fail the agent's later prints).
    let (tx, rx) = std::sync::mpsc::channel();
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for l in BufReader::new(stdout).lines().map_while(Result::ok) {
            if let Some(e) = l.strip_prefix("listening zenoh=") {
                let _ = tx.send(e.to_string());
            } else if l.starts_with("published ") {
                let _ = done_tx.send(l);
            }
        }
    });
    let line = tokio::task::spawn_blocking(move || rx.recv_timeout(Duration::from_secs(30)))
        .await
        .expect("join")
        .expect("the agent announces its listener");

    // The on-board subscriber: a session of its own, connected to the agent only.
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").expect("mode");
    c.insert_json5("listen/endpoints", "[]").expect("listen");
    c.insert_json5("connect/endpoints", &format!("[\"{line}\"]")).expect("connect");
    c.insert_json5("scouting/multicast/enabled", "false").expect("scouting");
    let on_board = zenoh::open(c).await.expect("on-board session");
    let states = on_board.declare_subscriber(wire::keys::safety(&site, &wire::Id::parse("r8").expect("id"))).await.expect("subscriber");

    // The server sees states, then goes away.
    let first =
        tokio::time::timeout(Duration::from_secs(20), at_server.recv_async()).await.expect("a state at the server").expect("sample");
    assert!(wire::SafetyState::decode(&first.payload().to_bytes()).is_ok());
    drop(at_server);
    server.close().await.expect("server gone");

    let mut seqs = Vec::new();
    let mut levels = std::collections::BTreeSet::new();
    while let Ok(Ok(s)) = tokio::time::timeout(Duration::from_secs(5), states.recv_async()).await {
        let st = wire::SafetyState::decode(&s.payload().to_bytes()).expect("a valid SafetyState");
        assert_eq!(st.robot_id.as_str(), "r8");
        levels.insert(st.level.as_str());
        seqs.push(st.seq);
    }
    let status = tokio::task::spawn_blocking(move || agent.wait()).await.expect("join").expect("agent ran");
    assert!(status.success());
    // The agent's summary: "published N frames, M safety states ...". A loaded machine may
    // drop late scans at the source (realtime pacing), so the last seq is read from it.
    let done = done_rx.recv_timeout(Duration::from_secs(5)).expect("the agent prints its summary");
    let count = |what: &str| -> u64 {
        let words: Vec<&str> = done.split([' ', ',', '(']).filter(|w| !w.is_empty()).collect();
        let at = words.iter().position(|w| *w == what).unwrap_or_else(|| panic!("no {what:?} in {done:?}"));
        words[at - 1].parse().unwrap_or_else(|_| panic!("a count before {what:?} in {done:?}"))
    };
    let published = count("frames");
    assert_eq!(count("safety"), published, "one safety state per scan, none rejected: {done}");
    // 8 s at 10 Hz: the scans after the server left still came, one state each, in order.
    assert_eq!(published + count("dropped"), 80, "the run's 80 scans: {done}");
    assert!(seqs.len() >= 40, "{} states on board after the server left: {seqs:?}", seqs.len());
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "one state per scan: {seqs:?}");
    assert_eq!(seqs.last().copied(), published.checked_sub(1), "to the run's last scan: {done}");
    assert!(levels.contains("stop"), "the warm-up is a stop: {levels:?}");
    on_board.close().await.expect("close");
}
