//! `cargo bench -p robot-agent --bench detector`: the ONNX detector on a 1920x640
//! panorama, one core: medians of the letterbox (the panorama into the model's input),
//! the network (tract) and the decoding with suppression, over 50 runs.
//!
//! The model: `DETECTOR_BENCH_MODEL=FILE.onnx` (e.g. an exported YOLOv8n), else the
//! tests' small model, written by tests/camera/detector_oracle.py (needs the `onnx`
//! Python package: `pip install -r tests/requirements.txt`).

use std::path::PathBuf;
use std::time::Instant;

use robot_agent::camera::DetectorConfig;
use robot_agent::detector::OnnxDetector;
use sitetrack_perception::decode_yolov8;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let dir = std::env::temp_dir().join(format!("sitetrack-detector-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let (model, name) = match std::env::var_os("DETECTOR_BENCH_MODEL") {
        Some(p) => (PathBuf::from(p), "DETECTOR_BENCH_MODEL"),
        None => {
            let path = dir.join("test-detector.onnx");
            let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/camera/detector_oracle.py");
            let out = std::process::Command::new("python3")
                .args([script, "model", path.to_str().expect("utf-8 path"), "--width", "640", "--height", "640", "--stride", "8"])
                .output()
                .expect("python3 runs");
            assert!(out.status.success(), "detector_oracle.py: {}", String::from_utf8_lossy(&out.stderr));
            (path, "the tests' model, 640x640 input, 6400 anchors")
        }
    };
    let config = DetectorConfig::default();
    let t = Instant::now();
    let det = OnnxDetector::load(&model, &config, 1920, 640).expect("model loads");
    let load_ms = t.elapsed().as_secs_f64() * 1e3;
    let l = *det.letterbox();
    let rgb: Vec<u8> = (0..1920 * 640 * 3).map(|i| (i * 31 % 251) as u8).collect();
    let mut input = vec![0.0; 3 * l.input_width * l.input_height];
    let (mut fill, mut infer, mut decode) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..50 {
        let t = Instant::now();
        assert!(l.fill(&rgb, &mut input));
        fill.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let (out, shape) = det.infer(&input).expect("inference");
        infer.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        std::hint::black_box(decode_yolov8(&out, &shape, &l, &config.decode()).expect("decodes"));
        decode.push(t.elapsed().as_secs_f64() * 1e3);
    }
    println!(
        "detector ({name}) on a 1920x640 panorama, input {}x{}: letterbox median {:.2} ms, inference {:.2} ms, decode + NMS {:.2} ms (loaded in {load_ms:.0} ms)",
        l.input_width,
        l.input_height,
        median(fill),
        median(infer),
        median(decode)
    );
    let _ = std::fs::remove_dir_all(&dir);
}
