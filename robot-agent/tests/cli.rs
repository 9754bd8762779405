//! The command line as other programs script it (DESIGN.md §3.5).

use std::process::Command;

fn agent() -> Command {
    Command::new(env!("CARGO_BIN_EXE_robot-agent"))
}

#[test]
fn help_and_bad_usage_exit_codes() {
    let help = agent().arg("--help").output().expect("runs");
    assert!(help.status.success());
    assert!(String::from_utf8_lossy(&help.stdout).contains("eval"));
    let bad = agent().args(["eval", "--seed", "nope"]).output().expect("runs");
    assert_eq!(bad.status.code(), Some(2));
    let bad = agent().args(["eval", "--duration-secs", "-3"]).output().expect("runs");
    assert_eq!(bad.status.code(), Some(2));
    let bad = agent().args(["sim", "--mode", "radar"]).output().expect("runs");
    assert_eq!(bad.status.code(), Some(2));
}

#[test]
fn a_bad_config_file_exits_2_with_its_name() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[grid]\ngamma = 3.0\n").expect("write");
    let out = agent().args(["sim", "--duration-secs", "1", "--config"]).arg(&path).output().expect("runs");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.toml") && err.contains("grid.gamma"), "{err}");
}

#[test]
fn eval_over_seeds_summarises_each_seeds_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = agent().args(["eval", "--duration-secs", "10", "--seeds", "3-4", "--json", "--out"]).arg(dir.path()).output().expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(v["seeds"], serde_json::json!([3, 4]));
    // Each seed's own metrics.json; the summary is their mean and spread.
    let per_seed: Vec<serde_json::Value> = [3, 4]
        .iter()
        .map(|s| {
            let text = std::fs::read_to_string(dir.path().join(format!("seed-{s}/metrics.json"))).expect("per-seed metrics");
            serde_json::from_str(&text).expect("json")
        })
        .collect();
    for mode in ["lidar_only", "fusion"] {
        for key in ["estimates", "coverage", "mota", "idf1"] {
            let values: Vec<f64> = per_seed.iter().map(|m| m[mode][key].as_f64().expect("number")).collect();
            let s = &v[mode][key];
            let mean = (values[0] + values[1]) / 2.0;
            assert!((s["mean"].as_f64().expect("mean") - mean).abs() < 1e-9, "{mode}.{key}: {s} vs {values:?}");
            assert!((s["sd"].as_f64().expect("sd") - (values[0] - values[1]).abs() / 2.0).abs() < 1e-9, "{mode}.{key}: {s}");
            assert_eq!(s["min"].as_f64(), Some(values[0].min(values[1])));
        }
    }
    let table = agent().args(["eval", "--duration-secs", "5", "--seeds", "1,2"]).output().expect("runs");
    assert!(table.status.success());
    assert!(String::from_utf8_lossy(&table.stdout).contains("fusion / lidar-only person estimates"));
    for bad in ["5-1", "x", "", "1-5000"] {
        let out = agent().args(["eval", "--seeds", bad]).output().expect("runs");
        assert_eq!(out.status.code(), Some(2), "--seeds {bad:?}");
    }
}

#[test]
fn eval_runs_named_scenes_and_scene_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("one-worker.toml");
    std::fs::write(&file, "name = \"one-worker\"\n[[workers]]\npath = [[2.0, 5.5], [5.0, 5.5]]\n[[machines]]\nroute = { path = [[7.25, 2.5], [7.25, 4.5]] }\n")
        .expect("write");
    let scenes = format!("slow,machine,{}", file.display());
    let out = agent().args(["eval", "--duration-secs", "10", "--scenes", &scenes, "--json"]).output().expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(v["slow"]["scene"]["workers"][0]["speed_mps"][1], 0.35);
    assert_eq!(v["machine"]["scene"]["machines"][0]["length_m"], 2.0);
    assert_eq!(v["one-worker"]["scene"]["workers"].as_array().map(Vec::len), Some(1));
    assert!(v["machine"]["fusion"]["machine_person_tracks"]["mean"].is_number(), "{v}");
    assert!(v["slow"]["fusion"]["coverage"]["mean"].is_number(), "{v}");
    for bad in ["moon", "missing.toml"] {
        let out = agent().args(["eval", "--scenes", bad]).output().expect("runs");
        assert_eq!(out.status.code(), Some(2), "{bad}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("unknown scene") || err.contains("cannot read scene"), "{err}");
    }
}

#[test]
fn eval_json_and_out_dir() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = agent().args(["eval", "--duration-secs", "20", "--seed", "2", "--json", "--out"]).arg(dir.path()).output().expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    for mode in ["lidar_only", "fusion"] {
        for key in ["estimates", "mean_distance_error_m", "coverage", "mota", "idf1", "id_switches", "false_person_tracks"] {
            assert!(v[mode][key].is_number(), "{mode}.{key} missing in {v}");
        }
        for key in ["stop_required_frames", "missed_stops", "stop_frames", "caution_frames", "false_stops", "false_stop_rate"] {
            assert!(v[mode][key].is_number(), "{mode}.{key} missing in {v}");
        }
    }
    // The first seconds are a stop (warm-up): every run has stop frames.
    assert!(v["fusion"]["stop_frames"].as_u64().unwrap() >= 30, "{v}");
    for f in [
        "fig7_positions.png",
        "fig8_distance_error.png",
        "tracks_fusion.csv",
        "tracks_lidar_only.csv",
        "mot/gt.txt",
        "mot/fusion.txt",
        "mot/lidar_only.txt",
        "metrics.json",
        "safety_fusion.csv",
        "safety_lidar_only.csv",
    ] {
        let p = dir.path().join(f);
        let meta = std::fs::metadata(&p).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(meta.len() > 0, "{f} is empty");
    }
    let png = std::fs::read(dir.path().join("fig7_positions.png")).expect("read");
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let csv = std::fs::read_to_string(dir.path().join("tracks_fusion.csv")).expect("read");
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("stamp_ns,robot_id,track_id,label,x,y,vx,vy,half_width,state,confidence"));
    let rows: Vec<&str> = lines.collect();
    assert!(rows.iter().any(|r| r.contains(",person,")), "fusion labels persons");
    assert!(rows.iter().all(|r| r.split(',').count() == 11));
    let safety = std::fs::read_to_string(dir.path().join("safety_fusion.csv")).expect("read");
    assert_eq!(safety.lines().next(), Some(sitetrack_sim::SAFETY_CSV_HEADER));
    assert_eq!(safety.lines().count(), 201, "a row per frame of 20 s at 10 Hz");
    assert!(
        safety.lines().nth(1).is_some_and(|r| r.split(',').nth(1) == Some("stop")),
        "the first frame is a stop (the warm-up's at least)"
    );
    // MOT ground truth: frame,id,-1,-1,-1,-1,conf,x,y,z with frames from 1.
    let gt = std::fs::read_to_string(dir.path().join("mot/gt.txt")).expect("read");
    let first: Vec<&str> = gt.lines().next().expect("a row").split(',').collect();
    assert_eq!(first.len(), 10);
    assert_eq!(first[0], "1");
    // The figures in metrics.json equal the printed ones.
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("metrics.json")).expect("read")).expect("json");
    assert_eq!(saved["fusion"]["estimates"], v["fusion"]["estimates"]);
}

#[test]
fn sim_writes_the_track_csv() {
    let dir = tempfile::tempdir().expect("tempdir");
    let csv = dir.path().join("t.csv");
    let out = agent().args(["sim", "--duration-secs", "15", "--mode", "lidar-only", "--tracks-csv"]).arg(&csv).output().expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(&csv).expect("read");
    assert!(text.lines().count() > 10);
    assert!(text.lines().skip(1).all(|l| l.contains(",unknown,")), "lidar-only has no labels");
    assert!(String::from_utf8_lossy(&out.stdout).contains("lidar_only"));
}

#[test]
fn sim_config_file_sets_the_lidar() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("sim.toml");
    std::fs::write(&path, "[lidar]\nbeams = 32\nsamples_per_beam = 360\n").expect("write");
    let out = agent().args(["eval", "--duration-secs", "5", "--json", "--sim-config"]).arg(&path).output().expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::write(&path, "[lidar]\nbeams = 0\n").expect("write");
    let out = agent().args(["eval", "--duration-secs", "5", "--sim-config"]).arg(&path).output().expect("runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("lidar.beams"));
}

#[test]
fn a_sim_config_file_holds_unless_a_flag_is_given() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("sim.toml");
    std::fs::write(&path, "duration_secs = 2.0\nseed = 5\n").expect("write");
    let run = |extra: &[&str]| -> serde_json::Value {
        let out = agent().args(["eval", "--json", "--sim-config"]).arg(&path).args(extra).output().expect("runs");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
        v["run"].clone()
    };
    let file = run(&[]);
    assert_eq!((file["duration_secs"].as_f64(), file["seed"].as_u64(), file["frames"].as_u64()), (Some(2.0), Some(5), Some(20)));
    let flags = run(&["--duration-secs", "1", "--seed", "9"]);
    assert_eq!((flags["duration_secs"].as_f64(), flags["seed"].as_u64(), flags["frames"].as_u64()), (Some(1.0), Some(9), Some(10)));
    let one = run(&["--seed", "9"]);
    assert_eq!((one["duration_secs"].as_f64(), one["seed"].as_u64()), (Some(2.0), Some(9)), "only the given flag overrides");
}
