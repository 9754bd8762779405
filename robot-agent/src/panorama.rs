//! `robot-agent panorama`: a fisheye image (PNG or JPEG) turned into the cylindrical
//! panorama of `[pipeline.camera]`, by the perception crate's model and remap table.

use std::path::Path;

use sitetrack_perception::{CameraConfig, FisheyeModel, Panorama, PanoramaRemap};

use crate::cli::BadInput;

/// The fisheye model of a ROS `camera_info` YAML file.
pub fn load_camera_info(path: &Path) -> anyhow::Result<FisheyeModel> {
    Ok(robot_agent::camera::load_camera_info(path).map_err(BadInput)?)
}

/// The panorama of `image` (RGB), which must be the calibration's size.
pub fn panorama(model: &FisheyeModel, camera: &CameraConfig, image: &image::DynamicImage) -> anyhow::Result<image::RgbImage> {
    if (image.width(), image.height()) != (model.width, model.height) {
        return Err(BadInput(format!(
            "the image is {}x{}, the calibration's {}x{} (a scaled image needs a scaled calibration)",
            image.width(),
            image.height(),
            model.width,
            model.height
        ))
        .into());
    }
    let remap = PanoramaRemap::new(model, &Panorama::from_config(camera));
    let rgb = image.to_rgb8();
    let mut out = vec![0u8; remap.width * remap.height * 3];
    anyhow::ensure!(remap.remap(rgb.as_raw(), 3, &mut out), "remap buffers do not match");
    image::RgbImage::from_raw(remap.width as u32, remap.height as u32, out).ok_or_else(|| anyhow::anyhow!("panorama buffer"))
}

/// Reads `input`, writes its panorama to `out` (PNG).
pub fn panorama_file(model: &FisheyeModel, camera: &CameraConfig, input: &Path, out: &Path) -> anyhow::Result<(u32, u32)> {
    let image = image::open(input).map_err(|e| BadInput(format!("{}: {e}", input.display())))?;
    let pano = panorama(model, camera, &image)?;
    pano.save_with_format(out, image::ImageFormat::Png).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
    Ok(pano.dimensions())
}

/// Runs the detector of `config` (model `model`) on `input`: a fisheye image when a
/// calibration is given (made into the panorama first), else the panorama itself; draws
/// the boxes on the panorama into `out` (PNG: persons red, vehicles blue, others yellow).
#[cfg(feature = "onnx")]
pub fn detect_file(
    model: &Path,
    config: &robot_agent::AgentConfig,
    camera_info: Option<&Path>,
    input: &Path,
    out: &Path,
) -> anyhow::Result<Vec<sitetrack_perception::BoundingBox>> {
    use robot_agent::detector::OnnxDetector;
    use sitetrack_perception::Label;

    let image = image::open(input).map_err(|e| BadInput(format!("{}: {e}", input.display())))?;
    let mut pano = match camera_info {
        Some(info) => panorama(&load_camera_info(info)?, &config.pipeline.camera, &image)?,
        None => image.to_rgb8(),
    };
    let (w, h) = (pano.width() as usize, pano.height() as usize);
    let mut detector = OnnxDetector::load(model, &config.detector, w, h).map_err(|e| BadInput(e.to_string()))?;
    let decode = config.detector.decode();
    let found: Vec<_> = detector.detect(pano.as_raw())?.iter().map(|d| d.to_box(&decode)).collect();
    for b in &found {
        let colour = match b.label {
            Label::Person => [230, 30, 30],
            Label::Vehicle => [30, 80, 230],
            _ => [240, 200, 0],
        };
        let [top, bottom] = b.rows.unwrap_or([0.0, h as f64 - 1.0]);
        draw_rect(&mut pano, b.u_min, b.u_max, top, bottom, colour);
    }
    pano.save_with_format(out, image::ImageFormat::Png).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
    Ok(found)
}

/// A 2-pixel outline of columns `u_min..u_max` (wrapped around the panorama's seam) and
/// rows `top..bottom`.
#[cfg(feature = "onnx")]
fn draw_rect(img: &mut image::RgbImage, u_min: f64, u_max: f64, top: f64, bottom: f64, colour: [u8; 3]) {
    let (w, h) = (i64::from(img.width()), i64::from(img.height()));
    let (u0, u1) = (u_min.floor() as i64, u_max.ceil() as i64);
    let (v0, v1) = ((top.floor() as i64).clamp(0, h - 1), (bottom.ceil() as i64).clamp(0, h - 1));
    let mut put = |u: i64, v: i64| {
        if (0..h).contains(&v) {
            img.put_pixel(u.rem_euclid(w) as u32, v as u32, image::Rgb(colour));
        }
    };
    for u in u0..=u1 {
        for t in 0..2 {
            put(u, v0 + t);
            put(u, v1 - t);
        }
    }
    for v in v0..=v1 {
        for t in 0..2 {
            put(u0 + t, v);
            put(u1 - t, v);
        }
    }
}
