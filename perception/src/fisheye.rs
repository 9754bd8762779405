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

/// Bits of the bilinear fractions: 1/32 of a pixel, as OpenCV's `remap` (`INTER_BITS`).
const FRACTION_BITS: u32 = 5;
const ONE: u32 = 1 << FRACTION_BITS;
/// Fraction codes: `fu | fv << FRACTION_BITS`.
#[cfg_attr(not(all(target_arch = "x86_64", target_feature = "sse2")), allow(dead_code))] // the vector path's table
const CODES: usize = 1 << (2 * FRACTION_BITS);

/// The four bilinear weights of a fraction code (top-left, top-right, bottom-left,
/// bottom-right) in 1/65536, the product of the fractions scaled to sum to 65536 (the
/// one weight of 65536, at fractions 0, is held at 65535).
fn weights(code: u16) -> [u16; 4] {
    let (fu, fv) = (u32::from(code) & (ONE - 1), u32::from(code) >> FRACTION_BITS);
    let q = |w: u32| (w << (16 - 2 * FRACTION_BITS)).min(u32::from(u16::MAX)) as u16;
    [q((ONE - fu) * (ONE - fv)), q(fu * (ONE - fv)), q((ONE - fu) * fv), q(fu * fv)]
}

/// One channel's blend, the arithmetic of the vector path lane by lane: each tap is the
/// byte times 256 times its weight, keeping the high 16 bits; the four are summed and
/// rounded to the byte. Within 0.52 of exact bilinear at the code's fractions.
#[inline(always)]
fn blend_channel(taps: [u8; 4], w: [u16; 4]) -> u8 {
    let tap = |t: u8, w: u16| ((u32::from(t) << 8) * u32::from(w)) >> 16;
    let sum = tap(taps[0], w[0]) + tap(taps[1], w[1]) + tap(taps[2], w[2]) + tap(taps[3], w[3]);
    ((sum + 128) >> 8) as u8
}

/// The scalar blend of one output pixel of `dst.len()` channels whose top-left source
/// neighbour starts at byte `p` (`row` bytes per source row); false, touching nothing,
/// when the neighbourhood is not in `src`.
#[inline(always)]
fn blend_pixel(src: &[u8], p: usize, row: usize, code: u16, dst: &mut [u8]) -> bool {
    let n = dst.len();
    let (Some(top), Some(bottom)) = (src.get(p..p + 2 * n), src.get(p + row..p + row + 2 * n)) else {
        return false;
    };
    let w = weights(code);
    for (k, d) in dst.iter_mut().enumerate() {
        *d = blend_channel([top[k], top[k + n], bottom[k], bottom[k + n]], w);
    }
    true
}

/// A precomputed fisheye-to-panorama remap: per output pixel, the top-left source
/// pixel of its 2x2 neighbourhood and its bilinear fractions (in 1/32 of a pixel);
/// output pixels whose source falls outside the image are black.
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
    /// Per output pixel, row by row: source index of the top-left neighbour
    /// (`u32::MAX`: outside).
    index: Vec<u32>,
    /// Per output pixel: its fraction code, `fu | fv << FRACTION_BITS`.
    codes: Vec<u16>,
    /// Per fraction code, the weights laid out for the RGB vector path: the top row's
    /// (left x3, right x3, 0, 0) and the bottom row's.
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    rgb_weights: Box<[[safe_arch::m128i; 2]; CODES]>,
}

impl PanoramaRemap {
    /// The table for `model`'s images onto `panorama` (its width and height rounded to
    /// whole pixels).
    pub fn new(model: &FisheyeModel, panorama: &Panorama) -> Self {
        let width = panorama.width_px.round().max(1.0) as usize;
        let height = panorama.height_px.round().max(1.0) as usize;
        let (sw, sh) = (model.width as usize, model.height as usize);
        let mut index = Vec::with_capacity(width * height);
        let mut codes = Vec::with_capacity(width * height);
        // Azimuth per column once (pixel i's centre at column i + 0.5), radius per row.
        let azimuths: Vec<(f64, f64)> = (0..width).map(|i| panorama.azimuth(i as f64 + 0.5).sin_cos()).collect();
        for j in 0..height {
            let r = model.radius(std::f64::consts::FRAC_PI_2 - panorama.elevation(j as f64));
            for &azimuth in &azimuths {
                let [u, v] = model.pixel(r, azimuth);
                let (u0, v0) = (u.floor(), v.floor());
                if !(u0 >= 0.0 && v0 >= 0.0 && u0 + 1.0 < sw as f64 && v0 + 1.0 < sh as f64) {
                    index.push(u32::MAX);
                    codes.push(0);
                    continue;
                }
                // A fraction that rounds to one is the next pixel's 0.
                let f = |a: f64| ((a * f64::from(ONE)).round() as u32).min(ONE - 1) as u16;
                index.push((v0 as usize * sw + u0 as usize) as u32);
                codes.push(f(u - u0) | f(v - v0) << FRACTION_BITS);
            }
        }
        Self {
            width,
            height,
            src_width: sw,
            src_height: sh,
            index,
            codes,
            #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
            rgb_weights: Box::new(std::array::from_fn(|code| {
                let [a, b, c, d] = weights(code as u16);
                [[a, a, a, b, b, b, 0, 0].into(), [c, c, c, d, d, d, 0, 0].into()]
            })),
        }
    }

    /// Remaps an interleaved 8-bit image of `channels` channels (`src` is
    /// `src_width x src_height x channels`) into `out` (`width x height x channels`).
    /// Returns false, touching nothing, if a buffer has the wrong size.
    ///
    /// Three channels (RGB, what the camera stage feeds) take a vector path on x86-64:
    /// SSE2, part of that target's baseline, through `safe_arch`'s safe wrappers, so no
    /// detection at run time and no `unsafe`. Its output is bit-identical to the scalar
    /// path, which every other case takes.
    pub fn remap(&self, src: &[u8], channels: usize, out: &mut [u8]) -> bool {
        if !self.fits(src, channels, out) {
            return false;
        }
        match channels {
            1 => self.remap_scalar_n(src, 1, out),
            #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
            3 => self.remap_rgb_sse2(src, out),
            4 => self.remap_scalar_n(src, 4, out),
            n => self.remap_scalar_n(src, n, out),
        }
        true
    }

    /// [`Self::remap`] by the scalar path for any number of channels: the reference the
    /// vector path is tested against.
    pub fn remap_scalar(&self, src: &[u8], channels: usize, out: &mut [u8]) -> bool {
        if !self.fits(src, channels, out) {
            return false;
        }
        self.remap_scalar_n(src, channels, out);
        true
    }

    fn fits(&self, src: &[u8], channels: usize, out: &[u8]) -> bool {
        channels != 0 && src.len() == self.src_width * self.src_height * channels && out.len() == self.width * self.height * channels
    }

    /// The scalar path; inlined where `n` is a constant (1, 4), so those loops are
    /// specialised.
    #[inline(always)]
    fn remap_scalar_n(&self, src: &[u8], n: usize, out: &mut [u8]) {
        let row = self.src_width * n;
        for ((dst, &i), &code) in out.chunks_exact_mut(n).zip(&self.index).zip(&self.codes) {
            // Outside the image (or a table that does not fit the source): black. The
            // marker is tested first: times `n` it would overflow a 32-bit usize.
            if i == u32::MAX {
                dst.fill(0);
                continue;
            }
            if !blend_pixel(src, i as usize * n, row, code, dst) {
                dst.fill(0);
            }
        }
    }

    /// The RGB path with SSE2. Per pixel, each source row's 8 bytes (two pixels and two
    /// bytes of the next) widen to 16-bit lanes holding byte x 256; one multiply by the
    /// row's weights (keeping the high half) and an add give the left and right sums in
    /// lanes 0-2 and 3-5; a shift adds them, and the bytes are rounded and packed.
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    fn remap_rgb_sse2(&self, src: &[u8], out: &mut [u8]) {
        use safe_arch::*;
        let row = self.src_width * 3;
        let zero = zeroed_m128i();
        let half = set_splat_i16_m128i(128);
        let table: &[[m128i; 2]; CODES] = &self.rgb_weights;
        for ((dst, &i), &code) in out.chunks_exact_mut(3).zip(&self.index).zip(&self.codes) {
            let p = i as usize * 3;
            // Both rows' 8 bytes in one bounds check.
            let Some(window) = src.get(p..p + row + 8) else {
                // Outside the image, or its last pixels (no 8 bytes after them): the scalar
                // blend, or black.
                if !blend_pixel(src, p, row, code, dst) {
                    dst.fill(0);
                }
                continue;
            };
            let word = |at: usize| i64::from_le_bytes(window[at..at + 8].try_into().unwrap_or([0; 8]));
            let (top, bottom) = (word(0), word(row));
            let [wt, wb] = table[usize::from(code) % CODES];
            let t = unpack_low_i8_m128i(zero, set_i64_m128i_s(top));
            let b = unpack_low_i8_m128i(zero, set_i64_m128i_s(bottom));
            let s = add_i16_m128i(mul_u16_keep_high_m128i(t, wt), mul_u16_keep_high_m128i(b, wb));
            let s = add_i16_m128i(s, byte_shr_imm_u128_m128i::<6>(s));
            let bytes = pack_i16_to_u8_m128i(shr_imm_u16_m128i::<8>(add_i16_m128i(s, half)), zero);
            dst.copy_from_slice(&get_i32_from_m128i_s(bytes).to_le_bytes()[..3]);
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
    fn the_rgb_path_gives_the_scalar_paths_bytes_and_bilinear_within_half_a_grey_level() {
        // A fisheye that fills its image, so the panorama's edge rows read its last pixels.
        let m = FisheyeModel { width: 97, height: 61, fx: 30.0, fy: 30.0, cx: 48.0, cy: 30.0, skew: 0.0, k: [0.02, 0.0, 0.0, 0.0] };
        let p = Panorama::from_config(&CameraConfig {
            panorama_width_px: 400.0,
            panorama_height_px: 90.0,
            elevation_min_rad: -0.6,
            ..CameraConfig::default()
        });
        let remap = PanoramaRemap::new(&m, &p);
        let mut state = 0x9e37_79b9_u32;
        let mut src: Vec<u8> = (0..97 * 61 * 3)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                (state >> 24) as u8
            })
            .collect();
        // Saturated patches, where a rounding that overflows would show.
        src[..600].fill(255);
        src[9000..9600].fill(0);
        let (mut fast, mut slow) = (vec![1u8; 400 * 90 * 3], vec![2u8; 400 * 90 * 3]);
        assert!(remap.remap(&src, 3, &mut fast) && remap.remap_scalar(&src, 3, &mut slow));
        assert_eq!(fast, slow);
        assert!(remap.index.contains(&(97 * 61 - 97 - 2)), "the last source pixel is read");
        assert!(remap.index.contains(&u32::MAX), "some of the panorama is outside the image");
        // Against bilinear in floating point at the table's fractions.
        for (k, (&i, &code)) in remap.index.iter().zip(&remap.codes).enumerate() {
            let px = &fast[k * 3..][..3];
            if i == u32::MAX {
                assert_eq!(px, [0, 0, 0]);
                continue;
            }
            let (fu, fv) = (f64::from(code & 31) / 32.0, f64::from(code >> 5) / 32.0);
            for (c, &got) in px.iter().enumerate() {
                let s = |d: usize| f64::from(src[(i as usize + d) * 3 + c]);
                let want = (1.0 - fv) * ((1.0 - fu) * s(0) + fu * s(1)) + fv * ((1.0 - fu) * s(97) + fu * s(98));
                assert!((f64::from(got) - want).abs() <= 0.52, "{got} vs {want}");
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
