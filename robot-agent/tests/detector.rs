//! The ONNX person detector against outside implementations. A small model, written by
//! the `onnx` Python package (tests/camera/detector_oracle.py: YOLOv8's output layout,
//! scores from the input's colours), is run on a synthetic panorama with two red
//! "persons" (one across the seam) and a blue "vehicle":
//! - tract's output on the oracle's input tensor is onnxruntime's (the runtime);
//! - our letterbox of the panorama is the oracle's (OpenCV's resize; the pre-processing);
//! - our decoding and suppression of onnxruntime's output are the oracle's boxes;
//! - `robot-agent detect`, the real command on the PNG, finds both persons (the seam one
//!   whole, once) and the vehicle, labelled, and nothing else.
//!
//! Needs `pip install -r tests/requirements.txt` (onnx, onnxruntime, OpenCV).

// Setup failures in tests panic with the error.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use robot_agent::camera::DetectorConfig;
use robot_agent::detector::OnnxDetector;
use sitetrack_perception::{Letterbox, decode_yolov8};

const W: usize = 1920;
const H: usize = 640;
const SEAM: usize = 128;
const IN_W: usize = 512;
const IN_H: usize = 256;

fn oracle(args: &[&str]) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/camera/detector_oracle.py");
    let out = Command::new("python3").arg(script).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "detector_oracle.py {args:?} (pip install -r tests/requirements.txt installs onnx, onnxruntime): {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Grey, with red persons at columns 400..460 and 1890..1920 + 0..30 (the seam), and a
/// blue vehicle at 1000..1200.
fn scene() -> image::RgbImage {
    let mut img = image::RgbImage::from_pixel(W as u32, H as u32, image::Rgb([100, 100, 100]));
    let mut fill = |u0: u32, u1: u32, v0: u32, v1: u32, c: [u8; 3]| {
        for u in u0..u1 {
            for v in v0..v1 {
                img.put_pixel(u, v, image::Rgb(c));
            }
        }
    };
    fill(400, 460, 200, 420, [220, 40, 40]);
    fill(1890, 1920, 180, 400, [220, 40, 40]);
    fill(0, 30, 180, 400, [220, 40, 40]);
    fill(1000, 1200, 300, 450, [40, 40, 220]);
    img
}

fn read_f32(path: &Path) -> Vec<f32> {
    std::fs::read(path).unwrap().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
}

fn config() -> DetectorConfig {
    DetectorConfig { seam_px: SEAM, person_class_ids: vec![0], vehicle_class_ids: vec![1], ..DetectorConfig::default() }
}

struct Fixture {
    _dir: tempfile::TempDir,
    model: PathBuf,
    panorama: PathBuf,
    oracle: PathBuf,
}

fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("detector.onnx");
    let panorama = dir.path().join("panorama.png");
    let out = dir.path().join("oracle");
    scene().save(&panorama).unwrap();
    oracle(&["model", model.to_str().unwrap(), "--width", &IN_W.to_string(), "--height", &IN_H.to_string(), "--stride", "8"]);
    let c = config();
    oracle(&[
        "run",
        model.to_str().unwrap(),
        panorama.to_str().unwrap(),
        out.to_str().unwrap(),
        "--seam",
        &SEAM.to_string(),
        "--score",
        &c.score_threshold.to_string(),
        "--iou",
        &c.iou_threshold.to_string(),
        "--max",
        &c.max_detections.to_string(),
    ]);
    Fixture { _dir: dir, model, panorama, oracle: out }
}

#[test]
fn tract_letterbox_and_decoding_agree_with_onnxruntime_and_opencv() {
    let f = fixture();
    let boxes: serde_json::Value = serde_json::from_slice(&std::fs::read(f.oracle.join("boxes.json")).unwrap()).unwrap();
    assert_eq!(boxes["input_shape"], serde_json::json!([1, 3, IN_H, IN_W]));
    let input = read_f32(&f.oracle.join("input.f32"));
    let expected = read_f32(&f.oracle.join("output.f32"));

    let mut det = OnnxDetector::load(&f.model, &config(), W, H).unwrap();
    assert_eq!((det.letterbox().input_width, det.letterbox().input_height), (IN_W, IN_H), "the model's own input size");

    // The runtime: the same tensor in, the same numbers out.
    let (out, shape) = det.infer(&input).unwrap();
    assert_eq!(serde_json::json!(shape), boxes["output_shape"]);
    let worst = out.iter().zip(&expected).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "tract vs onnxruntime: max difference {worst}");

    // The pre-processing: our letterbox of the PNG is OpenCV's to within its rounding.
    let rgb = image::open(&f.panorama).unwrap().to_rgb8();
    let mut ours = vec![0.0; 3 * IN_W * IN_H];
    assert!(det.letterbox().fill(rgb.as_raw(), &mut ours));
    let worst = ours.iter().zip(&input).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(worst <= 1.5 / 255.0, "letterbox vs OpenCV: max difference {} grey levels", worst * 255.0);

    // The decoding: onnxruntime's output through our decoding is the oracle's boxes.
    let l = Letterbox::new(W, H, SEAM, IN_W, IN_H);
    let ours = decode_yolov8(&expected, &shape, &l, &config().decode()).unwrap();
    let theirs = boxes["boxes"].as_array().unwrap();
    assert!(!theirs.is_empty());
    assert_eq!(ours.len(), theirs.len(), "ours {ours:?}\ntheirs {theirs:?}");
    for (a, b) in ours.iter().zip(theirs) {
        let b: Vec<f64> = b.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        for k in 0..4 {
            assert!((a.rect[k] - b[k]).abs() < 1e-3, "{a:?} vs {b:?}");
        }
        assert_eq!(a.class_id, b[4] as usize);
        assert!((f64::from(a.score) - b[5]).abs() < 1e-6);
    }

    // End to end on the PNG: both persons and the vehicle, nothing elsewhere.
    let found = det.detect(rgb.as_raw()).unwrap();
    let centre = |d: &sitetrack_perception::Detection| ((d.rect[0] + d.rect[2]) / 2.0).rem_euclid(W as f64);
    let near = |d: &sitetrack_perception::Detection, u: f64| {
        let du = (centre(d) - u).rem_euclid(W as f64);
        du.min(W as f64 - du) < 150.0
    };
    assert!(found.iter().all(|d| near(d, 430.0) || near(d, 0.0) || near(d, 1100.0)), "{found:?}");
    for (u, class) in [(430.0, 0), (0.0, 0), (1100.0, 1)] {
        assert!(found.iter().any(|d| near(d, u) && d.class_id == class), "nothing of class {class} at {u}: {found:?}");
    }
    assert!(found.iter().any(|d| d.class_id == 0 && d.rect[0] < W as f64 && d.rect[2] > W as f64), "the seam person whole: {found:?}");
}

#[test]
fn the_detect_command_draws_what_the_model_finds() {
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("agent.toml");
    std::fs::write(&cfg, "[detector]\nseam_px = 128\nperson_class_ids = [0]\nvehicle_class_ids = [1]\n").unwrap();
    let out = dir.path().join("boxes.png");
    let run = Command::new(env!("CARGO_BIN_EXE_robot-agent"))
        .args(["detect", "--model", f.model.to_str().unwrap(), "--config", cfg.to_str().unwrap()])
        .args(["--image", f.panorama.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let lines: Vec<serde_json::Value> = String::from_utf8(run.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert!(lines.iter().any(|b| b["label"] == "person"));
    assert!(lines.iter().any(|b| b["label"] == "vehicle"));
    let drawn = image::open(&out).unwrap().to_rgb8();
    assert_eq!(drawn.dimensions(), (W as u32, H as u32));
    // Some person box's outline is drawn in red where the panorama was grey.
    let b = lines.iter().find(|b| b["label"] == "person").unwrap();
    let (u, v) = (b["u_min"].as_f64().unwrap().max(0.0) as u32, b["rows"][0].as_f64().unwrap().max(0.0) as u32);
    let red = (0..3).flat_map(|du| (0..3).map(move |dv| (u + du, v + dv))).any(|(x, y)| drawn.get_pixel(x % W as u32, y)[0] == 230);
    assert!(red, "no red outline near ({u}, {v})");

    // A fisheye image with its calibration is made into the panorama first: grey in,
    // nothing found, the panorama's size out; an image of another size is refused.
    let info = dir.path().join("fisheye.yaml");
    std::fs::write(
        &info,
        "image_width: 320\nimage_height: 320\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [70.0, 0.0, 159.5, 0.0, 70.0, 159.5, 0.0, 0.0, 1.0]\n\
         distortion_model: equidistant\ndistortion_coefficients:\n  rows: 1\n  cols: 4\n  data: [0.0, 0.0, 0.0, 0.0]\n",
    )
    .unwrap();
    let fisheye = dir.path().join("fisheye.png");
    image::RgbImage::from_pixel(320, 320, image::Rgb([100, 100, 100])).save(&fisheye).unwrap();
    let detect_fisheye = |image: &Path| {
        Command::new(env!("CARGO_BIN_EXE_robot-agent"))
            .args(["detect", "--model", f.model.to_str().unwrap(), "--config", cfg.to_str().unwrap()])
            .args(["--camera-info", info.to_str().unwrap(), "--image", image.to_str().unwrap(), "--out", out.to_str().unwrap()])
            .output()
            .unwrap()
    };
    let run = detect_fisheye(&fisheye);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(run.stdout.is_empty(), "nothing on a grey fisheye: {}", String::from_utf8_lossy(&run.stdout));
    assert_eq!(image::open(&out).unwrap().to_rgb8().dimensions(), (W as u32, H as u32));
    let run = detect_fisheye(&f.panorama);
    assert_eq!(run.status.code(), Some(2), "a panorama is not the calibration's size");
    assert!(String::from_utf8_lossy(&run.stderr).contains("calibration"), "{}", String::from_utf8_lossy(&run.stderr));

    // A model that is not ONNX is a clear error, exit 2.
    let bad = dir.path().join("bad.onnx");
    std::fs::write(&bad, b"not a model").unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_robot-agent"))
        .args(["detect", "--model", bad.to_str().unwrap(), "--image", f.panorama.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(2), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(String::from_utf8_lossy(&run.stderr).contains("bad.onnx"));
}
