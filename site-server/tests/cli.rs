//! The `site-server` command line: help, exit codes, bad input.

// Setup failures in tests panic with the error.
#![allow(clippy::unwrap_used)]

use std::process::Command;

fn site_server(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_site-server")).args(args).output().unwrap()
}

#[test]
fn help_succeeds_and_names_the_commands() {
    let out = site_server(&["--help"]);
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("serve") && text.contains("demo"), "{text}");
}

#[test]
fn bad_usage_and_bad_input_exit_2() {
    for args in [
        vec!["launch"],
        vec!["demo", "--robots", "0"],
        vec!["demo", "--listen", "nowhere"],
        vec!["serve", "--config", "/nonexistent/server.toml"],
    ] {
        let out = site_server(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    }
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "site_id = \"Not An Id\"\n").unwrap();
    let out = site_server(&["serve", "--config", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("site_id"));
}
