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
        vec!["demo", "--scene", "moon"],
        vec!["demo", "--scene", "/nonexistent/scene.toml"],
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
    // Listeners off loopback without their security are refused, naming the setting.
    for (text, setting) in [
        ("[zenoh]\nlisten = [\"tcp/0.0.0.0:7447\"]\n", "zenoh.listen"),
        ("http_listen = \"0.0.0.0:8080\"\n", "http.tls"),
        ("http_listen = \"10.1.2.3:8080\"\n[http]\nrequire_tokens = false\nbehind_proxy = true\n", "http.require_tokens"),
    ] {
        std::fs::write(&bad, text).unwrap();
        let out = site_server(&["serve", "--config", bad.to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{text}: {stderr}");
        assert!(stderr.contains(setting), "{text}: {stderr}");
    }
}

#[test]
fn certs_and_tokens_from_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let pki = dir.path().join("pki");
    let pki = pki.to_str().unwrap();
    let out = site_server(&["certs", "init", "--san", "localhost", "--san", "10.0.0.2", "--dir", pki]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("[zenoh.tls]"));
    assert_eq!(site_server(&["certs", "robot", "robot-1", "--dir", pki]).status.code(), Some(0));
    assert_eq!(site_server(&["certs", "robot", "Robot 1", "--dir", pki]).status.code(), Some(2));
    assert_eq!(site_server(&["certs", "viewer", "robot-1", "--dir", pki]).status.code(), Some(2), "a robot's name is taken");
    assert_eq!(site_server(&["certs", "init", "--san", "x", "--dir", pki]).status.code(), Some(2), "one CA per directory");

    let config = dir.path().join("server.toml");
    std::fs::write(&config, format!("data_dir = {:?}\n", dir.path().join("data").display().to_string())).unwrap();
    let config = config.to_str().unwrap();
    let out = site_server(&["token", "create", "--user", "ana", "--scope", "read", "--config", config]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let token = String::from_utf8_lossy(&out.stdout).trim().to_string();
    assert!(token.starts_with("st_"), "{token}");
    let id = &token[3..19];
    let list = String::from_utf8_lossy(&site_server(&["token", "list", "--config", config]).stdout).to_string();
    assert!(list.contains(id) && list.contains("ana") && list.contains("active") && !list.contains(&token), "{list}");
    assert_eq!(site_server(&["token", "create", "--user", "bo", "--scope", "root", "--config", config]).status.code(), Some(2));
    assert_eq!(site_server(&["token", "revoke", id, "--config", config]).status.code(), Some(0));
    assert_eq!(site_server(&["token", "revoke", "0000000000000000", "--config", config]).status.code(), Some(2));
    let list = String::from_utf8_lossy(&site_server(&["token", "list", "--config", config]).stdout).to_string();
    assert!(list.contains("revoked"), "{list}");
}
