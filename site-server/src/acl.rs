//! The server's Zenoh access control, generated from its `[robots]` and viewer lists:
//! default deny, one policy per robot, one for the viewers.
//!
//! Zenoh reads it when the session opens, so adding or revoking a robot restarts the
//! server. Its subjects are certificate common names, so it is what authenticates a key:
//! robot `X` may only put (and declare its liveliness token, its advanced publisher's
//! cache queryable and heartbeat) under `sitetrack/{site}/robot/X/`. The advanced
//! publisher's keys end in `@adv/...` chunks, which `**` never matches, so they are
//! listed. Flows are from the server's side: what a robot sends is `ingress`, the
//! server's declarations and queries to it are `egress`. A viewer may subscribe and query
//! and receives puts and replies; it may put nothing.

use serde_json::{Value, json};
use sitetrack_proto::Id;

/// The `access_control` section of the server's Zenoh configuration.
pub fn access_control<'a>(site: &Id, robots: impl IntoIterator<Item = &'a Id>, viewers: &[Id]) -> Value {
    let prefix = format!("sitetrack/{site}/robot");
    let robots: Vec<&Id> = robots.into_iter().collect();
    // What every robot session receives from the server: its subscriptions (tracks,
    // status, robot and run liveliness), the advanced subscriber's liveliness token, heartbeat
    // subscription and cache queries.
    let all = [format!("{prefix}/*"), format!("{prefix}/*/*"), format!("{prefix}/*/run/*"), format!("{prefix}/*/*/@adv/**")];
    let mut rules = vec![json!({
        "id": "server-to-robots",
        "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query", "liveliness_token"],
        "flows": ["egress"],
        "permission": "allow",
        "key_exprs": all,
    })];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for robot in &robots {
        let own = [format!("{prefix}/{robot}"), format!("{prefix}/{robot}/**"), format!("{prefix}/{robot}/*/@adv/**")];
        rules.push(json!({
            "id": format!("robot-{robot}"),
            "messages": ["put", "liveliness_token", "declare_queryable", "reply", "declare_liveliness_subscriber", "liveliness_query"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": own,
        }));
        subjects.push(json!({ "id": format!("robot-{robot}"), "cert_common_names": [robot.as_str()] }));
        policies.push(json!({
            "id": format!("robot-{robot}"),
            "rules": [format!("robot-{robot}"), "server-to-robots"],
            "subjects": [format!("robot-{robot}")],
        }));
    }
    if !viewers.is_empty() {
        let site_keys = [format!("sitetrack/{site}/**"), format!("{prefix}/*/*/@adv/**")];
        rules.push(json!({
            "id": "viewer-asks",
            "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": site_keys,
        }));
        // A viewer's advanced subscriber announces itself; a token on a robot's own key
        // would make that robot look online.
        rules.push(json!({
            "id": "viewer-subscriber-token",
            "messages": ["liveliness_token"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [format!("{prefix}/*/*/@adv/sub/**")],
        }));
        rules.push(json!({
            "id": "viewer-receives",
            "messages": ["put", "reply", "liveliness_token", "declare_queryable"],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": site_keys,
        }));
        subjects.push(json!({ "id": "viewers", "cert_common_names": viewers.iter().map(Id::as_str).collect::<Vec<_>>() }));
        policies.push(json!({
            "id": "viewers",
            "rules": ["viewer-asks", "viewer-subscriber-token", "viewer-receives"],
            "subjects": ["viewers"],
        }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_robot_gets_its_own_keys_and_viewers_put_nothing() {
        let id = |s: &str| Id::parse(s).unwrap();
        let acl = access_control(&id("a"), [&id("robot-1"), &id("robot-2")], &[id("ops")]);
        assert_eq!(acl["default_permission"], "deny");
        let rule = |name: &str| acl["rules"].as_array().unwrap().iter().find(|r| r["id"] == name).unwrap().clone();
        let r1 = rule("robot-robot-1");
        assert_eq!(r1["flows"], json!(["ingress"]));
        assert!(r1["key_exprs"].as_array().unwrap().iter().all(|k| k.as_str().unwrap().starts_with("sitetrack/a/robot/robot-1")));
        assert!(r1["key_exprs"].as_array().unwrap().contains(&json!("sitetrack/a/robot/robot-1/*/@adv/**")));
        // Every key a robot publishes on is its own: tracks, status, safety.
        for key in [sitetrack_proto::keys::tracks, sitetrack_proto::keys::status, sitetrack_proto::keys::safety] {
            let k = zenoh::key_expr::KeyExpr::new(key(&id("a"), &id("robot-1"))).unwrap();
            let covered = r1["key_exprs"]
                .as_array()
                .unwrap()
                .iter()
                .any(|e| zenoh::key_expr::KeyExpr::new(e.as_str().unwrap()).unwrap().includes(&k));
            assert!(covered, "{k} is robot-1's");
        }
        let asks = rule("viewer-asks");
        assert!(!asks["messages"].as_array().unwrap().contains(&json!("put")));
        assert!(!asks["messages"].as_array().unwrap().contains(&json!("liveliness_token")));
        assert_eq!(acl["subjects"].as_array().unwrap().len(), 3);
        // The configuration zenoh is given parses.
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &acl.to_string()).unwrap();
    }
}
