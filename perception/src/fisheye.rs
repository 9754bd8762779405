//! The upward fisheye camera and its cylindrical panorama (paper §III-A, DESIGN.md §4).
//!
//! The lens model is OpenCV's fisheye (equidistant) model, as ROS `camera_calibration`
//! writes it (`distortion_model: equidistant`, `D = [k1, k2, k3, k4]`): a ray at angle
//! `theta` from the optical axis lands at radius
//! `r = theta * (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)` (normalised; times
//! `fx`, `fy` in pixels) from the principal point, in the direction of its azimuth. The
//! camera frame is the fisheye's OpenCV optical frame: x along image columns, y along
//! rows, z the optical axis, pointing up. Azimuth is `atan2(y, x)`, elevation
//! `pi/2 - theta`.
//!
//! The panorama is made by a remap table computed once ([`PanoramaRemap`]): each output
//! pixel's source position in the fisheye image, sampled bilinearly. Its columns are
//! exactly [`crate::camera::Panorama::column`]'s (pixel `i` covers columns `[i, i + 1)`),
//! its rows [`crate::camera::Panorama::row`]'s (row 0 at `elevation_max_rad`), so boxes
//! found on it match LiDAR azimuths with no other change.

use serde::Deserialize;

use crate::camera::Panorama;

/// A 3x3 or 1xN matrix as a ROS `camera_info` YAML holds it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct YamlMatrix {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// Row-major values.
    pub data: Vec<f64>,
}

/// The fields of a ROS `camera_info` YAML (the file `camera_calibration` writes) this
/// model reads; others (rectification, projection) are ignored.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CameraInfo {
    /// Image width, pixels.
    pub image_width: u32,
    /// Image height, pixels.
    pub image_height: u32,
    /// `K`: fx, skew, cx / 0, fy, cy / 0, 0, 1.
    pub camera_matrix: YamlMatrix,
    /// Must be `equidistant` (OpenCV's fisheye model; `fisheye` is taken too).
    pub distortion_model: String,
    /// `D`: k1..k4.
    pub distortion_coefficients: YamlMatrix,
}

/// Why a calibration cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FisheyeError {
    /// Not the fisheye model.
    #[error("distortion_model {0:?}: only equidistant (OpenCV's fisheye model) is supported")]
    Model(String),
    /// A matrix of the wrong shape or with non-finite values.
    #[error("{0} must be {1} finite numbers")]
    Shape(&'static str, &'static str),
    /// Focal lengths not positive, or an empty image.
    #[error("camera_matrix needs fx, fy > 0 and the image a size > 0")]
    Degenerate,
}

/// OpenCV's fisheye model of one camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FisheyeModel {
    /// Image size, pixels.
    pub width: u32,
    /// Image size, pixels.
    pub height: u32,
    /// Focal lengths, pixels.
    pub fx: f64,
    /// Focal lengths, pixels.
    pub fy: f64,
    /// Principal point, pixels (OpenCV's convention: pixel centres at integers).
    pub cx: f64,
    /// Principal point, pixels.
    pub cy: f64,
    /// Skew `K[0][1]` (OpenCV's `alpha = skew / fx`).
    pub skew: f64,
    /// k1..k4.
    pub k: [f64; 4],
}

impl FisheyeModel {
    /// The model of a `camera_info` calibration.
    pub fn from_camera_info(c: &CameraInfo) -> Result<Self, FisheyeError> {
        if !matches!(c.distortion_model.as_str(), "equidistant" | "fisheye") {
            return Err(FisheyeError::Model(c.distortion_model.clone()));
        }
        let k = &c.camera_matrix;
        if k.rows != 3 || k.cols != 3 || k.data.len() != 9 || !k.data.iter().all(|v| v.is_finite()) {
            return Err(FisheyeError::Shape("camera_matrix", "3x3"));
        }
        let d = &c.distortion_coefficients.data;
        if d.len() != 4 || !d.iter().all(|v| v.is_finite()) {
            return Err(FisheyeError::Shape("distortion_coefficients", "4 (k1..k4)"));
        }
        let m = Self {
            width: c.image_width,
            height: c.image_height,
            fx: k.data[0],
            fy: k.data[4],
            cx: k.data[2],
            cy: k.data[5],
            skew: k.data[1],
            k: [d[0], d[1], d[2], d[3]],
        };
        if !(m.fx > 0.0 && m.fy > 0.0) || m.width == 0 || m.height == 0 {
            return Err(FisheyeError::Degenerate);
        }
        Ok(m)
    }

    /// The image point (x right, y down, pixels) of a camera-frame direction of azimuth
    /// `azimuth_rad` and elevation `elevation_rad` (any elevation: theta up to pi).
    pub fn project(&self, azimuth_rad: f64, elevation_rad: f64) -> [f64; 2] {
        self.pixel(self.radius(std::f64::consts::FRAC_PI_2 - elevation_rad), azimuth_rad.sin_cos())
    }

    /// Normalised image radius of a ray `theta` from the optical axis.
    fn radius(&self, theta: f64) -> f64 {
        let t2 = theta * theta;
        let [k1, k2, k3, k4] = self.k;
        theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    }

    /// The pixel at normalised radius `r` in the direction of azimuth `(sin, cos)`.
    fn pixel(&self, r: f64, (s, c): (f64, f64)) -> [f64; 2] {
        let (x, y) = (r * c, r * s);
        [self.fx * x + self.skew * y + self.cx, self.fy * y + self.cy]
    }
}

/// Output columns per tile of the remap: a tile of the panorama is a narrow wedge of the
/// fisheye, so its source pixels stay in cache while the tile is made.
const TILE_COLUMNS: usize = 32;

/// A precomputed fisheye-to-panorama remap: per output pixel, the top-left source
/// pixel of its 2x2 neighbourhood and its bilinear fractions (fixed point, 1/256);
/// output pixels whose source falls outside the image are black. The table is laid out
/// tile by tile (all rows of [`TILE_COLUMNS`] columns, then the next columns), so that
/// it is read in order while the source is read a wedge at a time.
#[derive(Debug, Clone)]
pub struct PanoramaRemap {
    /// Output size, pixels.
    pub width: usize,
    /// Output size, pixels.
    pub height: usize,
    /// Source size, pixels.
    pub src_width: usize,
    /// Source size, pixels.
    pub src_height: usize,
    /// Per output pixel, in tile order: source index of the top-left neighbour
    /// (`u32::MAX`: outside).
    index: Vec<u32>,
    /// Per output pixel, in tile order: the fractions along u and v, in 1/256.
    fractions: Vec<[u8; 2]>,
}

impl PanoramaRemap {
    /// The table for `model`'s images onto `panorama` (its width and height rounded to
    /// whole pixels).
    pub fn new(model: &FisheyeModel, panorama: &Panorama) -> Self {
        let width = panorama.width_px.round().max(1.0) as usize;
        let height = panorama.height_px.round().max(1.0) as usize;
        let (sw, sh) = (model.width as usize, model.height as usize);
        let mut index = Vec::with_capacity(width * height);
        let mut fractions = Vec::with_capacity(width * height);
        // Azimuth per column once (pixel i's centre at column i + 0.5), radius per row.
        let azimuths: Vec<(f64, f64)> = (0..width).map(|i| panorama.azimuth(i as f64 + 0.5).sin_cos()).collect();
        let radii: Vec<f64> = (0..height).map(|j| model.radius(std::f64::consts::FRAC_PI_2 - panorama.elevation(j as f64))).collect();
        for tile in azimuths.chunks(TILE_COLUMNS) {
            for &r in &radii {
                for &azimuth in tile {
                    let [u, v] = model.pixel(r, azimuth);
                    let (u0, v0) = (u.floor(), v.floor());
                    if !(u0 >= 0.0 && v0 >= 0.0 && u0 + 1.0 < sw as f64 && v0 + 1.0 < sh as f64) {
                        index.push(u32::MAX);
                        fractions.push([0; 2]);
                        continue;
                    }
                    // A fraction that rounds to 256 is the next pixel's 0.
                    let f = |a: f64| ((a * 256.0).round() as u16).min(255) as u8;
                    index.push((v0 as usize * sw + u0 as usize) as u32);
                    fractions.push([f(u - u0), f(v - v0)]);
                }
            }
        }
        Self { width, height, src_width: sw, src_height: sh, index, fractions }
    }

    /// Remaps an interleaved 8-bit image of `channels` channels (`src` is
    /// `src_width x src_height x channels`) into `out` (`width x height x channels`).
    /// Returns false, touching nothing, if a buffer has the wrong size.
    pub fn remap(&self, src: &[u8], channels: usize, out: &mut [u8]) -> bool {
        if channels == 0 || src.len() != self.src_width * self.src_height * channels || out.len() != self.width * self.height * channels {
            return false;
        }
        match channels {
            1 => self.remap_channels(src, 1, out),
            3 => self.remap_channels(src, 3, out),
            4 => self.remap_channels(src, 4, out),
            n => self.remap_channels(src, n, out),
        }
        true
    }

    /// [`Self::remap`] for `n` channels; inlined where `n` is a constant (1, 3, 4), so
    /// those loops are specialised.
    #[inline(always)]
    fn remap_channels(&self, src: &[u8], n: usize, out: &mut [u8]) {
        let row = self.src_width * n;
        let mut at = 0;
        for c0 in (0..self.width).step_by(TILE_COLUMNS) {
            let cols = TILE_COLUMNS.min(self.width - c0);
            for j in 0..self.height {
                let dst_row = &mut out[(j * self.width + c0) * n..(j * self.width + c0 + cols) * n];
                let (index, fractions) = (&self.index[at..at + cols], &self.fractions[at..at + cols]);
                at += cols;
                for ((dst, &i), &[fu, fv]) in dst_row.chunks_exact_mut(n).zip(index).zip(fractions) {
                    let p = i as usize * n;
                    // Outside the image (or a table that does not fit the source): black.
                    let (Some(top), Some(bottom)) = (src.get(p..p + 2 * n), src.get(p + row..p + row + 2 * n)) else {
                        dst.fill(0);
                        continue;
                    };
                    let (fu, fv) = (u32::from(fu), u32::from(fv));
                    let (a, b, c, d) = ((256 - fu) * (256 - fv), fu * (256 - fv), (256 - fu) * fv, fu * fv);
                    for k in 0..n {
                        let sum =
                            u32::from(top[k]) * a + u32::from(top[k + n]) * b + u32::from(bottom[k]) * c + u32::from(bottom[k + n]) * d;
                        dst[k] = ((sum + (1 << 15)) >> 16) as u8;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{CameraConfig, PanoramaDirection};

    fn model(k: [f64; 4]) -> FisheyeModel {
        FisheyeModel { width: 512, height: 512, fx: 140.0, fy: 140.0, cx: 255.5, cy: 255.5, skew: 0.0, k }
    }

    fn panorama(direction: PanoramaDirection) -> Panorama {
        Panorama::from_config(&CameraConfig {
            panorama_width_px: 720.0,
            panorama_height_px: 240.0,
            direction,
            theta0_rad: 0.3,
            ..CameraConfig::default()
        })
    }

    /// The centroid (column, row, in pixel indices) of the bright pixels of a one-channel image.
    fn centroid(img: &[u8], width: usize) -> (f64, f64) {
        let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for (i, &v) in img.iter().enumerate() {
            let w = f64::from(v);
            s += w;
            sx += w * (i % width) as f64;
            sy += w * (i / width) as f64;
        }
        (sx / s, sy / s)
    }

    #[test]
    fn a_bright_spot_in_the_fisheye_lands_at_its_azimuth_and_elevation_on_the_panorama() {
        for k in [[0.0; 4], [0.06, -0.02, 0.004, -0.0006]] {
            for direction in [PanoramaDirection::Clockwise, PanoramaDirection::CounterClockwise] {
                let (m, p) = (model(k), panorama(direction));
                let remap = PanoramaRemap::new(&m, &p);
                for (az, el) in [(0.5, 0.2), (-2.0, 0.7), (3.0, -0.1), (1.4, 0.0)] {
                    // A small Gaussian spot where the model puts the direction.
                    let [u, v] = m.project(az, el);
                    let src: Vec<u8> = (0..512 * 512)
                        .map(|i| {
                            let (x, y) = ((i % 512) as f64, (i / 512) as f64);
                            (255.0 * (-((x - u).powi(2) + (y - v).powi(2)) / (2.0 * 1.5 * 1.5)).exp()).round() as u8
                        })
                        .collect();
                    let mut out = vec![0u8; remap.width * remap.height];
                    assert!(remap.remap(&src, 1, &mut out));
                    let (c, r) = centroid(&out, remap.width);
                    let (want_c, want_r) = (p.column(az), p.row(el));
                    assert!((c + 0.5 - want_c).abs() < 1.0 && (r - want_r).abs() < 1.0, "{az} {el}: ({c}, {r}) vs ({want_c}, {want_r})");
                }
            }
        }
    }

    #[test]
    fn calibrations_other_than_the_fisheye_model_or_malformed_are_refused() {
        let good = CameraInfo {
            image_width: 512,
            image_height: 512,
            camera_matrix: YamlMatrix { rows: 3, cols: 3, data: vec![160.0, 0.0, 255.5, 0.0, 160.0, 255.5, 0.0, 0.0, 1.0] },
            distortion_model: "equidistant".into(),
            distortion_coefficients: YamlMatrix { rows: 1, cols: 4, data: vec![0.01, 0.0, 0.0, 0.0] },
        };
        assert!(FisheyeModel::from_camera_info(&good).is_ok());
        let plumb = CameraInfo { distortion_model: "plumb_bob".into(), ..good.clone() };
        assert!(matches!(FisheyeModel::from_camera_info(&plumb), Err(FisheyeError::Model(_))));
        let mut nan = good.clone();
        nan.camera_matrix.data[0] = f64::NAN;
        assert!(FisheyeModel::from_camera_info(&nan).is_err());
        let mut short = good.clone();
        short.distortion_coefficients.data.pop();
        assert!(FisheyeModel::from_camera_info(&short).is_err());
        let mut zero = good;
        zero.camera_matrix.data[4] = 0.0;
        assert_eq!(FisheyeModel::from_camera_info(&zero), Err(FisheyeError::Degenerate));
        let remap = PanoramaRemap::new(&model([0.0; 4]), &panorama(PanoramaDirection::Clockwise));
        assert!(!remap.remap(&[0; 10], 1, &mut [0; 10]), "buffers of the wrong size are refused");
    }
}
