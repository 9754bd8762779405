//! The camera path on board: fisheye images (`sensor_msgs/Image` or a JPEG
//! `CompressedImage`) -> the cylindrical panorama (the perception crate's remap table)
//! -> a person detector -> panorama boxes stamped with the image's stamp, which pair
//! with scans as a detector's `Detection2DArray` would.
//!
//! A bag runs the stage in line (the same boxes every replay); live topics run it in
//! its own thread ([`CameraWorker`]), so a slow model never stalls LiDAR tracking: an
//! image that arrives while the detector is busy replaces the one waiting (counted),
//! and scans whose boxes do not come within `[ros] max_wait_ms` go without them.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

use serde::{Deserialize, Serialize};
use sitetrack_perception::{BoundingBox, DecodeConfig};

/// The detector run on panoramas made from `[ros] image_topic` (`[detector]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorConfig {
    /// The ONNX model (YOLOv8-style output); needed when `[ros] image_topic` is set.
    pub model: Option<PathBuf>,
    /// Input width of a model of dynamic size, pixels (a fixed-size model's own is used).
    pub input_width: usize,
    /// Input height of a model of dynamic size, pixels.
    pub input_height: usize,
    /// Columns of the panorama's start repeated after its end, so that a person on the
    /// seam is seen whole, pixels.
    pub seam_px: usize,
    /// Candidates scored below this are dropped.
    pub score_threshold: f32,
    /// Non-maximum suppression: a box overlapping a better one of its class by more than
    /// this IoU is dropped.
    pub iou_threshold: f32,
    /// Boxes kept per image at most.
    pub max_detections: usize,
    /// The model's class indices that are persons (COCO: 0).
    pub person_class_ids: Vec<usize>,
    /// The model's class indices that are vehicles (COCO: 2 car, 5 bus, 7 truck).
    pub vehicle_class_ids: Vec<usize>,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        let d = DecodeConfig::default();
        Self {
            model: None,
            input_width: 640,
            input_height: 640,
            seam_px: 128,
            score_threshold: d.score_threshold,
            iou_threshold: d.iou_threshold,
            max_detections: d.max_detections,
            person_class_ids: d.person_class_ids,
            vehicle_class_ids: d.vehicle_class_ids,
        }
    }
}

impl DetectorConfig {
    /// The decoding's part of the configuration.
    pub fn decode(&self) -> DecodeConfig {
        DecodeConfig {
            score_threshold: self.score_threshold,
            iou_threshold: self.iou_threshold,
            max_detections: self.max_detections,
            person_class_ids: self.person_class_ids.clone(),
            vehicle_class_ids: self.vehicle_class_ids.clone(),
        }
    }

    /// Rejects values that cannot work.
    pub fn validate(&self) -> Result<(), String> {
        if self.input_width == 0 || self.input_height == 0 || self.input_width > 8192 || self.input_height > 8192 {
            return Err("detector.input_width and input_height must be 1..=8192".into());
        }
        if !(0.0..=1.0).contains(&self.score_threshold) || !(0.0..=1.0).contains(&self.iou_threshold) {
            return Err("detector.score_threshold and iou_threshold must be in [0, 1]".into());
        }
        if self.max_detections == 0 {
            return Err("detector.max_detections must be positive".into());
        }
        Ok(())
    }
}

/// The low-rate panorama thumbnail a robot sends the site server
/// (`[panorama_thumbnail]`, on `sitetrack/{site}/robot/{robot}/panorama`): the scaled
/// panorama as JPEG with the detector's boxes, so a supervisor sees what the robot sees.
/// Off by default: the images show people (see the README).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ThumbnailConfig {
    /// Send thumbnails (needs a camera: `[ros] image_topic`, or the simulator's rendered one).
    pub enabled: bool,
    /// At most one thumbnail per this many ms of image stamps.
    pub period_ms: u64,
    /// Width of the thumbnail, pixels (the height keeps the panorama's aspect).
    pub width_px: u32,
    /// JPEG quality, 1..=100.
    pub jpeg_quality: u8,
}

impl Default for ThumbnailConfig {
    fn default() -> Self {
        Self { enabled: false, period_ms: 2000, width_px: 480, jpeg_quality: 70 }
    }
}

impl ThumbnailConfig {
    /// Rejects values that cannot work.
    pub fn validate(&self) -> Result<(), String> {
        if self.period_ms < 100 || !(16..=4096).contains(&self.width_px) || !(1..=100).contains(&self.jpeg_quality) {
            return Err("panorama_thumbnail: period_ms >= 100, width_px 16..=4096, jpeg_quality 1..=100".into());
        }
        Ok(())
    }
}

/// One thumbnail made: the image's stamp, the JPEG and its size, the boxes scaled to it.
#[derive(Debug, Clone, PartialEq)]
pub struct Thumbnail {
    /// The image's stamp, ns.
    pub stamp_ns: i64,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// The JPEG.
    pub jpeg: Vec<u8>,
    /// The boxes, in the thumbnail's pixels.
    pub boxes: Vec<BoundingBox>,
}

/// Where thumbnails go (the publisher's queue); called from the camera's thread.
pub type ThumbnailSink = Box<dyn FnMut(Thumbnail) + Send>;

/// Makes a thumbnail of a panorama every `period_ms` of stamps and hands it on.
pub struct ThumbnailTap {
    config: ThumbnailConfig,
    last_ns: Option<i64>,
    #[cfg_attr(not(feature = "camera"), allow(dead_code))] // no panorama without the camera
    sink: ThumbnailSink,
}

impl std::fmt::Debug for ThumbnailTap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ThumbnailTap").field("config", &self.config).field("last_ns", &self.last_ns).finish_non_exhaustive()
    }
}

impl ThumbnailTap {
    /// A tap sending to `sink` as `config` says.
    pub fn new(config: ThumbnailConfig, sink: ThumbnailSink) -> Self {
        Self { config, last_ns: None, sink }
    }

    /// Offers the panorama of `stamp_ns` (packed RGB, `width x height`) and its boxes; a
    /// thumbnail is made when the period has passed since the last one.
    #[cfg(feature = "camera")]
    pub fn offer(&mut self, stamp_ns: i64, panorama: &[u8], width: usize, height: usize, boxes: &[BoundingBox]) {
        let period_ns = i64::try_from(self.config.period_ms).unwrap_or(i64::MAX).saturating_mul(1_000_000);
        if self.last_ns.is_some_and(|last| stamp_ns >= last && stamp_ns - last < period_ns) {
            return;
        }
        match stage::thumbnail(stamp_ns, panorama, width, height, boxes, &self.config) {
            Ok(t) => {
                self.last_ns = Some(stamp_ns);
                (self.sink)(t);
            }
            Err(e) => tracing::warn!("panorama thumbnail not made: {e}"),
        }
    }
}

/// Which message the image topic carries when the source does not say (live topics).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ImageType {
    /// `CompressedImage` when the topic ends in `/compressed` (image_transport's
    /// naming), else `Image`.
    #[default]
    Auto,
    /// `sensor_msgs/msg/Image` (rgb8, bgr8 or mono8).
    Raw,
    /// `sensor_msgs/msg/CompressedImage` (JPEG or PNG).
    Compressed,
}

/// The message types of the image topic, as bags name them.
pub const IMAGE: &str = "sensor_msgs/msg/Image";
/// See [`IMAGE`].
pub const COMPRESSED_IMAGE: &str = "sensor_msgs/msg/CompressedImage";

/// A person detector on packed RGB panoramas.
pub trait Detector: Send {
    /// The boxes on one panorama (of the size the detector was made for).
    fn detect(&mut self, panorama: &[u8]) -> Result<Vec<BoundingBox>, String>;
}

/// Image messages to panorama boxes: the [`CameraStage`] (feature `camera`), or any
/// other image path a robot brings.
pub trait ImageStage: Send + std::fmt::Debug {
    /// The image message's stamp and the boxes found on it; `schema` is the message type
    /// when the source names it.
    fn process(&mut self, schema: Option<&str>, payload: &[u8]) -> Result<(i64, Vec<BoundingBox>), CameraError>;
}

/// Why an image gave no boxes.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// The message could not be read as an image of the calibration's size.
    #[error("image: {0}")]
    Image(String),
    /// The detector failed on a good panorama.
    #[error("detector: {0}")]
    Detector(String),
}

/// What the camera path did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct CameraCounters {
    /// Image messages taken in.
    pub images: u64,
    /// Images the detector ran on.
    pub detected: u64,
    /// Images not readable (bad CDR, encoding, JPEG, or not the calibration's size).
    pub images_bad: u64,
    /// Images replaced by a newer one while the detector was busy (live).
    pub images_skipped: u64,
    /// Detector failures.
    pub detector_errors: u64,
}

#[cfg(feature = "camera")]
pub use stage::{CameraStage, load_camera_info, thumbnail};

struct Slot {
    pending: Option<(Option<String>, Vec<u8>)>,
    closed: bool,
}

struct Shared {
    slot: Mutex<Slot>,
    wake: Condvar,
    images: AtomicU64,
    skipped: AtomicU64,
    busy_ns: AtomicU64,
}

impl Shared {
    fn submit(&self, schema: Option<String>, payload: Vec<u8>) {
        self.images.fetch_add(1, Ordering::Relaxed);
        let mut slot = self.slot.lock().unwrap_or_else(|p| p.into_inner());
        if slot.pending.replace((schema, payload)).is_some() {
            self.skipped.fetch_add(1, Ordering::Relaxed);
        }
        drop(slot);
        self.wake.notify_one();
    }
}

/// An [`ImageStage`] (the [`CameraStage`]) in its own thread: [`submit`](Self::submit) never blocks on
/// the detector; each result goes to the callback in stamp order.
pub struct CameraWorker {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for CameraWorker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CameraWorker").field("images", &self.shared.images).field("skipped", &self.shared.skipped).finish_non_exhaustive()
    }
}

impl CameraWorker {
    /// Starts the thread; `on_result` gets every image's boxes (or why there are none).
    pub fn spawn(
        mut stage: Box<dyn ImageStage>,
        mut on_result: impl FnMut(Result<(i64, Vec<BoundingBox>), CameraError>) + Send + 'static,
    ) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot { pending: None, closed: false }),
            wake: Condvar::new(),
            images: AtomicU64::new(0),
            skipped: AtomicU64::new(0),
            busy_ns: AtomicU64::new(0),
        });
        let s = shared.clone();
        let thread = std::thread::Builder::new().name("camera".into()).spawn(move || {
            loop {
                let job = {
                    let mut slot = s.slot.lock().unwrap_or_else(|p| p.into_inner());
                    loop {
                        if let Some(job) = slot.pending.take() {
                            break Some(job);
                        }
                        if slot.closed {
                            break None;
                        }
                        slot = s.wake.wait(slot).unwrap_or_else(|p| p.into_inner());
                    }
                };
                let Some((schema, payload)) = job else { return };
                let started = Instant::now();
                let result = stage.process(schema.as_deref(), &payload);
                s.busy_ns.fetch_add(started.elapsed().as_nanos() as u64, Ordering::Relaxed);
                on_result(result);
            }
        })?;
        Ok(Self { shared, thread: Some(thread) })
    }

    /// Hands an image message to the detector; one still waiting is replaced (and
    /// counted as skipped), so the detector always works on the newest image.
    pub fn submit(&self, schema: Option<String>, payload: Vec<u8>) {
        self.shared.submit(schema, payload);
    }

    /// A handle the Zenoh callback can submit through.
    pub fn submitter(&self) -> Submitter {
        Submitter(self.shared.clone())
    }

    /// Images submitted, images replaced before the detector saw them, and the
    /// thread's busy time in ms.
    pub fn counts(&self) -> (u64, u64, u64) {
        let s = &self.shared;
        (s.images.load(Ordering::Relaxed), s.skipped.load(Ordering::Relaxed), s.busy_ns.load(Ordering::Relaxed) / 1_000_000)
    }
}

/// Submits images to a [`CameraWorker`] from another thread.
#[derive(Clone)]
pub struct Submitter(Arc<Shared>);

impl std::fmt::Debug for Submitter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Submitter")
    }
}

impl Submitter {
    /// As [`CameraWorker::submit`].
    pub fn submit(&self, schema: Option<String>, payload: Vec<u8>) {
        self.0.submit(schema, payload);
    }
}

impl Drop for CameraWorker {
    /// Stops the thread after the image it is on (a waiting one is dropped).
    fn drop(&mut self) {
        {
            let mut slot = self.shared.slot.lock().unwrap_or_else(|p| p.into_inner());
            slot.closed = true;
            slot.pending = None;
        }
        self.shared.wake.notify_one();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The camera stage `config` asks for: none without `[ros] image_topic`; else the
/// calibration of `pipeline.camera.camera_info` and the model of `detector.model`,
/// sending thumbnails to `thumbnails` when given.
#[cfg(feature = "camera")]
pub fn camera_stage(config: &crate::AgentConfig, thumbnails: Option<ThumbnailTap>) -> Result<Option<Box<dyn ImageStage>>, String> {
    if config.ros.image_topic.is_empty() {
        return Ok(None);
    }
    let info = config.pipeline.camera.camera_info.as_ref().ok_or("ros.image_topic needs pipeline.camera.camera_info")?;
    let model = load_camera_info(info)?;
    let camera = &config.pipeline.camera;
    let (w, h) = (camera.panorama_width_px.round() as usize, camera.panorama_height_px.round() as usize);
    let detector = detector(&config.detector, w, h)?;
    let mut stage = CameraStage::new(&model, camera, detector, config.ros.image_type, &config.ros.image_topic);
    stage.thumbnails = thumbnails;
    Ok(Some(Box::new(stage)))
}

#[cfg(feature = "onnx")]
fn detector(config: &DetectorConfig, width: usize, height: usize) -> Result<Box<dyn Detector>, String> {
    let path = config.model.as_ref().ok_or("ros.image_topic needs detector.model")?;
    Ok(Box::new(crate::detector::OnnxDetector::load(path, config, width, height).map_err(|e| e.to_string())?))
}

#[cfg(all(feature = "camera", not(feature = "onnx")))]
fn detector(_: &DetectorConfig, _: usize, _: usize) -> Result<Box<dyn Detector>, String> {
    Err("ros.image_topic needs the ONNX detector: this robot-agent was built without the `onnx` feature".into())
}

/// Without the `camera` feature there is no camera stage.
#[cfg(not(feature = "camera"))]
pub fn camera_stage(config: &crate::AgentConfig, _: Option<ThumbnailTap>) -> Result<Option<Box<dyn ImageStage>>, String> {
    if config.ros.image_topic.is_empty() {
        Ok(None)
    } else {
        Err("ros.image_topic needs the camera path: this robot-agent was built without the `camera` feature".into())
    }
}

#[cfg(feature = "camera")]
mod stage {
    use sitetrack_perception::{BoundingBox, CameraConfig, FisheyeModel, Panorama, PanoramaRemap};
    use sitetrack_ros::{CompressedImage, Image};

    use super::{COMPRESSED_IMAGE, CameraError, Detector, IMAGE, ImageType};

    /// The thumbnail of a packed RGB panorama: scaled to `config.width_px` (triangle
    /// filter), JPEG at `config.jpeg_quality`, the boxes scaled with it.
    pub fn thumbnail(
        stamp_ns: i64,
        panorama: &[u8],
        width: usize,
        height: usize,
        boxes: &[BoundingBox],
        config: &super::ThumbnailConfig,
    ) -> Result<super::Thumbnail, String> {
        let (w, h) = (u32::try_from(width).map_err(|e| e.to_string())?, u32::try_from(height).map_err(|e| e.to_string())?);
        let img = image::RgbImage::from_raw(w, h, panorama.to_vec()).ok_or("the panorama's buffer is not its size")?;
        let scale = f64::from(config.width_px) / f64::from(w.max(1));
        let th = ((f64::from(h) * scale).round() as u32).max(1);
        let small = image::imageops::resize(&img, config.width_px, th, image::imageops::FilterType::Triangle);
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, config.jpeg_quality)
            .encode_image(&small)
            .map_err(|e| e.to_string())?;
        let (sx, sy) = (scale, f64::from(th) / f64::from(h.max(1)));
        let boxes = boxes
            .iter()
            .map(|b| BoundingBox { u_min: b.u_min * sx, u_max: b.u_max * sx, rows: b.rows.map(|[t, bottom]| [t * sy, bottom * sy]), ..*b })
            .collect();
        Ok(super::Thumbnail { stamp_ns, width: config.width_px, height: th, jpeg, boxes })
    }

    /// The fisheye model of a ROS `camera_info` YAML file.
    pub fn load_camera_info(path: &std::path::Path) -> Result<FisheyeModel, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        let info: sitetrack_perception::CameraInfo =
            serde_yaml::from_str(&text).map_err(|e| format!("{}: not a camera_info YAML: {e}", path.display()))?;
        FisheyeModel::from_camera_info(&info).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Image message -> RGB -> panorama -> boxes, with its buffers kept between images.
    pub struct CameraStage {
        size: (u32, u32),
        remap: PanoramaRemap,
        detector: Box<dyn Detector>,
        image_type: ImageType,
        topic_compressed: bool,
        rgb: Vec<u8>,
        panorama: Vec<u8>,
        /// Thumbnails of the panoramas, at a low rate.
        pub(super) thumbnails: Option<super::ThumbnailTap>,
    }

    impl std::fmt::Debug for CameraStage {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.debug_struct("CameraStage").field("size", &self.size).field("image_type", &self.image_type).finish_non_exhaustive()
        }
    }

    impl CameraStage {
        /// The stage of a calibration and `[pipeline.camera]`'s panorama, for images of
        /// `topic` (whose name decides [`ImageType::Auto`]).
        pub fn new(model: &FisheyeModel, camera: &CameraConfig, detector: Box<dyn Detector>, image_type: ImageType, topic: &str) -> Self {
            let remap = PanoramaRemap::new(model, &Panorama::from_config(camera));
            let panorama = vec![0; remap.width * remap.height * 3];
            Self {
                size: (model.width, model.height),
                remap,
                detector,
                image_type,
                topic_compressed: topic.ends_with("/compressed"),
                rgb: Vec::new(),
                panorama,
                thumbnails: None,
            }
        }

        /// The panorama's width and height, pixels.
        pub fn panorama_size(&self) -> (usize, usize) {
            (self.remap.width, self.remap.height)
        }

        /// The last panorama made (packed RGB).
        pub fn panorama(&self) -> &[u8] {
            &self.panorama
        }

        /// The image message's stamp and its panorama, made in this stage's buffer.
        pub fn make_panorama(&mut self, schema: Option<&str>, payload: &[u8]) -> Result<i64, CameraError> {
            let bad = |e: String| CameraError::Image(e);
            let compressed = match (schema, self.image_type) {
                (Some(IMAGE), _) => false,
                (Some(COMPRESSED_IMAGE), _) => true,
                (Some(other), _) => return Err(bad(format!("carries {other}, expected {IMAGE} or {COMPRESSED_IMAGE}"))),
                (None, ImageType::Raw) => false,
                (None, ImageType::Compressed) => true,
                (None, ImageType::Auto) => self.topic_compressed,
            };
            let (stamp, (w, h)) = if compressed {
                let c = CompressedImage::decode(payload).map_err(|e| bad(e.to_string()))?;
                let jpeg = |e: String| bad(format!("compressed image ({:?}): {e}", c.format));
                let mut reader =
                    image::io::Reader::new(std::io::Cursor::new(c.data)).with_guessed_format().map_err(|e| jpeg(e.to_string()))?;
                // Nothing larger than the calibration is decoded (a hostile header cannot
                // ask for gigabytes).
                let mut limits = image::io::Limits::default();
                (limits.max_image_width, limits.max_image_height) = (Some(self.size.0), Some(self.size.1));
                reader.limits(limits);
                let decoded = reader.decode().map_err(|e| jpeg(e.to_string()))?.to_rgb8();
                let size = decoded.dimensions();
                self.rgb = decoded.into_raw();
                (c.header.stamp_ns, size)
            } else {
                let i = Image::decode(payload).map_err(|e| bad(e.to_string()))?;
                i.to_rgb8(&mut self.rgb).map_err(|e| bad(e.to_string()))?;
                (i.header.stamp_ns, (i.width, i.height))
            };
            if (w, h) != self.size {
                return Err(bad(format!("the image is {w}x{h}, the calibration's {}x{}", self.size.0, self.size.1)));
            }
            if !self.remap.remap(&self.rgb, 3, &mut self.panorama) {
                return Err(bad("remap buffers do not match".into()));
            }
            Ok(stamp)
        }
    }

    impl super::ImageStage for CameraStage {
        fn process(&mut self, schema: Option<&str>, payload: &[u8]) -> Result<(i64, Vec<BoundingBox>), CameraError> {
            let stamp = self.make_panorama(schema, payload)?;
            let boxes = self.detector.detect(&self.panorama).map_err(CameraError::Detector)?;
            if let Some(tap) = &mut self.thumbnails {
                tap.offer(stamp, &self.panorama, self.remap.width, self.remap.height, &boxes);
            }
            Ok((stamp, boxes))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sitetrack_perception::Label;

    /// Reads a stamp from the payload's 8 bytes, takes `delay`, gives one box.
    #[derive(Debug)]
    struct Slow(std::time::Duration);

    impl ImageStage for Slow {
        fn process(&mut self, _: Option<&str>, payload: &[u8]) -> Result<(i64, Vec<BoundingBox>), CameraError> {
            std::thread::sleep(self.0);
            let stamp = i64::from_le_bytes(payload.try_into().map_err(|_| CameraError::Image("not 8 bytes".into()))?);
            Ok((stamp, vec![BoundingBox { u_min: 1.0, u_max: 2.0, label: Label::Person, score: 0.9, rows: None }]))
        }
    }

    #[test]
    fn a_busy_worker_takes_the_newest_image_and_counts_the_ones_it_skipped() {
        let (tx, rx) = std::sync::mpsc::channel();
        let worker = CameraWorker::spawn(Box::new(Slow(std::time::Duration::from_millis(30))), move |r| {
            let _ = tx.send(r);
        })
        .unwrap();
        let submit = worker.submitter();
        for stamp in 0..20i64 {
            submit.submit(None, stamp.to_le_bytes().to_vec());
        }
        worker.submit(None, vec![1, 2, 3]);
        worker.submit(None, 99i64.to_le_bytes().to_vec());
        let (mut stamps, mut errors) = (Vec::new(), 0u64);
        // Bounded: the newest image is always detected; 10 s is only a hang guard.
        while stamps.last() != Some(&99) {
            match rx.recv_timeout(std::time::Duration::from_secs(10)).expect("the newest image is detected") {
                Ok((stamp, boxes)) => {
                    assert_eq!(boxes.len(), 1);
                    stamps.push(stamp);
                }
                Err(CameraError::Image(_)) => errors += 1,
                Err(e) => panic!("{e}"),
            }
        }
        let (images, skipped, _) = worker.counts();
        assert_eq!(images, 22);
        assert_eq!(skipped + stamps.len() as u64 + errors, 22, "every image is detected, refused or counted as skipped: {stamps:?}");
        assert!(skipped > 0, "the detector was busy");
        assert!(stamps.windows(2).all(|w| w[0] < w[1]), "results in stamp order: {stamps:?}");
        drop(worker);
    }
}

#[cfg(all(test, feature = "camera"))]
#[allow(clippy::unwrap_used)]
mod stage_tests {
    use super::*;
    use sitetrack_perception::{CameraConfig, FisheyeModel, Label};
    use sitetrack_ros::{CompressedImage, Endianness, Header, Image};

    /// One box per panorama, wherever it is.
    #[derive(Debug)]
    struct OneBox;

    impl Detector for OneBox {
        fn detect(&mut self, panorama: &[u8]) -> Result<Vec<BoundingBox>, String> {
            assert_eq!(panorama.len(), 1920 * 640 * 3);
            Ok(vec![BoundingBox { u_min: 1.0, u_max: 2.0, label: Label::Person, score: 0.9, rows: None }])
        }
    }

    fn stage(topic: &str) -> CameraStage {
        let model = FisheyeModel { width: 64, height: 48, fx: 15.0, fy: 15.0, cx: 31.5, cy: 23.5, skew: 0.0, k: [0.0; 4] };
        CameraStage::new(&model, &CameraConfig::default(), Box::new(OneBox), ImageType::Auto, topic)
    }

    fn jpeg(w: u32, h: u32) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        image::RgbImage::from_pixel(w, h, image::Rgb([200, 100, 50])).write_to(&mut out, image::ImageOutputFormat::Jpeg(80)).unwrap();
        out.into_inner()
    }

    #[test]
    fn images_of_every_kind_make_boxes_and_bad_ones_are_refused_before_decoding() {
        let header = Header { stamp_ns: 42, frame_id: "fisheye".into() };
        let data = jpeg(64, 48);
        let compressed = CompressedImage { header: header.clone(), format: "jpeg".into(), data: &data }.encode(Endianness::Little);
        // By the schema a bag names, or by the topic's name live.
        let mut s = stage("/fisheye/image_raw/compressed");
        assert_eq!(s.process(Some(COMPRESSED_IMAGE), &compressed).unwrap().0, 42);
        assert_eq!(s.process(None, &compressed).unwrap().1.len(), 1);
        let pixels = vec![7u8; 64 * 48 * 3];
        let raw = Image { header, height: 48, width: 64, encoding: "rgb8".into(), is_bigendian: false, step: 64 * 3, data: &pixels }
            .encode(Endianness::Little);
        assert_eq!(stage("/fisheye/image_raw").process(None, &raw).unwrap().0, 42);
        assert!(s.process(Some(IMAGE), &raw).is_ok(), "the bag's schema wins over the topic's name");
        // A JPEG larger than the calibration is refused by its header, one of another
        // size too, and garbage, and another message type.
        let big = jpeg(640, 480);
        let big = CompressedImage { header: Header::default(), format: "jpeg".into(), data: &big }.encode(Endianness::Little);
        for bad in [&big, &raw[..20].to_vec(), &b"\x00\x01\x00\x00junk".to_vec()] {
            assert!(matches!(s.process(Some(COMPRESSED_IMAGE), bad), Err(CameraError::Image(_))));
        }
        let small = jpeg(32, 24);
        let small = CompressedImage { header: Header::default(), format: "jpeg".into(), data: &small }.encode(Endianness::Little);
        assert!(matches!(s.process(None, &small), Err(CameraError::Image(e)) if e.contains("calibration")));
        assert!(matches!(s.process(Some("sensor_msgs/msg/Imu"), &raw), Err(CameraError::Image(e)) if e.contains("Imu")));
    }
}
