//! The person detector's arithmetic around the network, which the ONNX runtime (in
//! robot-agent) does not do: the panorama letterboxed into the model's input with its
//! seam repeated, YOLOv8-style output decoded into boxes on the panorama, and
//! non-maximum suppression that knows the panorama wraps.
//!
//! The seam: a person standing where the panorama's last column meets its first is cut
//! in two. The first `seam_px` columns are repeated after the last one, so the detector
//! sees him whole; a box found there keeps `u_max` past the width (as [`BoundingBox`]
//! allows), a box wholly in the repeat is moved back by one width, and suppression
//! compares boxes a width apart as the same place.

use crate::camera::BoundingBox;
use sitetrack_proto::Label;

/// The panorama (with its seam repeat) scaled into the model's input, aspect kept, the
/// rest padded grey (114, as YOLOv8 is trained), as Ultralytics' letterbox does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    /// Width of the panorama, pixels (one turn).
    pub panorama_width: usize,
    /// Height of the panorama, pixels.
    pub panorama_height: usize,
    /// Columns of the start repeated after the end.
    pub seam_px: usize,
    /// The model's input width, pixels.
    pub input_width: usize,
    /// The model's input height, pixels.
    pub input_height: usize,
    /// Width and height of the scaled image inside the input.
    pub scaled: [usize; 2],
    /// Left and top padding, pixels.
    pub pad: [usize; 2],
}

/// The grey of the padding, as YOLOv8 is trained with.
const PAD_GREY: f32 = 114.0 / 255.0;

impl Letterbox {
    /// The letterbox of a `width x height` panorama (plus `seam_px` repeated columns,
    /// at most the width) into an `input_width x input_height` input.
    pub fn new(width: usize, height: usize, seam_px: usize, input_width: usize, input_height: usize) -> Self {
        let seam_px = seam_px.min(width);
        let src_w = (width + seam_px).max(1) as f64;
        let src_h = height.max(1) as f64;
        let scale = (input_width as f64 / src_w).min(input_height as f64 / src_h);
        let scaled = [
            ((src_w * scale).round() as usize).clamp(1, input_width.max(1)),
            ((src_h * scale).round() as usize).clamp(1, input_height.max(1)),
        ];
        let pad = [(input_width.saturating_sub(scaled[0])) / 2, (input_height.saturating_sub(scaled[1])) / 2];
        Self { panorama_width: width, panorama_height: height, seam_px, input_width, input_height, scaled, pad }
    }

    /// Width of the panorama with its seam repeat.
    pub fn extended_width(&self) -> usize {
        self.panorama_width + self.seam_px
    }

    /// Fills `out` (`3 x input_height x input_width`, planar RGB in [0, 1], the NCHW
    /// tensor of one image) from the packed RGB panorama `rgb`. Bilinear with pixel
    /// centres at half-integers and edges replicated, as OpenCV's `INTER_LINEAR`.
    /// False when the buffers are not the sizes this letterbox was made for.
    pub fn fill(&self, rgb: &[u8], out: &mut [f32]) -> bool {
        let (w, h) = (self.panorama_width, self.panorama_height);
        let (iw, ih) = (self.input_width, self.input_height);
        if w == 0 || h == 0 || rgb.len() != w * h * 3 || out.len() != 3 * iw * ih {
            return false;
        }
        out.fill(PAD_GREY);
        let ext_w = self.extended_width();
        let taps = |dst: usize, src_len: usize, dst_len: usize| {
            let s = ((dst as f64 + 0.5) * src_len as f64 / dst_len as f64 - 0.5).max(0.0);
            let i = s.floor() as usize;
            if i + 1 >= src_len { (src_len - 1, src_len - 1, 0.0) } else { (i, i + 1, (s - i as f64) as f32) }
        };
        // Columns of the extended image map back into the panorama modulo its width.
        let cols: Vec<(usize, usize, f32)> = (0..self.scaled[0])
            .map(|x| {
                let (a, b, f) = taps(x, ext_w, self.scaled[0]);
                (3 * (a % w), 3 * (b % w), f)
            })
            .collect();
        let plane = iw * ih;
        for y in 0..self.scaled[1] {
            let (r0, r1, fy) = taps(y, h, self.scaled[1]);
            let (row0, row1) = (&rgb[r0 * w * 3..(r0 + 1) * w * 3], &rgb[r1 * w * 3..(r1 + 1) * w * 3]);
            let base = (y + self.pad[1]) * iw + self.pad[0];
            for (x, &(a, b, fx)) in cols.iter().enumerate() {
                for c in 0..3 {
                    let top = f32::from(row0[a + c]) * (1.0 - fx) + f32::from(row0[b + c]) * fx;
                    let bottom = f32::from(row1[a + c]) * (1.0 - fx) + f32::from(row1[b + c]) * fx;
                    out[c * plane + base + x] = (top * (1.0 - fy) + bottom * fy) / 255.0;
                }
            }
        }
        true
    }

    /// An input-pixel point back on the (extended) panorama, pixels.
    pub fn to_panorama(&self, x: f64, y: f64) -> [f64; 2] {
        let sx = self.scaled[0] as f64 / self.extended_width().max(1) as f64;
        let sy = self.scaled[1] as f64 / self.panorama_height.max(1) as f64;
        [(x - self.pad[0] as f64) / sx, (y - self.pad[1] as f64) / sy]
    }
}

/// How the network's output is read.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodeConfig {
    /// Candidates scored below this are dropped before suppression.
    pub score_threshold: f32,
    /// A box overlapping a better one of its class by more than this IoU is suppressed.
    pub iou_threshold: f32,
    /// Boxes kept at most per image, best first.
    pub max_detections: usize,
    /// Output class indices taken as persons (COCO: 0).
    pub person_class_ids: Vec<usize>,
    /// Output class indices taken as vehicles (COCO: 2 car, 5 bus, 7 truck).
    pub vehicle_class_ids: Vec<usize>,
}

impl Default for DecodeConfig {
    fn default() -> Self {
        Self {
            score_threshold: 0.25,
            iou_threshold: 0.45,
            max_detections: 100,
            person_class_ids: vec![0],
            vehicle_class_ids: vec![2, 5, 7],
        }
    }
}

/// One decoded box on the panorama, before it becomes a [`BoundingBox`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// Left, top, right, bottom, panorama pixels (right may pass the width at the seam).
    pub rect: [f64; 4],
    /// The output class index.
    pub class_id: usize,
    /// The class's score.
    pub score: f32,
}

/// Why an output cannot be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Not `[1, 4 + classes, anchors]` (or `[4 + classes, anchors]`).
    #[error("output shape {0:?} is not YOLOv8's [1, 4 + classes, anchors]")]
    Shape(Vec<usize>),
}

/// Decodes a YOLOv8 output (`[1, 4 + classes, anchors]`, rows `cx, cy, w, h` in input
/// pixels then one score per class) through `letterbox` into boxes on the panorama,
/// suppressed, best first. Each anchor takes its best class; non-finite rows and boxes
/// of no size are skipped.
pub fn decode_yolov8(output: &[f32], shape: &[usize], letterbox: &Letterbox, config: &DecodeConfig) -> Result<Vec<Detection>, DecodeError> {
    let (rows, anchors) = match shape {
        [1, r, a] | [r, a] => (*r, *a),
        _ => return Err(DecodeError::Shape(shape.to_vec())),
    };
    if rows < 5 || output.len() != rows * anchors {
        return Err(DecodeError::Shape(shape.to_vec()));
    }
    let at = |row: usize, a: usize| output[row * anchors + a];
    let width = letterbox.panorama_width as f64;
    let mut candidates = Vec::new();
    for a in 0..anchors {
        let Some((class_id, score)) =
            (4..rows).map(|r| (r - 4, at(r, a))).filter(|(_, s)| s.is_finite()).max_by(|x, y| x.1.total_cmp(&y.1))
        else {
            continue;
        };
        if score < config.score_threshold {
            continue;
        }
        let [cx, cy, w, h] = [0, 1, 2, 3].map(|r| f64::from(at(r, a)));
        if ![cx, cy, w, h].iter().all(|v| v.is_finite()) || w <= 0.0 || h <= 0.0 {
            continue;
        }
        let [l, t] = letterbox.to_panorama(cx - w / 2.0, cy - h / 2.0);
        let [r, b] = letterbox.to_panorama(cx + w / 2.0, cy + h / 2.0);
        let (t, b) = (t.max(0.0), b.min(letterbox.panorama_height as f64));
        let (mut l, mut r) = (l.max(0.0), r.min(letterbox.extended_width() as f64));
        if r <= l || b <= t {
            continue;
        }
        // Wholly in the seam's repeat: the same place one turn back.
        if l >= width {
            l -= width;
            r -= width;
        }
        candidates.push(Detection { rect: [l, t, r, b], class_id, score });
    }
    Ok(suppress(candidates, width, config))
}

/// Intersection over union of two rectangles, the second also tried one panorama
/// width to either side (the same place on the cylinder).
fn iou_on_cylinder(a: &[f64; 4], b: &[f64; 4], width: f64) -> f64 {
    let area = |r: &[f64; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    [-width, 0.0, width]
        .iter()
        .map(|shift| {
            let iw = (a[2].min(b[2] + shift) - a[0].max(b[0] + shift)).max(0.0);
            let inter = iw * ih;
            let union = area(a) + area(b) - inter;
            if union > 0.0 { inter / union } else { 0.0 }
        })
        .fold(0.0, f64::max)
}

/// Greedy non-maximum suppression per class, best score first (ties by position, so the
/// result does not depend on the anchors' order), at most `max_detections`.
fn suppress(mut candidates: Vec<Detection>, width: f64, config: &DecodeConfig) -> Vec<Detection> {
    candidates.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.rect[0].total_cmp(&b.rect[0])).then(a.rect[1].total_cmp(&b.rect[1])));
    let mut kept: Vec<Detection> = Vec::new();
    for c in candidates {
        if kept.len() >= config.max_detections {
            break;
        }
        if kept.iter().all(|k| k.class_id != c.class_id || iou_on_cylinder(&k.rect, &c.rect, width) <= f64::from(config.iou_threshold)) {
            kept.push(c);
        }
    }
    kept
}

impl Detection {
    /// The pipeline's box: columns and rows, the label of its class.
    pub fn to_box(&self, config: &DecodeConfig) -> BoundingBox {
        let label = if config.person_class_ids.contains(&self.class_id) {
            Label::Person
        } else if config.vehicle_class_ids.contains(&self.class_id) {
            Label::Vehicle
        } else {
            Label::Other
        };
        BoundingBox { u_min: self.rect[0], u_max: self.rect[2], label, score: self.score, rows: Some([self.rect[1], self.rect[3]]) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_letterbox_keeps_the_aspect_and_centres_the_image() {
        // 1920 + 128 = 2048 x 640 into 640 x 640: scale 0.3125, 640 x 200, 220 above.
        let l = Letterbox::new(1920, 640, 128, 640, 640);
        assert_eq!((l.scaled, l.pad), ([640, 200], [0, 220]));
        let [u, v] = l.to_panorama(320.0, 320.0);
        assert!((u - 1024.0).abs() < 1e-9 && (v - 320.0).abs() < 1e-9, "{u} {v}");
        assert_eq!(Letterbox::new(100, 100, 500, 64, 32).seam_px, 100, "the repeat is at most one turn");
    }

    #[test]
    fn fill_repeats_the_seam_and_pads_grey() {
        // A 4 x 1 panorama of distinct greys, 2 columns repeated, into an 6 x 3 input
        // at scale 1: rows 0 and 2 are padding, row 1 is the columns 0 1 2 3 0 1.
        let rgb: Vec<u8> = [10u8, 20, 30, 40].iter().flat_map(|&g| [g, g, g]).collect();
        let l = Letterbox::new(4, 1, 2, 6, 3);
        assert_eq!((l.scaled, l.pad), ([6, 1], [0, 1]));
        let mut out = vec![0.0; 3 * 6 * 3];
        assert!(l.fill(&rgb, &mut out));
        let row: Vec<u8> = out[6..12].iter().map(|v| (v * 255.0).round() as u8).collect();
        assert_eq!(row, [10, 20, 30, 40, 10, 20]);
        assert!(out[..6].iter().chain(&out[12..18]).all(|&v| v == PAD_GREY));
        assert!(!l.fill(&rgb[..9], &mut out), "a panorama of the wrong size is refused");
    }

    fn output(boxes: &[([f32; 4], [f32; 2])]) -> (Vec<f32>, Vec<usize>) {
        let n = boxes.len();
        let mut out = vec![0.0; 6 * n];
        for (a, (b, s)) in boxes.iter().enumerate() {
            for r in 0..4 {
                out[r * n + a] = b[r];
            }
            out[4 * n + a] = s[0];
            out[5 * n + a] = s[1];
        }
        (out, vec![1, 6, n])
    }

    #[test]
    fn decoding_suppresses_overlaps_per_class_and_across_the_seam() {
        // Scale 1, no padding: input pixels are panorama pixels; the panorama is 100 wide
        // with 20 columns repeated.
        let l = Letterbox::new(100, 50, 20, 120, 50);
        assert_eq!((l.scaled, l.pad), ([120, 50], [0, 0]));
        let config = DecodeConfig { person_class_ids: vec![0], vehicle_class_ids: vec![1], ..DecodeConfig::default() };
        let (out, shape) = output(&[
            ([30.0, 25.0, 10.0, 20.0], [0.9, 0.0]),  // a person
            ([31.0, 25.0, 10.0, 20.0], [0.8, 0.0]),  // the same, suppressed
            ([31.0, 25.0, 10.0, 20.0], [0.0, 0.7]),  // a vehicle there: another class, kept
            ([60.0, 25.0, 10.0, 20.0], [0.1, 0.0]),  // below the threshold
            ([100.0, 25.0, 12.0, 20.0], [0.6, 0.0]), // across the seam: u 94..106
            ([3.0, 25.0, 6.0, 20.0], [0.5, 0.0]),    // its cut half at the start: suppressed
            ([112.0, 25.0, 8.0, 20.0], [0.55, 0.0]), // wholly in the repeat: back at 8..16
            ([f32::NAN, 25.0, 8.0, 20.0], [0.99, 0.0]),
        ]);
        let d = decode_yolov8(&out, &shape, &l, &config).unwrap();
        let got: Vec<(usize, [f64; 4])> = d.iter().map(|d| (d.class_id, d.rect)).collect();
        assert_eq!(
            got,
            [(0, [25.0, 15.0, 35.0, 35.0]), (1, [26.0, 15.0, 36.0, 35.0]), (0, [94.0, 15.0, 106.0, 35.0]), (0, [8.0, 15.0, 16.0, 35.0])]
        );
        let b = d[0].to_box(&config);
        assert_eq!((b.u_min, b.u_max, b.label, b.rows), (25.0, 35.0, Label::Person, Some([15.0, 35.0])));
        assert_eq!(d[1].to_box(&config).label, Label::Vehicle);
        assert!(decode_yolov8(&out, &[1, 6, 3], &l, &config).is_err());
        assert!(decode_yolov8(&out[..4], &[1, 4, 1], &l, &config).is_err(), "no class row");
        let one = DecodeConfig { max_detections: 1, ..config };
        assert_eq!(decode_yolov8(&out, &shape, &l, &one).unwrap().len(), 1);
    }
}
