//! The live ROS 2 source: CDR messages on the Zenoh keys zenoh-bridge-ros2dds gives the
//! topics (namespace `/bot1`) -> `robot-agent run` -> TrackFrames, the same tracks as
//! the in-process pipeline on the same frames. Loopback only, explicit endpoints,
//! scouting off.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use robot_agent::{AgentConfig, SourceConfig, ZenohConfig};
use sitetrack_perception::{Pipeline, PipelineConfig};
use sitetrack_proto as wire;
use sitetrack_ros::msgs::datatype;
use sitetrack_ros::{Detection2D, Detection2DArray, Endianness, Header, Hypothesis, Odometry, PointCloud2, PointField, Pose};
use sitetrack_sim::{SimConfig, Simulator};

fn header(stamp_ns: i64, frame: &str) -> Header {
    Header { stamp_ns, frame_id: frame.into() }
}

/// A big-endian CDR cloud of x y z as FLOAT64 (a layout unlike the bag test's).
fn cloud(stamp_ns: i64, points: &[[f32; 3]]) -> Vec<u8> {
    let mut data = Vec::with_capacity(points.len() * 24);
    for p in points {
        for v in p {
            data.extend_from_slice(&f64::from(*v).to_be_bytes());
        }
    }
    let fields = ["x", "y", "z"]
        .iter()
        .enumerate()
        .map(|(i, n)| PointField { name: (*n).into(), offset: 8 * i as u32, datatype: datatype::FLOAT64, count: 1 })
        .collect();
    let c = PointCloud2 {
        header: header(stamp_ns, "camera_init"),
        height: 1,
        width: points.len() as u32,
        fields,
        is_bigendian: true,
        point_step: 24,
        row_step: 24 * points.len() as u32,
        data: &data,
        is_dense: true,
    };
    c.encode(Endianness::Big)
}

type AgentTask = tokio::task::JoinHandle<Result<robot_agent::RunSummary, robot_agent::AgentError>>;

/// `robot-agent run` of `config` in a task, and the sender that stops it.
fn spawn_agent(config: AgentConfig) -> (tokio::sync::oneshot::Sender<()>, AgentTask) {
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let agent = tokio::spawn(async move {
        robot_agent::run(&config, async {
            let _ = stop_rx.await;
        })
        .await
    });
    (stop_tx, agent)
}

/// Waits (bounded) until the agent subscribes to every publisher's key.
async fn wait_matching(publishers: &[&zenoh::pubsub::Publisher<'_>]) {
    for _ in 0..200 {
        let mut all = true;
        for p in publishers {
            all &= p.matching_status().await.unwrap().matching();
        }
        if all {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The tracks of up to `n` TrackFrames by stamp, waiting (bounded) for them.
async fn track_frames(
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    n: usize,
) -> std::collections::BTreeMap<i64, Vec<wire::Track>> {
    let mut got = std::collections::BTreeMap::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    while got.len() < n {
        let Ok(Ok(sample)) = tokio::time::timeout_at(deadline, sub.recv_async()).await else { break };
        let f = wire::TrackFrame::decode(&sample.payload().to_bytes()).unwrap();
        got.insert(f.stamp_ns, f.tracks);
    }
    got
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bridged_ros2_topics_run_through_the_pipeline_and_are_published() {
    let (bridge, bridge_endpoint) = common::listener().await;
    let (site, site_endpoint) = common::listener().await;
    let site_id = wire::Id::parse("demo").unwrap();
    let frames_sub = site.declare_subscriber(wire::keys::all_tracks(&site_id)).await.unwrap();
    let safety_sub = site.declare_subscriber(wire::keys::all_safety(&site_id)).await.unwrap();
    // What a ROS 2 node subscribing through the bridge would get.
    let ros_tracks = bridge.declare_subscriber("bot1/sitetrack/tracks").await.unwrap();
    let ros_speed = bridge.declare_subscriber("bot1/sitetrack/speed_limit").await.unwrap();
    let ros_diag = bridge.declare_subscriber("bot1/diagnostics").await.unwrap();

    let config = AgentConfig {
        source: SourceConfig::Ros2 {
            namespace: "/bot1".into(),
            zenoh: ZenohConfig { connect: vec![bridge_endpoint.clone()], ..ZenohConfig::default() },
            queue_messages: 4096,
        },
        zenoh: ZenohConfig { connect: vec![site_endpoint.clone()], ..ZenohConfig::default() },
        ..AgentConfig::default()
    };
    let (stop_tx, agent) = spawn_agent(config);
    let cloud_pub = bridge.declare_publisher("bot1/cloud_registered").await.unwrap();
    let odom_pub = bridge.declare_publisher("bot1/Odometry").await.unwrap();
    let det_pub = bridge.declare_publisher("bot1/detections").await.unwrap();
    wait_matching(&[&cloud_pub, &odom_pub, &det_pub]).await;

    let pipeline_config = PipelineConfig::default();
    let sim: Vec<_> = Simulator::new(SimConfig { duration_secs: 10.0, seed: 5, ..SimConfig::default() }, &pipeline_config.camera).collect();
    let mut reference = Pipeline::new(pipeline_config).unwrap();
    let mut expected = std::collections::BTreeMap::new();
    for (k, f) in sim.iter().enumerate() {
        let out = reference.process(&f.frame()).unwrap();
        expected.insert(f.stamp_ns, out.tracks.iter().map(|t| (t.id, t.label, [t.x, t.y])).collect::<Vec<_>>());

        let (t, q) = (f.map_from_lidar.translation.vector, f.map_from_lidar.rotation.coords);
        let odom = Odometry {
            header: header(f.stamp_ns, "camera_init"),
            child_frame_id: "body".into(),
            pose: Pose { position: [t.x, t.y, t.z], orientation_xyzw: [q.x, q.y, q.z, q.w] },
            ..Odometry::default()
        };
        let dets = Detection2DArray {
            header: header(f.stamp_ns + 12_000_000, "panorama"),
            detections: f
                .boxes
                .iter()
                .map(|b| Detection2D {
                    header: header(f.stamp_ns + 12_000_000, "panorama"),
                    results: vec![Hypothesis {
                        class_id: b.label.as_str().into(),
                        score: f64::from(b.score),
                        pose: Pose::default(),
                        covariance: [0.0; 36],
                    }],
                    // The box's own rows (none: no height), as the reference saw them.
                    center: [(b.u_min + b.u_max) / 2.0, b.rows.map_or(240.0, |[t, bottom]| (t + bottom) / 2.0)],
                    theta: 0.0,
                    size: [b.u_max - b.u_min, b.rows.map_or(0.0, |[t, bottom]| bottom - t)],
                    id: String::new(),
                })
                .collect(),
        };
        cloud_pub.put(cloud(f.stamp_ns, &f.points_in_map)).await.unwrap();
        odom_pub.put(odom.encode(Endianness::Little)).await.unwrap();
        det_pub.put(dets.encode(Endianness::Little)).await.unwrap();
        if k == 20 {
            // Garbage on a topic, and a payload without its CDR header: skipped, counted.
            det_pub.put(b"\x00\x01\x00\x00garbage".to_vec()).await.unwrap();
            odom_pub.put(vec![0u8; 3]).await.unwrap();
        }
        tokio::time::sleep(Duration::from_millis(3)).await;
    }

    let got = track_frames(&frames_sub, sim.len()).await;
    let _ = stop_tx.send(());
    let summary = agent.await.unwrap().unwrap();
    assert_eq!(got.len(), sim.len(), "every scan published ({summary:?})");
    let mut person_rows = 0;
    for (stamp, want) in &expected {
        let have = &got[stamp];
        assert_eq!(have.len(), want.len(), "tracks at {stamp}");
        for (h, (id, label, xy)) in have.iter().zip(want) {
            assert_eq!(h.track_id, *id);
            assert_eq!(h.label.as_str(), label.as_str());
            assert!((h.position[0] - xy[0]).abs() < 1e-9 && (h.position[1] - xy[1]).abs() < 1e-9);
            person_rows += usize::from(h.label == wire::Label::Person);
        }
    }
    assert!(person_rows > 0, "the scene's workers are tracked as persons");

    // One SafetyState per scan, and the same state to ROS 2 as a speed limit and a
    // diagnostic; the tracks as Detection3DArray. Decoded by rosbags, not by our code.
    // Each arrives on its own session: wait (bounded) until every scan's message has come.
    let want = sim.len();
    let collect = |sub: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>| async move {
        let mut v = Vec::new();
        let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
        while v.len() < want {
            let Ok(Ok(s)) = tokio::time::timeout_at(deadline, sub.recv_async()).await else { break };
            v.push(s.payload().to_bytes().into_owned());
        }
        v
    };
    let states: Vec<wire::SafetyState> = collect(safety_sub).await.iter().map(|b| wire::SafetyState::decode(b).unwrap()).collect();
    assert_eq!(states.len(), sim.len(), "a safety state per scan");
    assert!(states.iter().any(|s| s.level == wire::SafetyLevel::Stop), "the warm-up at least is a stop");
    let (tracks, speeds, diags) = (collect(ros_tracks).await, collect(ros_speed).await, collect(ros_diag).await);
    assert_eq!((tracks.len(), speeds.len(), diags.len()), (sim.len(), sim.len(), sim.len()));
    let dir = tempfile::tempdir().unwrap();
    let mut n = 0;
    for (kind, payloads) in [("tracks", &tracks), ("speed_limit", &speeds), ("diagnostics", &diags)] {
        for p in payloads.iter() {
            std::fs::write(dir.path().join(format!("{n}.{kind}.cdr")), p).unwrap();
            n += 1;
        }
    }
    let out = std::process::Command::new("python3")
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/ros/decode_outputs.py"))
        .arg(dir.path())
        .output()
        .expect("python3 runs");
    assert!(out.status.success(), "rosbags decoder: {}", String::from_utf8_lossy(&out.stderr));
    let decoded: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(decoded.len(), 3 * sim.len());
    let (d_tracks, rest) = decoded.split_at(sim.len());
    let (d_speeds, d_diags) = rest.split_at(sim.len());
    let mut detections = 0;
    for t in d_tracks {
        let stamp = t["stamp_ns"].as_i64().unwrap();
        let want = &expected[&stamp];
        let have = t["detections"].as_array().unwrap();
        assert_eq!(have.len(), want.len(), "detections at {stamp}");
        assert_eq!(t["frame_id"], "map");
        for (h, (id, label, xy)) in have.iter().zip(want) {
            assert_eq!(h["id"].as_str().unwrap(), id.to_string());
            assert_eq!(h["class_id"].as_str().unwrap(), label.as_str());
            assert!((h["x"].as_f64().unwrap() - xy[0]).abs() < 1e-9 && (h["y"].as_f64().unwrap() - xy[1]).abs() < 1e-9);
            assert!(h["size"][2].as_f64().unwrap() > 1.0 && h["cov_xx"].as_f64().unwrap() > 0.0);
            detections += 1;
        }
    }
    assert!(detections > 0);
    for ((speed, diag), state) in d_speeds.iter().zip(d_diags).zip(&states) {
        assert!((speed["data"].as_f64().unwrap() - state.speed_limit_mps).abs() < 1e-6, "{speed} vs {state:?}");
        assert_eq!(diag["stamp_ns"].as_i64().unwrap(), state.stamp_ns);
        let level = match state.level {
            wire::SafetyLevel::Clear => 0,
            wire::SafetyLevel::Caution => 1,
            wire::SafetyLevel::Stop => 2,
        };
        assert_eq!(diag["level"].as_i64().unwrap(), level, "{diag}");
        assert_eq!(diag["name"], "sitetrack: safety");
        assert_eq!(diag["hardware_id"], "robot-1");
        assert_eq!(diag["values"]["level"].as_str().unwrap(), state.level.as_str());
        assert_eq!(diag["values"]["reason"].as_str().unwrap(), state.reason.as_str());
    }
}

/// The fisheye of the live image test: 320 x 320, equidistant, f = 70 px, no distortion.
#[cfg(feature = "onnx")]
const FISHEYE: u32 = 320;
#[cfg(feature = "onnx")]
const FISHEYE_F: f64 = 70.0;
#[cfg(feature = "onnx")]
const FISHEYE_C: f64 = 159.5;

/// Each fisheye pixel's panorama column and row.
#[cfg(feature = "onnx")]
fn fisheye_to_panorama(p: &sitetrack_perception::Panorama) -> Vec<(f64, f64)> {
    (0..FISHEYE * FISHEYE)
        .map(|i| {
            let (a, b) = ((f64::from(i % FISHEYE) - FISHEYE_C) / FISHEYE_F, (f64::from(i / FISHEYE) - FISHEYE_C) / FISHEYE_F);
            (p.column(b.atan2(a)), p.row(std::f64::consts::FRAC_PI_2 - a.hypot(b)))
        })
        .collect()
}

/// A bgr8 fisheye image of grey with each person box painted red.
#[cfg(feature = "onnx")]
fn paint(boxes: &[sitetrack_perception::BoundingBox], map: &[(f64, f64)], width: f64) -> Vec<u8> {
    let mut img = vec![100u8; map.len() * 3];
    for b in boxes.iter().filter(|b| b.label == sitetrack_perception::Label::Person) {
        let Some([top, bottom]) = b.rows else { continue };
        for (px, &(u, v)) in img.chunks_exact_mut(3).zip(map) {
            if (u - b.u_min).rem_euclid(width) <= b.u_max - b.u_min && (top..=bottom).contains(&v) {
                px.copy_from_slice(&[40, 40, 220]);
            }
        }
    }
    img
}

#[cfg(feature = "onnx")]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_fisheye_images_go_through_the_detector_thread_and_label_the_tracks() {
    let dir = tempfile::tempdir().unwrap();
    let info = dir.path().join("fisheye.yaml");
    std::fs::write(
        &info,
        format!(
            "image_width: {FISHEYE}\nimage_height: {FISHEYE}\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [{FISHEYE_F}, 0.0, {FISHEYE_C}, 0.0, {FISHEYE_F}, {FISHEYE_C}, 0.0, 0.0, 1.0]\n\
             distortion_model: equidistant\ndistortion_coefficients:\n  rows: 1\n  cols: 4\n  data: [0.0, 0.0, 0.0, 0.0]\n"
        ),
    )
    .unwrap();
    let model = dir.path().join("detector.onnx");
    common::test_detector_model(&model);

    let (bridge, bridge_endpoint) = common::listener().await;
    let (site, site_endpoint) = common::listener().await;
    let frames_sub = site.declare_subscriber(wire::keys::all_tracks(&wire::Id::parse("demo").unwrap())).await.unwrap();
    let thumbs_sub = site.declare_subscriber(wire::keys::all_panoramas(&wire::Id::parse("demo").unwrap())).await.unwrap();
    let mut config = AgentConfig {
        source: SourceConfig::Ros2 {
            namespace: "/bot1".into(),
            zenoh: ZenohConfig { connect: vec![bridge_endpoint.clone()], ..ZenohConfig::default() },
            queue_messages: 4096,
        },
        zenoh: ZenohConfig { connect: vec![site_endpoint.clone()], ..ZenohConfig::default() },
        ..AgentConfig::default()
    };
    config.ros.image_topic = "/fisheye/image_raw".into();
    config.ros.publish_outputs = false;
    config.panorama_thumbnail = robot_agent::camera::ThumbnailConfig { enabled: true, period_ms: 1000, ..Default::default() };
    config.pipeline.camera.camera_info = Some(info);
    config.detector = robot_agent::camera::DetectorConfig {
        model: Some(model),
        person_class_ids: vec![0],
        vehicle_class_ids: vec![1],
        ..Default::default()
    };
    let (stop_tx, agent) = spawn_agent(config.clone());
    let cloud_pub = bridge.declare_publisher("bot1/cloud_registered").await.unwrap();
    let odom_pub = bridge.declare_publisher("bot1/Odometry").await.unwrap();
    let image_pub = bridge.declare_publisher("bot1/fisheye/image_raw").await.unwrap();
    wait_matching(&[&cloud_pub, &odom_pub, &image_pub]).await;

    let panorama = sitetrack_perception::Panorama::from_config(&config.pipeline.camera);
    let map = fisheye_to_panorama(&panorama);
    let sim: Vec<_> = Simulator::new(SimConfig { duration_secs: 8.0, seed: 5, ..SimConfig::default() }, &config.pipeline.camera).collect();
    for (k, f) in sim.iter().enumerate() {
        let (t, q) = (f.map_from_lidar.translation.vector, f.map_from_lidar.rotation.coords);
        let odom = Odometry {
            header: header(f.stamp_ns, "camera_init"),
            child_frame_id: "body".into(),
            pose: Pose { position: [t.x, t.y, t.z], orientation_xyzw: [q.x, q.y, q.z, q.w] },
            ..Odometry::default()
        };
        let pixels = paint(&f.boxes, &map, panorama.width_px);
        let image = sitetrack_ros::Image {
            header: header(f.stamp_ns + 12_000_000, "fisheye"),
            height: FISHEYE,
            width: FISHEYE,
            encoding: "bgr8".into(),
            is_bigendian: false,
            step: 3 * FISHEYE,
            data: &pixels,
        };
        cloud_pub.put(cloud(f.stamp_ns, &f.points_in_map)).await.unwrap();
        odom_pub.put(odom.encode(Endianness::Little)).await.unwrap();
        image_pub.put(image.encode(Endianness::Little)).await.unwrap();
        if k == 10 {
            // An image of another size than the calibration's: skipped, counted.
            let small = sitetrack_ros::Image { height: 2, width: 2, step: 6, data: &pixels[..12], ..image.clone() };
            image_pub.put(small.encode(Endianness::Little)).await.unwrap();
        }
        // About a sensor's pace, so that the detector (a debug build's) keeps up.
        tokio::time::sleep(Duration::from_millis(40)).await;
    }

    let got = track_frames(&frames_sub, sim.len()).await;
    let _ = stop_tx.send(());
    let summary = agent.await.unwrap().unwrap();
    // LiDAR tracking never waits on the camera: every scan is published.
    assert_eq!(got.len(), sim.len(), "every scan published ({summary:?})");
    let person_rows: usize = got.values().map(|t| t.iter().filter(|t| t.label == wire::Label::Person).count()).sum();
    assert!(person_rows > 0, "the painted workers are found by the detector and label the tracks");
    assert!(summary.source_dropped >= 1, "the image of the wrong size is counted: {summary:?}");

    // Thumbnails of the panorama, one a second of image stamps at most, with the boxes.
    let mut thumbs = Vec::new();
    while let Ok(Some(s)) = thumbs_sub.try_recv() {
        thumbs.push(wire::PanoramaThumbnail::decode(&s.payload().to_bytes()).unwrap());
    }
    assert!((4..=9).contains(&thumbs.len()), "{} thumbnails for 8 s of images", thumbs.len());
    assert!(thumbs.windows(2).all(|w| w[1].stamp_ns - w[0].stamp_ns >= 1_000_000_000));
    let t = &thumbs[0];
    assert_eq!((t.robot_id.as_str(), t.width, t.height), ("robot-1", 480, 160));
    let jpeg = image::load_from_memory(&t.jpeg).unwrap();
    assert_eq!((jpeg.width(), jpeg.height()), (480, 160));
    assert!(thumbs.iter().any(|t| t.boxes.iter().any(|b| b.label == wire::Label::Person && b.u_max <= 600.0 && b.bottom <= 160.5)));
}
