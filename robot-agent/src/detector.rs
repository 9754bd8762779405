//! The ONNX person detector (feature `onnx`): a YOLOv8-style model run on the
//! panorama by tract, a pure-Rust ONNX runtime. The perception crate letterboxes the
//! panorama into the model's input and decodes and suppresses its output
//! ([`sitetrack_perception::decode_yolov8`]); this runs the network between the two.
//!
//! Models: an ONNX file of tract 0.23's operators (the tests' model is opset 17) with
//! one image input `[1, 3, H, W]` (float, RGB in [0, 1]) and one output `[1, 4 + classes, anchors]` (`cx, cy, w, h` in input
//! pixels, then the class scores), as `yolo export format=onnx opset=17` writes for
//! YOLOv8 and YOLO11. A model of a fixed input size is run at that size; a model of
//! dynamic size at `[detector] input_width x input_height`.

use std::path::Path;
use std::sync::Arc;

use sitetrack_perception::{BoundingBox, DecodeConfig, Detection, Letterbox, decode_yolov8};
use tract_onnx::prelude::*;

use crate::camera::DetectorConfig;

/// Why a model cannot be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum DetectorError {
    /// The file is not a model tract can run with this input.
    #[error("{path}: {message}")]
    Load {
        /// The model file.
        path: String,
        /// What tract said.
        message: String,
    },
    /// The model ran but its output cannot be read.
    #[error("inference: {0}")]
    Run(String),
}

/// A loaded model, its letterbox for one panorama size, and its decoding.
pub struct OnnxDetector {
    plan: Arc<TypedRunnableModel>,
    letterbox: Letterbox,
    decode: DecodeConfig,
    input: Vec<f32>,
}

impl std::fmt::Debug for OnnxDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxDetector").field("letterbox", &self.letterbox).field("decode", &self.decode).finish_non_exhaustive()
    }
}

impl OnnxDetector {
    /// Loads and optimises `path` for panoramas of `width x height` pixels.
    pub fn load(path: &Path, config: &DetectorConfig, width: usize, height: usize) -> Result<Self, DetectorError> {
        let load = |message: String| DetectorError::Load { path: path.display().to_string(), message };
        let model = tract_onnx::onnx().model_for_path(path).map_err(|e| load(format!("{e:#}")))?;
        if model.inputs.len() != 1 || model.outputs.len() != 1 {
            return Err(load(format!(
                "{} inputs and {} outputs; one image input and one output are needed",
                model.inputs.len(),
                model.outputs.len()
            )));
        }
        let declared = model.input_fact(0).ok().and_then(|f| f.shape.as_concrete_finite().ok().flatten());
        let (input_width, input_height) = match declared.as_deref() {
            Some([1, 3, h, w]) => (*w, *h),
            Some(other) => return Err(load(format!("input shape {other:?} is not [1, 3, H, W]"))),
            None => (config.input_width, config.input_height),
        };
        let plan = model
            .with_input_fact(0, f32::fact([1, 3, input_height, input_width]).into())
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .map_err(|e| load(format!("{e:#}")))?;
        let letterbox = Letterbox::new(width, height, config.seam_px, input_width, input_height);
        Ok(Self { plan, letterbox, decode: config.decode(), input: vec![0.0; 3 * input_width * input_height] })
    }

    /// The letterbox the model's input is filled by.
    pub fn letterbox(&self) -> &Letterbox {
        &self.letterbox
    }

    /// Runs the network on an input tensor (`[1, 3, H, W]`, as [`Letterbox::fill`]
    /// writes it): the raw output and its shape.
    pub fn infer(&self, input: &[f32]) -> Result<(Vec<f32>, Vec<usize>), DetectorError> {
        let l = &self.letterbox;
        let tensor = Tensor::from_shape(&[1, 3, l.input_height, l.input_width], input).map_err(|e| DetectorError::Run(format!("{e:#}")))?;
        let outputs = self.plan.run(tvec!(tensor.into_tvalue())).map_err(|e| DetectorError::Run(format!("{e:#}")))?;
        let view = outputs[0].to_plain_array_view::<f32>().map_err(|e| DetectorError::Run(format!("{e:#}")))?;
        Ok((view.iter().copied().collect(), view.shape().to_vec()))
    }

    /// The boxes on a packed RGB panorama of the size this detector was loaded for.
    pub fn detect(&mut self, rgb: &[u8]) -> Result<Vec<Detection>, DetectorError> {
        let mut input = std::mem::take(&mut self.input);
        let filled = self.letterbox.fill(rgb, &mut input);
        let result = if filled {
            self.infer(&input).and_then(|(out, shape)| {
                decode_yolov8(&out, &shape, &self.letterbox, &self.decode).map_err(|e| DetectorError::Run(e.to_string()))
            })
        } else {
            Err(DetectorError::Run(format!(
                "the panorama has {} bytes, not {}x{} RGB",
                rgb.len(),
                self.letterbox.panorama_width,
                self.letterbox.panorama_height
            )))
        };
        self.input = input;
        result
    }
}

impl crate::camera::Detector for OnnxDetector {
    fn detect(&mut self, panorama: &[u8]) -> Result<Vec<BoundingBox>, String> {
        let found = OnnxDetector::detect(self, panorama).map_err(|e| e.to_string())?;
        Ok(found.iter().map(|d| d.to_box(&self.decode)).collect())
    }
}
