//! Helpers the Zenoh and ROS 2 tests share.

/// A Zenoh session listening on a loopback port it picks itself, and the endpoint it
/// bound (read back from the session: no probing for a free port).
pub async fn listener() -> (zenoh::Session, String) {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").expect("mode");
    c.insert_json5("listen/endpoints", "[\"tcp/127.0.0.1:0\"]").expect("listen");
    c.insert_json5("connect/endpoints", "[]").expect("connect");
    c.insert_json5("scouting/multicast/enabled", "false").expect("scouting");
    let session = zenoh::open(c).await.expect("open listener session");
    let endpoint = session.info().locators().await.first().map(ToString::to_string).expect("a bound endpoint");
    (session, endpoint)
}

/// Writes the tests' ONNX person detector (tests/camera/detector_oracle.py: red is class
/// 0, blue class 1) for a 512 x 256 input to `path`.
#[allow(dead_code)] // not every test binary runs the detector
pub fn test_detector_model(path: &std::path::Path) {
    let out = std::process::Command::new("python3")
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/camera/detector_oracle.py"))
        .arg("model")
        .arg(path)
        .args(["--width", "512", "--height", "256", "--stride", "8"])
        .output()
        .expect("python3 runs");
    assert!(out.status.success(), "detector_oracle.py (pip install -r tests/requirements.txt): {}", String::from_utf8_lossy(&out.stderr));
}
