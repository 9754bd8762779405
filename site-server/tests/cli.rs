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
        vec!["eval", "--robots", "0"],
        vec!["eval", "--robots", "2,40"],
        vec!["eval", "--seeds", "x"],
        vec!["eval", "--seeds", "5-1"],
        vec!["eval", "--duration-secs", "-1"],
        vec!["eval", "--bad-robot", "0.3"],
        vec!["eval", "--scene", "moon"],
        vec!["eval", "--config", "/nonexistent/server.toml"],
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

#[test]
fn site_eval_scores_the_fused_site_against_the_workers_and_writes_mot_files() {
    let dir = tempfile::tempdir().unwrap();
    let out =
        site_server(&["eval", "--robots", "1,3", "--seeds", "1", "--duration-secs", "20", "--json", "--out", dir.path().to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for n in ["1", "3"] {
        let run = &v[n]["runs"][0];
        assert_eq!(run["frames_rejected"], 0, "{run}");
        assert!(run["frames_accepted"].as_u64().unwrap() >= 190 * n.parse::<u64>().unwrap(), "{run}");
        let site = &run["site"];
        // The site over its robots at least as good as its best robot alone on the same
        // workers (up to a little noise), and no worker shown twice for long.
        let (mine, alone) = (site["coverage"].as_f64().unwrap(), run["best_robot_on_site"]["coverage"].as_f64().unwrap());
        assert!(mine > 0.3 && mine >= alone - 0.05, "{n} robots: site {mine} vs best alone {alone}");
        assert!(run["duplicate_share"].as_f64().unwrap() <= 0.05, "{run}");
        // On the view of the robot best in each figure, the site at least as good as it.
        for k in ["coverage", "mota", "idf1"] {
            let (site, own) = (run["site_on_best_view"][k].as_f64().unwrap(), run["best_robot"][k].as_f64().unwrap());
            assert!(site >= own - 0.05, "{n} robots, {k}: site {site} on the best robot's view vs its own {own}");
        }
        let (site, own) = (
            run["site_on_best_view"]["mean_position_error_m"].as_f64().unwrap(),
            run["best_robot"]["mean_position_error_m"].as_f64().unwrap(),
        );
        assert!(site <= own + 0.02, "{n} robots: site position error {site} vs the best robot's {own}");
        // Against each robot on its own view: shares, and the site covers at least what
        // most of them do.
        let share = |k: &str| run["site_at_least_robots"][k].as_f64().unwrap();
        for k in ["coverage", "mota", "idf1", "position_error"] {
            assert!((0.0..=1.0).contains(&share(k)), "{n} robots, {k}: {run}");
        }
        assert!(share("coverage") >= 0.5, "{n} robots: {run}");
        assert_eq!(run["per_robot"].as_array().unwrap().len(), n.parse::<usize>().unwrap());
        let mot = dir.path().join(format!("robots-{n}/seed-1/mot"));
        let lines = |f: &str| std::fs::read_to_string(mot.join(f)).unwrap().lines().count();
        assert!(lines("gt.txt") >= 200 && lines("site.txt") > 0);
        // Each robot alone in the site frame, scored beside the site.
        assert_eq!(run["per_robot_on_site"].as_array().unwrap().len(), n.parse::<usize>().unwrap());
        for k in 1..=n.parse::<usize>().unwrap() {
            assert!(lines(&format!("robot-{k}.txt")) > 0, "{n} robots: robot-{k}.txt");
        }
    }
}

#[test]
fn site_eval_estimates_a_robot_whose_transform_is_off() {
    // Robot 1's configured transform off by 0.3 m and 3 degrees, four robots, 60 s.
    let out = site_server(&["eval", "--robots", "4", "--seeds", "1", "--duration-secs", "60", "--bad-robot", "0.3,3", "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let offsets = v["4"]["runs"][0]["offsets"].as_array().unwrap().clone();
    let bad = &offsets[0];
    assert_eq!(bad["robot"], 1);
    assert!((bad["needed_deg"].as_f64().unwrap() + 3.0).abs() < 0.6, "{bad}");
    assert_eq!(bad["observable"], true, "{bad}");
    assert!(bad["error_m"].as_f64().unwrap() <= 0.1 && bad["error_deg"].as_f64().unwrap() <= 1.0, "{bad}");
    // The others keep (about) their configured frames.
    for o in &offsets[1..] {
        assert!(o["error_m"].as_f64().unwrap() <= 0.15, "{o}");
    }
}
