//! The camera path against an outside oracle: points that OpenCV's fisheye model
//! (`cv2.fisheye.distortPoints`, tests/camera/fisheye_oracle.py) puts into a synthetic
//! fisheye image at known azimuths and elevations land, through `robot-agent panorama`
//! (the real command, on a PNG), within 1 px of the column `Panorama::column` and the row
//! `Panorama::row` give them, with and without lens distortion. Needs
//! `pip install -r tests/requirements.txt` (opencv-python-headless).

// Setup failures in tests panic with the error.
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::{Command, Stdio};

use sitetrack_perception::{CameraConfig, Panorama};

const SIZE: u32 = 640;
const F: f64 = 190.0;
const C: f64 = 319.5;

fn camera_info(k: [f64; 4]) -> String {
    format!(
        "image_width: {SIZE}\nimage_height: {SIZE}\ncamera_name: fisheye\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [{F}, 0.0, {C}, 0.0, {F}, {C}, 0.0, 0.0, 1.0]\n\
         distortion_model: equidistant\ndistortion_coefficients:\n  rows: 1\n  cols: 4\n  data: [{}, {}, {}, {}]\n\
         rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n",
        k[0], k[1], k[2], k[3]
    )
}

/// OpenCV's image points of `directions` under `k`.
fn oracle(k: [f64; 4], directions: &[(f64, f64)]) -> Vec<[f64; 2]> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let request = serde_json::json!({
        "K": [[F, 0.0, C], [0.0, F, C], [0.0, 0.0, 1.0]],
        "D": k,
        "directions": directions.iter().map(|&(a, e)| [a, e]).collect::<Vec<_>>(),
    });
    let mut child = Command::new("python3")
        .arg(root.join("tests/camera/fisheye_oracle.py"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::io::Write::write_all(&mut child.stdin.take().unwrap(), request.to_string().as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "fisheye_oracle.py (pip install -r tests/requirements.txt installs OpenCV): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    v["pixels"].as_array().unwrap().iter().map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()]).collect()
}

/// The bright-weighted centroid (pixel indices) within `radius` of `(c, r)`.
fn centroid(img: &image::GrayImage, c: f64, r: f64, radius: i64) -> (f64, f64) {
    let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for y in (r as i64 - radius)..=(r as i64 + radius) {
        for x in (c as i64 - radius)..=(c as i64 + radius) {
            let xw = x.rem_euclid(i64::from(img.width()));
            if y < 0 || y >= i64::from(img.height()) {
                continue;
            }
            let w = f64::from(img.get_pixel(xw as u32, y as u32)[0]);
            s += w;
            sx += w * x as f64;
            sy += w * y as f64;
        }
    }
    assert!(s > 0.0, "nothing bright near ({c}, {r})");
    (sx / s, sy / s)
}

#[test]
fn points_projected_by_opencv_land_within_a_pixel_of_their_panorama_column_and_row() {
    let dir = tempfile::tempdir().unwrap();
    // Well apart on the panorama (spots do not mix), all in front of the lens.
    let directions = [(0.3, 0.15), (1.2, 0.45), (2.1, 0.8), (-2.9, 0.3), (-1.9, 0.6), (-0.8, 0.05), (3.1, 0.9)];
    let camera = CameraConfig::default();
    let panorama = Panorama::from_config(&camera);
    for k in [[0.0; 4], [0.06, -0.015, 0.003, -0.0004]] {
        let mut worst: f64 = 0.0;
        let pixels = oracle(k, &directions);
        // The synthetic fisheye: a Gaussian spot (sigma 1.2 px) at each of OpenCV's points.
        let img = image::GrayImage::from_fn(SIZE, SIZE, |x, y| {
            let v: f64 =
                pixels.iter().map(|[u, v]| (-((f64::from(x) - u).powi(2) + (f64::from(y) - v).powi(2)) / (2.0 * 1.2 * 1.2)).exp()).sum();
            image::Luma([(255.0 * v.min(1.0)).round() as u8])
        });
        let (fisheye, yaml, out) = (dir.path().join("fisheye.png"), dir.path().join("camera.yaml"), dir.path().join("pano.png"));
        img.save(&fisheye).unwrap();
        std::fs::write(&yaml, camera_info(k)).unwrap();
        let status = Command::new(env!("CARGO_BIN_EXE_robot-agent"))
            .args(["panorama", "--camera-info"])
            .arg(&yaml)
            .arg("--image")
            .arg(&fisheye)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
        let pano = image::open(&out).unwrap().to_luma8();
        assert_eq!((pano.width(), pano.height()), (1920, 640));
        for &(az, el) in &directions {
            let (want_c, want_r) = (panorama.column(az), panorama.row(el));
            // The spot is wider on the panorama than in the fisheye (near the lens's
            // centre, far more): the window takes it whole.
            let (c, r) = centroid(&pano, want_c, want_r, 40);
            // Pixel i covers columns [i, i + 1); rows are pixel centres.
            let (dc, dr) = (c + 0.5 - want_c, r - want_r);
            assert!(dc.abs() <= 1.0 && dr.abs() <= 1.0, "k {k:?}, azimuth {az}, elevation {el}: off by ({dc:.2}, {dr:.2}) px");
            worst = worst.max(dc.abs()).max(dr.abs());
        }
        eprintln!("distortion {k:?}: largest offset {worst:.3} px over {} points", directions.len());
    }
    // A calibration of another size than the image is refused, as is another model.
    let yaml = dir.path().join("other.yaml");
    let refused = |text: String| {
        std::fs::write(&yaml, text).unwrap();
        Command::new(env!("CARGO_BIN_EXE_robot-agent"))
            .args(["panorama", "--camera-info"])
            .arg(&yaml)
            .arg("--image")
            .arg(dir.path().join("fisheye.png"))
            .arg("--out")
            .arg(dir.path().join("x.png"))
            .output()
            .unwrap()
    };
    let out = refused(camera_info([0.0; 4]).replace("image_width: 640", "image_width: 320"));
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    let out = refused(camera_info([0.0; 4]).replace("equidistant", "plumb_bob"));
    assert!(String::from_utf8_lossy(&out.stderr).contains("equidistant"), "{}", String::from_utf8_lossy(&out.stderr));
}
