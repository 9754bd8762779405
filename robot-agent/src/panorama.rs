//! `robot-agent panorama`: a fisheye image (PNG or JPEG) turned into the cylindrical
//! panorama of `[pipeline.camera]`, by the perception crate's model and remap table.

use std::path::Path;

use sitetrack_perception::{CameraConfig, CameraInfo, FisheyeModel, Panorama, PanoramaRemap};

use crate::cli::BadInput;

/// The fisheye model of a ROS `camera_info` YAML file.
pub fn load_camera_info(path: &Path) -> anyhow::Result<FisheyeModel> {
    let text = std::fs::read_to_string(path).map_err(|e| BadInput(format!("cannot read {}: {e}", path.display())))?;
    let info: CameraInfo = serde_yaml::from_str(&text).map_err(|e| BadInput(format!("{}: not a camera_info YAML: {e}", path.display())))?;
    Ok(FisheyeModel::from_camera_info(&info).map_err(|e| BadInput(format!("{}: {e}", path.display())))?)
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
