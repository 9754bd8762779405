//! `cargo bench -p robot-agent --bench panorama`: a 1280x1280 RGB fisheye image to the
//! default 1920x640 panorama through the precomputed remap table (bilinear), one core;
//! prints the median of 200 runs (target <= 3 ms), the scalar path's beside it, and the
//! table's build time.

use std::time::Instant;

use sitetrack_perception::{CameraConfig, FisheyeModel, Panorama, PanoramaRemap};

fn main() {
    let model =
        FisheyeModel { width: 1280, height: 1280, fx: 380.0, fy: 380.0, cx: 639.5, cy: 639.5, skew: 0.0, k: [0.05, -0.01, 0.002, -0.0004] };
    let t = Instant::now();
    let remap = PanoramaRemap::new(&model, &Panorama::from_config(&CameraConfig::default()));
    let build_ms = t.elapsed().as_secs_f64() * 1e3;
    let src: Vec<u8> = (0..1280 * 1280 * 3).map(|i| (i * 31 % 251) as u8).collect();
    let mut out = vec![0u8; remap.width * remap.height * 3];
    // The two paths interleaved, so the machine's noise falls on both alike.
    let (mut fast, mut scalar) = (Vec::new(), Vec::new());
    for _ in 0..200 {
        let t = Instant::now();
        assert!(remap.remap(&src, 3, &mut out));
        fast.push(t.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(&out);
        let t = Instant::now();
        assert!(remap.remap_scalar(&src, 3, &mut out));
        scalar.push(t.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(&out);
    }
    let quantiles = |mut v: Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        (v[v.len() / 2], v[v.len() * 9 / 10])
    };
    let ((median, p90), (scalar_median, _)) = (quantiles(fast), quantiles(scalar));
    println!(
        "fisheye 1280x1280 RGB -> panorama {}x{}: median {median:.2} ms, p90 {p90:.2} ms; the scalar path {scalar_median:.2} ms ({:.1}x) (table built once in {build_ms:.0} ms)",
        remap.width,
        remap.height,
        scalar_median / median
    );
}
