//! ROS 2 bags written by an outside tool (Python's `rosbags`, tests/ros/write_bag.py)
//! from the simulator's scene, replayed by `robot-agent replay`: the same tracks as the
//! in-process simulator run. Needs `pip install -r tests/requirements.txt`.
#![allow(clippy::unwrap_used)]

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use sitetrack_perception::{Pipeline, PipelineConfig};
use sitetrack_sim::{SimConfig, Simulator};

fn agent() -> Command {
    Command::new(env!("CARGO_BIN_EXE_robot-agent"))
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

const SECS: &str = "20";
const SEED: u64 = 5;

/// Exports the scene and writes it as a bag with rosbags (`compress`: rosbag2's
/// compression, or `chunks-zstd` / `chunks-lz4` for MCAP chunks by Foxglove's writer).
fn write_bag(dir: &Path, compress: &str) -> PathBuf {
    write_bag_secs(dir, compress, SECS)
}

fn write_bag_secs(dir: &Path, compress: &str, secs: &str) -> PathBuf {
    write_bag_with(dir, compress, secs, &[])
}

fn write_bag_with(dir: &Path, compress: &str, secs: &str, extra: &[&str]) -> PathBuf {
    let scene = dir.join(format!("scene-{secs}"));
    let out = agent().args(["sim", "--duration-secs", secs, "--seed", &SEED.to_string(), "--export-scene"]).arg(&scene).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bag = dir.join(format!("bag-{compress}-{secs}{}", extra.join("-")));
    let out = Command::new("python3")
        .arg(root().join("tests/ros/write_bag.py"))
        .arg(&scene)
        .arg(&bag)
        .args(match compress.strip_prefix("chunks-") {
            Some(c) => ["--chunks", c],
            None => ["--compress", compress],
        })
        .args(extra)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "tests/ros/write_bag.py failed (pip install -r tests/requirements.txt installs what it needs):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    bag
}

#[derive(Debug, Clone, PartialEq)]
struct Row {
    stamp_ns: i64,
    id: u64,
    label: String,
    state: String,
    xy: [f64; 2],
}

/// The in-process run: simulator frames straight into the pipeline.
fn in_process() -> Vec<Row> {
    in_process_secs(SECS)
}

fn in_process_secs(secs: &str) -> Vec<Row> {
    let config = PipelineConfig::default();
    let sim = Simulator::new(SimConfig { duration_secs: secs.parse().unwrap(), seed: SEED, ..SimConfig::default() }, &config.camera);
    let mut p = Pipeline::new(config).unwrap();
    let mut rows = Vec::new();
    for f in sim {
        let out = p.process(&f.frame()).unwrap();
        for t in out.tracks {
            rows.push(Row {
                stamp_ns: out.stamp_ns,
                id: t.id,
                label: t.label.as_str().into(),
                state: t.state.as_str().into(),
                xy: [t.x, t.y],
            });
        }
    }
    rows
}

fn read_csv(path: &Path) -> Vec<Row> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next().unwrap(), "stamp_ns,robot_id,track_id,label,x,y,vx,vy,half_width,state,confidence");
    lines
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            Row {
                stamp_ns: c[0].parse().unwrap(),
                id: c[2].parse().unwrap(),
                label: c[3].into(),
                state: c[9].into(),
                xy: [c[4].parse().unwrap(), c[5].parse().unwrap()],
            }
        })
        .collect()
}

fn replay(bag: &Path, csv: &Path, extra: &[&str]) -> serde_json::Value {
    let out = agent().arg("replay").arg("--bag").arg(bag).arg("--tracks-csv").arg(csv).arg("--json").args(extra).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn assert_same_tracks(replayed: &[Row], reference: &[Row]) {
    assert!(reference.iter().any(|r| r.label == "person"), "the scene has person tracks");
    assert_eq!(replayed.len(), reference.len(), "track rows");
    for (a, b) in replayed.iter().zip(reference) {
        assert_eq!((a.stamp_ns, a.id, &a.label, &a.state), (b.stamp_ns, b.id, &b.label, &b.state));
        // The CSV prints positions to the millimetre or finer.
        assert!((a.xy[0] - b.xy[0]).abs() < 1e-3 && (a.xy[1] - b.xy[1]).abs() < 1e-3, "{a:?} vs {b:?}");
    }
}

#[test]
fn a_rosbags_bag_replays_to_the_in_process_tracks() {
    let dir = tempfile::tempdir().unwrap();
    let bag = write_bag(dir.path(), "none");
    let reference = in_process();
    let csv = dir.path().join("tracks.csv");
    let s = replay(&bag, &csv, &[]);
    assert_same_tracks(&read_csv(&csv), &reference);
    // Every scan paired with its pose and detections (stamped 12 ms later); the IMU topic
    // skipped; the corrupt detection array counted; NaN points counted.
    assert_eq!(s["pairing"]["scans"], 200);
    assert_eq!(s["pairing"]["paired"], 200);
    assert_eq!(s["pairing"]["with_detections"], 200);
    assert_eq!(s["messages"]["other_topics"], 1000);
    assert_eq!(s["intake"]["detections_bad"], 1);
    assert_eq!(s["intake"]["points_non_finite"], 1000);
    assert_eq!(s["intake"]["cloud_frame_mismatch"], 0, "cloud and odometry both in camera_init");
    assert_eq!(s["frames_processed"], 200);
    assert!(s["bag_error"].is_null());

    // The .mcap file itself, and the metadata.yaml, name the same bag.
    let mcap = std::fs::read_dir(&bag).unwrap().map(|e| e.unwrap().path()).find(|p| p.extension().is_some_and(|e| e == "mcap")).unwrap();
    let csv2 = dir.path().join("tracks2.csv");
    replay(&mcap, &csv2, &[]);
    assert_eq!(std::fs::read(&csv).unwrap(), std::fs::read(&csv2).unwrap());
    replay(&bag.join("metadata.yaml"), &csv2, &[]);
    assert_eq!(std::fs::read(&csv).unwrap(), std::fs::read(&csv2).unwrap());

    // lidar-only ignores the boxes: fewer person rows than fusion.
    let lidar = dir.path().join("lidar.csv");
    replay(&bag, &lidar, &["--mode", "lidar-only"]);
    let persons = |rows: &[Row]| rows.iter().filter(|r| r.label == "person").count();
    assert!(persons(&read_csv(&lidar)) < persons(&reference));
}

/// The fisheye of write_bag.py --images: 640 x 640, equidistant, f = 140 px, no distortion.
#[cfg(feature = "onnx")]
const FISHEYE_INFO: &str = "image_width: 640\nimage_height: 640\ncamera_name: fisheye\n\
    camera_matrix:\n  rows: 3\n  cols: 3\n  data: [140.0, 0.0, 319.5, 0.0, 140.0, 319.5, 0.0, 0.0, 1.0]\n\
    distortion_model: equidistant\ndistortion_coefficients:\n  rows: 1\n  cols: 4\n  data: [0.0, 0.0, 0.0, 0.0]\n";

/// An agent config in `dir` reading the images of `topic` through `FISHEYE_INFO` and the
/// test detector of tests/camera/detector_oracle.py (red is class 0, blue class 1), with
/// `extra` appended.
#[cfg(feature = "onnx")]
fn camera_config(dir: &std::path::Path, name: &str, topic: &str, extra: &str) -> std::path::PathBuf {
    let (info, model) = (dir.join("fisheye.yaml"), dir.join("detector.onnx"));
    if !model.exists() {
        std::fs::write(&info, FISHEYE_INFO).unwrap();
        common::test_detector_model(&model);
    }
    let cfg = dir.join(format!("{name}.toml"));
    std::fs::write(
        &cfg,
        format!(
            "[ros]\nimage_topic = \"{topic}\"\n[pipeline.camera]\ncamera_info = {info:?}\n\
             [detector]\nmodel = {model:?}\nperson_class_ids = [0]\nvehicle_class_ids = [1]\n{extra}"
        ),
    )
    .unwrap();
    cfg
}

#[cfg(feature = "onnx")]
#[test]
fn a_bag_of_fisheye_images_runs_through_the_panorama_and_the_detector() {
    let dir = tempfile::tempdir().unwrap();
    // The same scene's boxes as a detector topic, the reference.
    let boxes_bag = write_bag(dir.path(), "none");
    let reference = dir.path().join("boxes.csv");
    replay(&boxes_bag, &reference, &[]);
    let persons = |rows: &[Row]| rows.iter().filter(|r| r.label == "person").count();
    let reference = persons(&read_csv(&reference));
    for (kind, topic) in [("raw", "/fisheye/image_raw"), ("compressed", "/fisheye/image_raw/compressed")] {
        let bag = write_bag_with(dir.path(), "none", SECS, &["--images", kind]);
        let cfg = camera_config(dir.path(), kind, topic, "");
        let csv = dir.path().join(format!("{kind}.csv"));
        let s = replay(&bag, &csv, &["--config", cfg.to_str().unwrap()]);
        // Every scan paired with the boxes of the image 12 ms after it; the corrupt
        // image counted and skipped.
        assert_eq!(s["pairing"]["paired"], 200, "{kind}");
        assert_eq!(s["pairing"]["with_detections"], 200, "{kind}");
        let c = &s["intake"]["camera"];
        assert_eq!(
            (c["images"].as_u64(), c["detected"].as_u64(), c["images_bad"].as_u64()),
            (Some(201), Some(200), Some(1)),
            "{kind}: {c}"
        );
        // The workers painted into the fisheye come back as labelled persons, about as
        // often as from the boxes they were painted from.
        let found = persons(&read_csv(&csv));
        assert!(found * 2 >= reference, "{kind}: {found} person rows from images, {reference} from boxes");
    }
}

#[test]
fn zstd_compressed_bags_and_a_truncated_bag() {
    let dir = tempfile::tempdir().unwrap();
    let reference = in_process();
    let csv = dir.path().join("tracks.csv");
    // rosbag2's compression, of whole files (.mcap.zstd) and of each message; MCAP's
    // own zstd and lz4 chunks.
    for mode in ["file", "message", "chunks-zstd", "chunks-lz4"] {
        let bag = write_bag(dir.path(), mode);
        let s = replay(&bag, &csv, &[]);
        assert_same_tracks(&read_csv(&csv), &reference);
        assert_eq!(s["pairing"]["paired"], 200, "{mode}");
    }
    let bag = write_bag(dir.path(), "none");

    // A recording cut off mid-write: the scans before the cut are replayed, the summary
    // says why it ended, the exit code is 0.
    let mcap = std::fs::read_dir(&bag).unwrap().map(|e| e.unwrap().path()).find(|p| p.extension().is_some_and(|e| e == "mcap")).unwrap();
    let bytes = std::fs::read(&mcap).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let s = replay(&cut, &csv, &[]);
    let paired = s["pairing"]["paired"].as_u64().unwrap();
    assert!(paired > 50 && paired < 200, "{paired}");
    assert!(s["bag_error"].as_str().unwrap().contains("cut.mcap"), "{s}");
    let rows = read_csv(&csv);
    assert!(!rows.is_empty());
    assert_same_tracks(&rows, &reference[..rows.len()]);
}

#[test]
fn what_is_not_a_readable_bag_exits_2_with_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    let sqlite = dir.path().join("old_bag");
    std::fs::create_dir(&sqlite).unwrap();
    std::fs::write(
        sqlite.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: sqlite3\n  relative_file_paths:\n  - old_bag_0.db3\n",
    )
    .unwrap();
    let garbage = dir.path().join("garbage.mcap");
    std::fs::write(&garbage, b"this is not an mcap file at all").unwrap();
    let cases: [(PathBuf, &str); 4] = [
        (dir.path().join("missing"), "No such file"),
        (sqlite, "sqlite3"),
        (dir.path().to_path_buf(), "not a ROS 2 bag"),
        (garbage, "garbage.mcap"),
    ];
    for (path, expect) in cases {
        let out = agent().arg("replay").arg("--bag").arg(&path).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}: {err}", path.display());
        assert!(err.contains(expect), "{}: {err}", path.display());
    }
}

#[test]
fn the_progress_bar_draws_on_a_terminal_only() {
    let dir = tempfile::tempdir().unwrap();
    let bag = write_bag(dir.path(), "none");
    // util-linux's `script` gives the command a pseudo-terminal.
    let cmd = format!("{} replay --bag {}", env!("CARGO_BIN_EXE_robot-agent"), bag.display());
    let out = Command::new("script").args(["-qec", &cmd, "/dev/null"]).env("RUST_LOG", "error").output().expect("script (util-linux) runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("[##############################] 100.0%  200 scans"), "{text}");
    assert!(text.contains("scans: 200 read, 200 paired"), "{text}");
    // Not a terminal: no bar.
    let out = agent().arg("replay").arg("--bag").arg(&bag).output().unwrap();
    assert!(!String::from_utf8_lossy(&out.stderr).contains("100.0%"));
}

#[test]
fn realtime_replay_keeps_the_recorded_pace_with_stamps_from_now() {
    let dir = tempfile::tempdir().unwrap();
    let bag = write_bag_secs(dir.path(), "none", "3");
    let csv = dir.path().join("tracks.csv");
    let wall_ns = |t: std::time::SystemTime| t.duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as i64;
    let before = std::time::SystemTime::now();
    let s = replay(&bag, &csv, &["--realtime"]);
    let after = std::time::SystemTime::now();
    assert_eq!(s["pairing"]["paired"], 30);
    let (rows, reference) = (read_csv(&csv), in_process_secs("3"));
    assert!(!rows.is_empty());
    assert_eq!(rows.len(), reference.len());
    // The same tracks, every stamp moved by one offset into the run's wall-clock time.
    let offset = rows[0].stamp_ns - reference[0].stamp_ns;
    for (a, b) in rows.iter().zip(&reference) {
        assert_eq!(a.stamp_ns - offset, b.stamp_ns);
        assert_eq!((a.id, &a.label), (b.id, &b.label));
        assert!((a.xy[0] - b.xy[0]).abs() < 1e-3 && (a.xy[1] - b.xy[1]).abs() < 1e-3);
    }
    // Restamped into the run's own wall-clock time: the first scan played after the start,
    // the last (seconds of recorded pace later) before the end, so the replay kept the pace.
    assert!(rows[0].stamp_ns >= wall_ns(before) && rows.last().unwrap().stamp_ns <= wall_ns(after));
    // The scans themselves: 30 of them 100 ms apart, played (and restamped) inside the run.
    let (first, last) = (s["first_stamp_ns"].as_i64().unwrap(), s["last_stamp_ns"].as_i64().unwrap());
    assert_eq!(last - first, 2_900_000_000, "the recorded spacing is kept");
    assert!(first >= wall_ns(before) && last <= wall_ns(after), "played at the recorded pace: {first}..{last}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replay_publish_sends_every_paired_scan_as_a_track_frame() {
    let dir = tempfile::tempdir().unwrap();
    let bag = write_bag(dir.path(), "none");
    let (session, endpoint) = common::listener().await;
    let site = sitetrack_proto::Id::parse("site-r").unwrap();
    let frames = session.declare_subscriber(sitetrack_proto::keys::all_tracks(&site)).await.unwrap();
    let cfg = dir.path().join("agent.toml");
    std::fs::write(&cfg, format!("[agent]\nsite_id = \"site-r\"\nrobot_id = \"bag-bot\"\n[zenoh]\nconnect = [\"{endpoint}\"]\n")).unwrap();
    let out = tokio::task::spawn_blocking(move || {
        agent().arg("replay").arg("--bag").arg(&bag).arg("--config").arg(&cfg).arg("--publish").output()
    })
    .await
    .unwrap()
    .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let reference = in_process();
    let mut seqs = Vec::new();
    let mut rows = 0;
    while let Ok(Ok(s)) = tokio::time::timeout(std::time::Duration::from_secs(3), frames.recv_async()).await {
        let f = sitetrack_proto::TrackFrame::decode(&s.payload().to_bytes()).unwrap();
        assert_eq!(f.robot_id.as_str(), "bag-bot");
        rows += f.tracks.len();
        seqs.push(f.seq);
        if seqs.len() == 200 {
            break;
        }
    }
    assert_eq!(seqs, (0..200).collect::<Vec<u64>>(), "every scan, in order");
    assert_eq!(rows, reference.len(), "the same tracks as the in-process run");
}

#[cfg(feature = "onnx")]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replay_publish_sends_the_cameras_thumbnails_with_their_boxes() {
    let dir = tempfile::tempdir().unwrap();
    // Seven seconds played at the recorded pace: a thumbnail every 2 s of stamps.
    let bag = write_bag_with(dir.path(), "none", "7", &["--images", "compressed"]);
    let (session, endpoint) = common::listener().await;
    let site = sitetrack_proto::Id::parse("site-r").unwrap();
    let thumbnails = session.declare_subscriber(sitetrack_proto::keys::all_panoramas(&site)).await.unwrap();
    let extra = format!(
        "[agent]\nsite_id = \"site-r\"\nrobot_id = \"bag-bot\"\n[zenoh]\nconnect = [\"{endpoint}\"]\n\
         [panorama_thumbnail]\nenabled = true\n"
    );
    let cfg = camera_config(dir.path(), "thumbs", "/fisheye/image_raw/compressed", &extra);
    let out = tokio::task::spawn_blocking(move || {
        agent().arg("replay").arg("--bag").arg(&bag).arg("--config").arg(&cfg).arg("--publish").arg("--realtime").output()
    })
    .await
    .unwrap()
    .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut got = Vec::new();
    while let Ok(Ok(s)) = tokio::time::timeout(std::time::Duration::from_secs(2), thumbnails.recv_async()).await {
        got.push((s.key_expr().to_string(), sitetrack_proto::PanoramaThumbnail::decode(&s.payload().to_bytes()).unwrap()));
    }
    // One every 2 s of image stamps (the default period).
    assert!(got.len() >= 3, "{} thumbnails", got.len());
    for (key, t) in &got {
        assert_eq!(key, &sitetrack_proto::keys::panorama(&site, &sitetrack_proto::Id::parse("bag-bot").unwrap()));
        assert_eq!((t.robot_id.as_str(), t.width), ("bag-bot", 480));
        assert!(t.jpeg.starts_with(&[0xff, 0xd8]), "a JPEG");
    }
    assert!(got.windows(2).all(|w| w[1].1.stamp_ns - w[0].1.stamp_ns >= 2_000_000_000), "at most one per period");
    assert!(got.iter().any(|(_, t)| t.boxes.iter().any(|b| b.label == sitetrack_proto::Label::Person)), "the workers' boxes ride along");
}
