//! `cargo bench -p robot-agent --bench panorama`: a 1280x1280 RGB fisheye image to the
//! default 1920x640 panorama through the precomputed remap table (bilinear), one core;
//! prints the median of 200 runs (target <= 3 ms), the scalar path's beside it, and the
//! table's build time; then this machine's floor for that target: a nearest-neighbour
//! copy of 3 bytes per output pixel through a table of the same source positions (no
//! blend at all), against the same copy through a table walking the source in order.

use std::time::Instant;

use sitetrack_perception::{CameraConfig, FisheyeModel, Panorama, PanoramaRemap};

fn main() {
    let model =
        FisheyeModel { width: 1280, height: 1280, fx: 380.0, fy: 380.0, cx: 639.5, cy: 639.5, skew: 0.0, k: [0.05, -0.01, 0.002, -0.0004] };
    let panorama = Panorama::from_config(&CameraConfig::default());
    let t = Instant::now();
    let remap = PanoramaRemap::new(&model, &panorama);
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
    let floor = nearest_floor(&model, &panorama, &src, &mut out);
    let ((median, p90), (scalar_median, _)) = (quantiles(fast), quantiles(scalar));
    println!(
        "fisheye 1280x1280 RGB -> panorama {}x{}: median {median:.2} ms, p90 {p90:.2} ms; the scalar path {scalar_median:.2} ms ({:.1}x) (table built once in {build_ms:.0} ms)",
        remap.width,
        remap.height,
        scalar_median / median
    );
    println!(
        "  the floor on this machine: a nearest-neighbour copy through the same source positions {:.2} ms; through a table reading the source in order {:.2} ms (medians of 200, interleaved)",
        floor.0, floor.1
    );
}

/// Medians (ms) of a 3-byte copy per output pixel from the source pixel nearest the
/// panorama pixel's position (the remap's memory traffic with none of its arithmetic),
/// and of the same copy from source pixels in order.
fn nearest_floor(model: &FisheyeModel, panorama: &Panorama, src: &[u8], out: &mut [u8]) -> (f64, f64) {
    let (w, h) = (panorama.width_px.round() as usize, panorama.height_px.round() as usize);
    let (sw, sh) = (model.width as f64, model.height as f64);
    let nearest: Vec<u32> = (0..h)
        .flat_map(|j| (0..w).map(move |i| (i, j)))
        .map(|(i, j)| {
            let [u, v] = model.project(panorama.azimuth(i as f64 + 0.5), panorama.elevation(j as f64));
            let (u, v) = (u.round(), v.round());
            if u >= 0.0 && v >= 0.0 && u < sw && v < sh { (v * sw + u) as u32 } else { u32::MAX }
        })
        .collect();
    let in_order: Vec<u32> = (0..nearest.len() as u32).map(|k| k % (model.width * model.height)).collect();
    let copy = |table: &[u32], out: &mut [u8]| {
        for (d, &i) in out.chunks_exact_mut(3).zip(table) {
            let p = i as usize * 3;
            match src.get(p..p + 3) {
                Some(s) => d.copy_from_slice(s),
                None => d.fill(0),
            }
        }
        std::hint::black_box(&*out);
    };
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for _ in 0..200 {
        let t = Instant::now();
        copy(&nearest, out);
        a.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        copy(&in_order, out);
        b.push(t.elapsed().as_secs_f64() * 1e3);
    }
    (quantiles(a).0, quantiles(b).0)
}

/// The median and the 90th percentile of `v`.
fn quantiles(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(|a, b| a.total_cmp(b));
    (v[v.len() / 2], v[v.len() * 9 / 10])
}
