//! The upward fisheye rendered (`[camera_render]`), so that the camera half of the
//! method runs in `sim` and `eval`: each pixel's ray cast into the scene (floor, walls,
//! brick piles, the robot's legs, machines, workers as cylinders in trousers, a hi-vis
//! vest and a helmet, the poster a printed worker on its wall), the image turned into
//! the panorama by the perception crate's remap table, and a stand-in detector that reads
//! only the panorama's colours: vest-coloured blobs of a standing person's shape, grown
//! to the helmet above and the trousers below. It misses a blob at the simulated
//! detector's `miss_probability`, adds its clutter, and is fooled by the poster as a real
//! detector is, at the simulated detector's `poster_probability`: the printed vest is a
//! duller orange, which it tells by colour; a worker bent over at his wall shows too
//! little vest to be found.

use serde::{Deserialize, Serialize};
use sitetrack_perception::{BoundingBox, FisheyeModel, Label};

/// The rendered camera and the stand-in detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderConfig {
    /// Render the fisheye and take the boxes from it (false: boxes from the simulated
    /// detector, drawn from the ground truth).
    pub enabled: bool,
    /// Width and height of the fisheye image, pixels.
    pub size_px: u32,
    /// Angle from the optical axis (straight up) at the image's inscribed circle, radians
    /// (2.2: 126 degrees, 36 below the horizon).
    pub max_theta_rad: f64,
    /// Vest-coloured blobs smaller than this (panorama pixels) are not persons.
    pub min_blob_px: usize,
    /// Blobs less tall than this fraction of their width are not persons (a vest seen
    /// upright is taller than wide; the band of vest a bent worker shows is not).
    pub min_aspect: f64,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self { enabled: false, size_px: 384, max_theta_rad: 2.2, min_blob_px: 12, min_aspect: 0.6 }
    }
}

impl RenderConfig {
    /// The rendered camera's model: equidistant, no distortion, centred.
    pub fn model(&self) -> FisheyeModel {
        let half = f64::from(self.size_px) / 2.0;
        let f = half / self.max_theta_rad;
        let c = half - 0.5;
        FisheyeModel { width: self.size_px, height: self.size_px, fx: f, fy: f, cx: c, cy: c, skew: 0.0, k: [0.0; 4] }
    }

    /// Rejects values that cannot work.
    pub fn validate(&self) -> Result<(), String> {
        if !(16..=4096).contains(&self.size_px) {
            return Err("camera_render.size_px must be 16..=4096".into());
        }
        if !(self.max_theta_rad > 0.5 && self.max_theta_rad < 3.1) {
            return Err("camera_render.max_theta_rad must be in (0.5, 3.1)".into());
        }
        if !(self.min_aspect.is_finite() && self.min_aspect >= 0.0) {
            return Err("camera_render.min_aspect must be >= 0".into());
        }
        Ok(())
    }

    /// Each pixel's ray in the camera frame (z up, the optical axis), or none outside the
    /// image circle.
    pub fn rays(&self) -> Vec<Option<[f64; 3]>> {
        let m = self.model();
        let n = self.size_px;
        (0..n * n)
            .map(|i| {
                let (a, b) = ((f64::from(i % n) - m.cx) / m.fx, (f64::from(i / n) - m.cy) / m.fy);
                let theta = a.hypot(b);
                if theta > self.max_theta_rad {
                    return None;
                }
                let (s, c) = theta.sin_cos();
                let az = b.atan2(a);
                Some([s * az.cos(), s * az.sin(), c])
            })
            .collect()
    }
}

/// What a camera ray hits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Surface {
    Floor,
    Wall,
    Pile,
    Leg,
    Machine,
    /// A worker, with the hit's height.
    Worker(f64),
}

/// Colours of the rendered scene (RGB).
pub(crate) mod colour {
    pub const SKY: [u8; 3] = [200, 220, 240];
    pub const FLOOR: [u8; 3] = [120, 112, 100];
    pub const WALL: [u8; 3] = [182, 180, 172];
    pub const BRICKS: [u8; 3] = [150, 72, 50];
    pub const LEGS: [u8; 3] = [55, 55, 58];
    pub const MACHINE: [u8; 3] = [230, 200, 30];
    pub const TROUSERS: [u8; 3] = [35, 45, 110];
    pub const VEST: [u8; 3] = [250, 130, 20];
    /// The poster's vest: printed ink, a duller orange (still vest-coloured).
    pub const PRINTED_VEST: [u8; 3] = [232, 150, 70];
    pub const HELMET: [u8; 3] = [245, 245, 245];
}

/// The colour of a worker's body at height `z`: trousers to 0.9 m, the vest to 1.5 m,
/// then the helmet.
pub(crate) fn worker_colour(z: f64) -> [u8; 3] {
    if z < 0.9 {
        colour::TROUSERS
    } else if z < 1.5 {
        colour::VEST
    } else {
        colour::HELMET
    }
}

/// A printed worker 0.9 m tall centred at `centre_z`: helmet, vest, trousers scaled.
pub(crate) fn poster_colour(z: f64, centre_z: f64) -> [u8; 3] {
    let from_top = centre_z + 0.45 - z;
    if from_top < 0.12 {
        colour::HELMET
    } else if from_top < 0.45 {
        colour::PRINTED_VEST
    } else {
        colour::TROUSERS
    }
}

/// Mean blue of a blob's vest pixels above which it looks printed (between the vest's
/// 20 and the ink's 70).
const PRINTED_MEAN_BLUE: f64 = 45.0;

fn is_vest(p: &[u8]) -> bool {
    p[0] >= 200 && (80..=180).contains(&p[1]) && p[2] <= 90
}

fn is_helmet(p: &[u8]) -> bool {
    p[0] >= 215 && p[1] >= 215 && p[2] >= 215
}

fn is_trousers(p: &[u8]) -> bool {
    p[0] <= 80 && p[2] >= 80 && p[2] >= p[0] + 40
}

/// One vest-coloured blob of the panorama: its column runs merged across the seam.
#[derive(Debug, Clone, Copy)]
struct Blob {
    /// First column (may be past the seam's other side: `u_max` then exceeds the width).
    u_min: usize,
    u_max: usize,
    v_min: usize,
    v_max: usize,
    area: usize,
    /// Sum of the blue channel over the blob's pixels.
    blue: u64,
}

/// A person box the stand-in detector found, and whether its vest looks printed (duller
/// than cloth: a real detector scores a picture of a person lower, so the simulator keeps
/// such boxes at the simulated detector's `poster_probability`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FoundBox {
    pub bbox: BoundingBox,
    pub printed: bool,
}

/// Union-find over runs.
fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

/// The person boxes the stand-in detector reads off a packed RGB panorama of
/// `width x height`: vest blobs (4-connected, across the seam) of at least `min_blob_px`
/// pixels and `min_aspect` height over width, their rows grown up through the helmet and
/// down through the trousers in the blob's middle column. Best (largest) first.
pub fn blob_boxes(rgb: &[u8], width: usize, height: usize, config: &RenderConfig) -> Vec<FoundBox> {
    if width == 0 || rgb.len() != width * height * 3 {
        return Vec::new();
    }
    let px = |u: usize, v: usize| &rgb[(v * width + u) * 3..(v * width + u) * 3 + 3];
    // Runs of vest pixels per row: (row, first column, last column, sum of blue).
    let mut runs: Vec<(usize, usize, usize, u64)> = Vec::new();
    let mut row_start = Vec::with_capacity(height + 1);
    for v in 0..height {
        row_start.push(runs.len());
        let mut u = 0;
        while u < width {
            if is_vest(px(u, v)) {
                let (start, mut blue) = (u, 0);
                while u < width && is_vest(px(u, v)) {
                    blue += u64::from(px(u, v)[2]);
                    u += 1;
                }
                runs.push((v, start, u - 1, blue));
            } else {
                u += 1;
            }
        }
    }
    row_start.push(runs.len());
    let mut parent: Vec<usize> = (0..runs.len()).collect();
    let union = |parent: &mut Vec<usize>, a: usize, b: usize| {
        let (ra, rb) = (find(parent, a), find(parent, b));
        if ra != rb {
            parent[ra.max(rb)] = ra.min(rb);
        }
    };
    for v in 0..height {
        let (here, end) = (row_start[v], row_start[v + 1]);
        // Across the seam: the row's last run touching the right edge and first the left.
        if end > here + 1 && runs[here].1 == 0 && runs[end - 1].2 == width - 1 {
            union(&mut parent, here, end - 1);
        }
        if v == 0 {
            continue;
        }
        let (above, above_end) = (row_start[v - 1], here);
        let mut j = above;
        for i in here..end {
            while j < above_end && runs[j].2 < runs[i].1 {
                j += 1;
            }
            let mut k = j;
            while k < above_end && runs[k].1 <= runs[i].2 {
                union(&mut parent, i, k);
                k += 1;
            }
        }
    }
    // Per blob: rows, area, and columns on the circle (runs that touch column 0 of a
    // blob that also reaches the right edge are counted one turn on).
    let mut blobs: std::collections::BTreeMap<usize, (Blob, bool, bool)> = std::collections::BTreeMap::new();
    for (i, &(v, a, b, blue)) in runs.iter().enumerate() {
        let root = find(&mut parent, i);
        let e = blobs.entry(root).or_insert((Blob { u_min: usize::MAX, u_max: 0, v_min: v, v_max: v, area: 0, blue: 0 }, false, false));
        e.0.v_min = e.0.v_min.min(v);
        e.0.v_max = e.0.v_max.max(v);
        e.0.area += b - a + 1;
        e.0.blue += blue;
        e.1 |= a == 0;
        e.2 |= b == width - 1;
    }
    for (i, &(_, a, b, _)) in runs.iter().enumerate() {
        let root = find(&mut parent, i);
        let Some((blob, left, right)) = blobs.get_mut(&root) else { continue };
        // A blob over the seam: its left part is moved one turn right.
        let shift = if *left && *right && a < width / 2 { width } else { 0 };
        blob.u_min = blob.u_min.min(a + shift);
        blob.u_max = blob.u_max.max(b + shift);
    }
    let mut out: Vec<(usize, FoundBox)> = Vec::new();
    for (blob, _, _) in blobs.values() {
        let (w, h) = (blob.u_max - blob.u_min + 1, blob.v_max - blob.v_min + 1);
        if blob.area < config.min_blob_px || (h as f64) < config.min_aspect * w as f64 {
            continue;
        }
        let mid = ((blob.u_min + blob.u_max) / 2) % width;
        let mut top = blob.v_min;
        while top > 0 && (is_helmet(px(mid, top - 1)) || is_vest(px(mid, top - 1))) {
            top -= 1;
        }
        let mut bottom = blob.v_max;
        while bottom + 1 < height && (is_trousers(px(mid, bottom + 1)) || is_vest(px(mid, bottom + 1))) {
            bottom += 1;
        }
        let score = 0.5 + 0.45 * (blob.area as f64 / 1500.0).min(1.0);
        let bbox = BoundingBox {
            u_min: blob.u_min as f64,
            u_max: blob.u_max as f64 + 1.0,
            label: Label::Person,
            score: score as f32,
            rows: Some([top as f64, bottom as f64 + 1.0]),
        };
        out.push((blob.area, FoundBox { bbox, printed: blob.blue as f64 > PRINTED_MEAN_BLUE * blob.area as f64 }));
    }
    out.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.bbox.u_min.total_cmp(&b.1.bbox.u_min)));
    out.into_iter().map(|(_, b)| b).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paint(img: &mut [u8], width: usize, cols: std::ops::Range<usize>, rows: std::ops::Range<usize>, c: [u8; 3]) {
        for v in rows {
            for u in cols.clone() {
                img[(v * width + u) * 3..(v * width + u) * 3 + 3].copy_from_slice(&c);
            }
        }
    }

    #[test]
    fn blobs_of_a_standing_vest_become_person_boxes_grown_to_helmet_and_trousers() {
        let (w, h) = (200, 100);
        let mut img = vec![0u8; w * h * 3];
        paint(&mut img, w, 0..w, 0..h, colour::WALL);
        // A worker: helmet 10..15, vest 15..40, trousers 40..70, columns 50..60.
        paint(&mut img, w, 50..60, 10..15, colour::HELMET);
        paint(&mut img, w, 50..60, 15..40, colour::VEST);
        paint(&mut img, w, 50..60, 40..70, colour::TROUSERS);
        // A worker across the seam, vest only: columns 195..200 and 0..4.
        paint(&mut img, w, 195..200, 20..40, colour::VEST);
        paint(&mut img, w, 0..4, 20..40, colour::VEST);
        // A bent worker's band of vest: wide and flat, not a person.
        paint(&mut img, w, 100..130, 60..64, colour::VEST);
        // A speck.
        paint(&mut img, w, 150..152, 50..52, colour::VEST);
        // A printed worker (the poster's duller vest).
        paint(&mut img, w, 170..176, 20..40, colour::PRINTED_VEST);
        let found = blob_boxes(&img, w, h, &RenderConfig::default());
        assert_eq!(found.iter().map(|f| f.printed).collect::<Vec<_>>(), [false, false, true], "{found:?}");
        let boxes: Vec<BoundingBox> = found.iter().map(|f| f.bbox).collect();
        let b = boxes[0];
        assert_eq!((b.u_min, b.u_max, b.rows), (50.0, 60.0, Some([10.0, 70.0])));
        let s = boxes[1];
        assert_eq!((s.u_min, s.u_max), (195.0, 204.0), "across the seam, u_max past the width");
        assert!(boxes.iter().all(|b| b.label == Label::Person && b.score > 0.5));
        assert!(blob_boxes(&img[..30], w, h, &RenderConfig::default()).is_empty());
    }

    #[test]
    fn worker_and_poster_colours_are_the_ones_the_detector_reads() {
        assert!(is_vest(&worker_colour(1.2)) && is_helmet(&worker_colour(1.7)) && is_trousers(&worker_colour(0.5)));
        assert!(is_vest(&poster_colour(1.3, 1.3)));
        for c in [colour::SKY, colour::FLOOR, colour::WALL, colour::BRICKS, colour::LEGS, colour::MACHINE] {
            assert!(!is_vest(&c) && !is_trousers(&c), "{c:?}");
        }
    }
}
