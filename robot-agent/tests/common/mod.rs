//! Helpers the Zenoh tests share.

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
