//! The workspace's dependency rules (ARCHITECTURE.md, "Which crate may depend on
//! which"), read from `cargo metadata`: every edge between sitetrack's crates — normal,
//! build, dev, optional (feature-gated) alike — must be allowed, and the pure crates and
//! the server without its demo must not reach what they promise not to link.

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

use serde_json::Value;

/// How a crate may use another: as a normal dependency, or only as an optional
/// (feature-gated) or dev one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Allowed {
    Always,
    FeatureOrDev,
}

/// The table of ARCHITECTURE.md.
fn rules() -> BTreeMap<&'static str, Vec<(&'static str, Allowed)>> {
    use Allowed::*;
    BTreeMap::from([
        ("sitetrack-proto", vec![]),
        ("sitetrack-ros", vec![]),
        ("sitetrack-common", vec![]),
        ("sitetrack-perception", vec![("sitetrack-proto", Always)]),
        ("sitetrack-sim", vec![("sitetrack-perception", Always), ("sitetrack-proto", Always)]),
        (
            "robot-agent",
            vec![
                ("sitetrack-perception", Always),
                ("sitetrack-ros", Always),
                ("sitetrack-proto", Always),
                ("sitetrack-common", Always),
                ("sitetrack-sim", Always),
            ],
        ),
        ("sitetrack-site", vec![("sitetrack-perception", Always), ("sitetrack-proto", Always)]),
        (
            "site-server",
            vec![
                ("sitetrack-site", Always),
                ("sitetrack-perception", Always),
                ("sitetrack-proto", Always),
                ("sitetrack-common", Always),
                ("robot-agent", FeatureOrDev),
                ("sitetrack-sim", FeatureOrDev),
            ],
        ),
    ])
}

fn cargo(args: &[&str]) -> String {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let manifest = concat!(env!("CARGO_MANIFEST_DIR"), "/../Cargo.toml");
    let out = Command::new(cargo).args(args).args(["--manifest-path", manifest]).output().expect("cargo runs");
    assert!(out.status.success(), "cargo {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).expect("utf-8")
}

/// Every edge between workspace crates: (from, to, kind, optional).
fn workspace_edges(meta: &Value) -> Vec<(String, String, String, bool)> {
    let members: BTreeSet<&str> = meta["workspace_members"].as_array().expect("members").iter().filter_map(Value::as_str).collect();
    let mut edges = Vec::new();
    for p in meta["packages"].as_array().expect("packages") {
        if !members.contains(p["id"].as_str().unwrap_or_default()) {
            continue;
        }
        let from = p["name"].as_str().unwrap_or_default().to_string();
        for d in p["dependencies"].as_array().expect("dependencies") {
            if d["path"].is_string() {
                let kind = d["kind"].as_str().unwrap_or("normal").to_string();
                edges.push((from.clone(), d["name"].as_str().unwrap_or_default().to_string(), kind, d["optional"].as_bool() == Some(true)));
            }
        }
    }
    edges
}

/// Edges that break `rules`.
fn violations(edges: &[(String, String, String, bool)], rules: &BTreeMap<&'static str, Vec<(&'static str, Allowed)>>) -> Vec<String> {
    edges
        .iter()
        .filter(|(from, to, kind, optional)| {
            let Some(allowed) = rules.get(from.as_str()) else { return true };
            match allowed.iter().find(|(name, _)| name == to) {
                None => true,
                Some((_, Allowed::Always)) => false,
                Some((_, Allowed::FeatureOrDev)) => !(*optional || kind == "dev"),
            }
        })
        .map(|(from, to, kind, optional)| format!("{from} -> {to} ({kind}{})", if *optional { ", optional" } else { "" }))
        .collect()
}

#[test]
fn every_edge_between_our_crates_is_allowed() {
    let meta: Value = serde_json::from_str(&cargo(&["metadata", "--format-version", "1", "--no-deps"])).expect("metadata is JSON");
    let edges = workspace_edges(&meta);
    let rules = rules();
    let names: BTreeSet<String> =
        meta["packages"].as_array().expect("packages").iter().map(|p| p["name"].as_str().unwrap_or_default().to_string()).collect();
    for name in &names {
        assert!(rules.contains_key(name.as_str()), "{name} has no row in the dependency rules (ARCHITECTURE.md)");
    }
    assert_eq!(violations(&edges, &rules), Vec::<String>::new());
    assert!(
        edges.iter().any(|(f, t, _, _)| f == "sitetrack-site" && t == "sitetrack-perception"),
        "the site fusion uses the perception's assignment"
    );
}

#[test]
fn a_forbidden_edge_is_caught() {
    let edges = vec![
        ("sitetrack-perception".to_string(), "sitetrack-common".to_string(), "normal".to_string(), false),
        ("site-server".to_string(), "robot-agent".to_string(), "normal".to_string(), false),
        ("site-server".to_string(), "robot-agent".to_string(), "dev".to_string(), false),
        ("sitetrack-sim".to_string(), "robot-agent".to_string(), "dev".to_string(), false),
    ];
    assert_eq!(
        violations(&edges, &rules()),
        ["sitetrack-perception -> sitetrack-common (normal)", "site-server -> robot-agent (normal)", "sitetrack-sim -> robot-agent (dev)"]
    );
}

/// Packages `cargo tree` lists for `args`, by name.
fn tree(args: &[&str]) -> BTreeSet<String> {
    let mut full = vec!["tree", "-e", "normal", "--prefix", "none", "--format", "{p}"];
    full.extend_from_slice(args);
    cargo(&full).lines().filter_map(|l| l.split_whitespace().next()).map(str::to_string).collect()
}

#[test]
fn the_pure_crates_and_the_bare_server_do_not_link_what_they_must_not() {
    let perception = tree(&["-p", "sitetrack-perception"]);
    for banned in ["zenoh", "tokio", "rusqlite", "mcap", "plotters", "sitetrack-common"] {
        assert!(!perception.contains(banned), "sitetrack-perception reaches {banned}");
    }
    // The site server's core is fuzzed as it is: no networking, runtime, HTTP or database.
    let site = tree(&["-p", "sitetrack-site"]);
    for banned in ["zenoh", "tokio", "axum", "hyper", "rusqlite", "libsqlite3-sys", "sitetrack-common"] {
        assert!(!site.contains(banned), "sitetrack-site reaches {banned}");
    }
    let sim = tree(&["-p", "sitetrack-sim", "--no-default-features"]);
    for banned in ["zenoh", "tokio", "plotters", "image"] {
        assert!(!sim.contains(banned), "sitetrack-sim without figures reaches {banned}");
    }
    let server = tree(&["-p", "site-server", "--no-default-features"]);
    for banned in ["plotters", "image", "mcap", "zstd-sys", "lz4-sys", "robot-agent", "sitetrack-sim", "sitetrack-ros"] {
        assert!(!server.contains(banned), "site-server without its demo reaches {banned}");
    }
    assert!(server.contains("sitetrack-site") && server.contains("zenoh"), "{server:?}");
}

#[test]
fn tls_has_one_crypto_provider_ring() {
    for package in ["site-server", "robot-agent"] {
        let deps = tree(&["-p", package]);
        assert!(deps.contains("ring") && deps.contains("rustls"), "{package}: {deps:?}");
        for banned in ["aws-lc-rs", "aws-lc-sys", "cmake", "openssl-sys"] {
            assert!(!deps.contains(banned), "{package} reaches {banned}: one provider, no CMake");
        }
    }
}
