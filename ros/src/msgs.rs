//! The ROS 2 messages sitetrack takes, decoded from (and encoded to) CDR: Humble
//! layouts of `std_msgs/Header`, `geometry_msgs/PoseStamped`, `nav_msgs/Odometry`,
//! `sensor_msgs/PointCloud2`, `vision_msgs/Detection2DArray`, `sensor_msgs/Image` and
//! `sensor_msgs/CompressedImage`.

use crate::cdr::{CdrError, CdrReader, CdrWriter, Endianness};

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Header {
    /// `stamp` as nanoseconds since the UNIX epoch.
    pub stamp_ns: i64,
    /// The coordinate frame of the data.
    pub frame_id: String,
}

impl Header {
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let sec = r.i32("header.stamp.sec")?;
        let nanosec = r.u32("header.stamp.nanosec")?;
        if nanosec >= 1_000_000_000 {
            return Err(CdrError::Invalid(format!("header.stamp.nanosec is {nanosec}, not below 1e9")));
        }
        let frame_id = r.string("header.frame_id")?;
        Ok(Self { stamp_ns: i64::from(sec) * 1_000_000_000 + i64::from(nanosec), frame_id })
    }

    pub(crate) fn write(&self, w: &mut CdrWriter) {
        w.i32(self.stamp_ns.div_euclid(1_000_000_000) as i32).u32(self.stamp_ns.rem_euclid(1_000_000_000) as u32);
        w.string(&self.frame_id);
    }
}

/// `geometry_msgs/msg/Pose`: position and orientation quaternion `(x, y, z, w)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Position, metres.
    pub position: [f64; 3],
    /// Orientation as a unit quaternion `[x, y, z, w]`.
    pub orientation_xyzw: [f64; 4],
}

impl Default for Pose {
    fn default() -> Self {
        Self { position: [0.0; 3], orientation_xyzw: [0.0, 0.0, 0.0, 1.0] }
    }
}

impl Pose {
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self { position: r.f64_array("pose.position")?, orientation_xyzw: r.f64_array("pose.orientation")? })
    }

    pub(crate) fn write(&self, w: &mut CdrWriter) {
        for v in self.position.iter().chain(&self.orientation_xyzw) {
            w.f64(*v);
        }
    }

    /// Finite, with a quaternion that can be normalised.
    pub fn is_valid(&self) -> bool {
        let n2: f64 = self.orientation_xyzw.iter().map(|v| v * v).sum();
        self.position.iter().chain(&self.orientation_xyzw).all(|v| v.is_finite()) && n2 > 1e-12
    }
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PoseStamped {
    /// Stamp and frame (the map).
    pub header: Header,
    /// The pose in the header's frame.
    pub pose: Pose,
}

impl PoseStamped {
    /// Decodes a CDR payload (with its encapsulation header).
    pub fn decode(payload: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        Ok(Self { header: Header::read(&mut r)?, pose: Pose::read(&mut r)? })
    }

    /// Encodes with the encapsulation header of `endian`.
    pub fn encode(&self, endian: Endianness) -> Vec<u8> {
        let mut w = CdrWriter::new(endian);
        self.header.write(&mut w);
        self.pose.write(&mut w);
        w.finish()
    }
}

/// `nav_msgs/msg/Odometry`: the pose of `child_frame_id` in `header.frame_id`.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    /// Stamp and frame (the map).
    pub header: Header,
    /// The frame the pose is of.
    pub child_frame_id: String,
    /// The child frame's pose in the header's frame.
    pub pose: Pose,
    /// Row-major 6x6 covariance of the pose.
    pub pose_covariance: [f64; 36],
    /// Linear velocity, m/s.
    pub twist_linear: [f64; 3],
    /// Angular velocity, rad/s.
    pub twist_angular: [f64; 3],
    /// Row-major 6x6 covariance of the twist.
    pub twist_covariance: [f64; 36],
}

impl Default for Odometry {
    fn default() -> Self {
        Self {
            header: Header::default(),
            child_frame_id: String::new(),
            pose: Pose::default(),
            pose_covariance: [0.0; 36],
            twist_linear: [0.0; 3],
            twist_angular: [0.0; 3],
            twist_covariance: [0.0; 36],
        }
    }
}

impl Odometry {
    /// Decodes a CDR payload (with its encapsulation header).
    pub fn decode(payload: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        Ok(Self {
            header: Header::read(&mut r)?,
            child_frame_id: r.string("child_frame_id")?,
            pose: Pose::read(&mut r)?,
            pose_covariance: r.f64_array("pose.covariance")?,
            twist_linear: r.f64_array("twist.linear")?,
            twist_angular: r.f64_array("twist.angular")?,
            twist_covariance: r.f64_array("twist.covariance")?,
        })
    }

    /// Encodes with the encapsulation header of `endian`.
    pub fn encode(&self, endian: Endianness) -> Vec<u8> {
        let mut w = CdrWriter::new(endian);
        self.header.write(&mut w);
        w.string(&self.child_frame_id);
        self.pose.write(&mut w);
        for v in self.pose_covariance.iter().chain(&self.twist_linear).chain(&self.twist_angular).chain(&self.twist_covariance) {
            w.f64(*v);
        }
        w.finish()
    }
}

/// `sensor_msgs/msg/PointField` datatypes.
pub mod datatype {
    /// `sensor_msgs/PointField` INT8.
    pub const INT8: u8 = 1;
    /// UINT8.
    pub const UINT8: u8 = 2;
    /// INT16.
    pub const INT16: u8 = 3;
    /// UINT16.
    pub const UINT16: u8 = 4;
    /// INT32.
    pub const INT32: u8 = 5;
    /// UINT32.
    pub const UINT32: u8 = 6;
    /// FLOAT32.
    pub const FLOAT32: u8 = 7;
    /// FLOAT64.
    pub const FLOAT64: u8 = 8;

    /// Bytes of one element of a datatype, `None` for an unknown one.
    pub fn size(datatype: u8) -> Option<u32> {
        match datatype {
            INT8 | UINT8 => Some(1),
            INT16 | UINT16 => Some(2),
            INT32 | UINT32 | FLOAT32 => Some(4),
            FLOAT64 => Some(8),
            _ => None,
        }
    }
}

/// `sensor_msgs/msg/PointField`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PointField {
    /// Field name, e.g. `x`.
    pub name: String,
    /// Byte offset in a point.
    pub offset: u32,
    /// One of the `datatype` constants.
    pub datatype: u8,
    /// Elements in the field.
    pub count: u32,
}

/// `sensor_msgs/msg/PointCloud2`, its `data` borrowed from the payload.
#[derive(Debug, Clone, PartialEq)]
pub struct PointCloud2<'a> {
    /// Stamp and frame.
    pub header: Header,
    /// Rows (1 for an unorganised cloud).
    pub height: u32,
    /// Points per row.
    pub width: u32,
    /// The fields of a point.
    pub fields: Vec<PointField>,
    /// Byte order of the data.
    pub is_bigendian: bool,
    /// Bytes per point.
    pub point_step: u32,
    /// Bytes per row.
    pub row_step: u32,
    /// The points' bytes, borrowed from the payload.
    pub data: &'a [u8],
    /// No invalid (NaN) point.
    pub is_dense: bool,
}

/// Why a PointCloud2's points cannot be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CloudError {
    /// The payload is not CDR of a PointCloud2.
    #[error(transparent)]
    Cdr(#[from] CdrError),
    /// No field of this name.
    #[error("the cloud has no `{0}` field")]
    NoField(&'static str),
    /// A coordinate field of a type that is not a number.
    #[error("field `{name}` has datatype {datatype}; x, y and z must be FLOAT32 (7) or FLOAT64 (8)")]
    FieldType {
        /// The field.
        name: &'static str,
        /// Its type.
        datatype: u8,
    },
    /// A field that does not fit in a point.
    #[error("field `{name}` at offset {offset} ({size} bytes) does not fit in point_step {point_step}")]
    FieldOutsidePoint {
        /// The field.
        name: &'static str,
        /// Its offset.
        offset: u32,
        /// Its size in bytes.
        size: u32,
        /// Bytes per point.
        point_step: u32,
    },
    /// Rows shorter than their points.
    #[error("row_step {row_step} is smaller than width {width} x point_step {point_step}")]
    RowStep {
        /// Bytes per row.
        row_step: u32,
        /// Points per row.
        width: u32,
        /// Bytes per point.
        point_step: u32,
    },
    /// Fewer data bytes than the rows need.
    #[error("data has {len} bytes; height {height} x row_step {row_step} needs {need}")]
    DataLength {
        /// Bytes of data.
        len: usize,
        /// Bytes the rows need.
        need: u64,
        /// Rows.
        height: u32,
        /// Bytes per row.
        row_step: u32,
    },
}

/// Where x, y and z sit in a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Coord {
    offset: usize,
    float64: bool,
}

impl<'a> PointCloud2<'a> {
    /// Decodes a CDR payload (with its encapsulation header), borrowing the point data.
    pub fn decode(payload: &'a [u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        let header = Header::read(&mut r)?;
        let height = r.u32("height")?;
        let width = r.u32("width")?;
        // A field takes at least 13 bytes (empty name, offset, datatype, count).
        let n = r.seq_len("fields", 13)?;
        let mut fields = Vec::with_capacity(n);
        for _ in 0..n {
            fields.push(PointField {
                name: r.string("fields.name")?,
                offset: r.u32("fields.offset")?,
                datatype: r.u8("fields.datatype")?,
                count: r.u32("fields.count")?,
            });
        }
        let is_bigendian = r.bool("is_bigendian")?;
        let point_step = r.u32("point_step")?;
        let row_step = r.u32("row_step")?;
        let len = r.seq_len("data", 1)?;
        let data = r.bytes("data", len)?;
        let is_dense = r.bool("is_dense")?;
        Ok(Self { header, height, width, fields, is_bigendian, point_step, row_step, data, is_dense })
    }

    /// Encodes with the encapsulation header of `endian`.
    pub fn encode(&self, endian: Endianness) -> Vec<u8> {
        let mut w = CdrWriter::new(endian);
        self.header.write(&mut w);
        w.u32(self.height).u32(self.width).u32(self.fields.len() as u32);
        for f in &self.fields {
            w.string(&f.name).u32(f.offset).u8(f.datatype).u32(f.count);
        }
        w.bool(self.is_bigendian).u32(self.point_step).u32(self.row_step).u32(self.data.len() as u32).bytes(self.data);
        w.bool(self.is_dense);
        w.finish()
    }

    /// Number of points (`width x height`).
    pub fn len(&self) -> u64 {
        u64::from(self.width) * u64::from(self.height)
    }

    /// The cloud has no point.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn coord(&self, name: &'static str) -> Result<Coord, CloudError> {
        let f = self.fields.iter().find(|f| f.name == name).ok_or(CloudError::NoField(name))?;
        let size = match f.datatype {
            datatype::FLOAT32 => 4,
            datatype::FLOAT64 => 8,
            d => return Err(CloudError::FieldType { name, datatype: d }),
        };
        if f.count == 0 || u64::from(f.offset) + size > u64::from(self.point_step) {
            return Err(CloudError::FieldOutsidePoint { name, offset: f.offset, size: size as u32, point_step: self.point_step });
        }
        Ok(Coord { offset: f.offset as usize, float64: size == 8 })
    }

    /// Appends every point's `(x, y, z)` to `out` as `f32` (NaN and infinite points
    /// included: a cloud that is not dense marks missing returns so) and returns how
    /// many of them are not finite. The layout (field offsets and types, `point_step`,
    /// `row_step`, the data's byte order) comes from the message.
    pub fn read_xyz(&self, out: &mut Vec<[f32; 3]>) -> Result<usize, CloudError> {
        let [x, y, z] = [self.coord("x")?, self.coord("y")?, self.coord("z")?];
        if u64::from(self.row_step) < u64::from(self.width) * u64::from(self.point_step) {
            return Err(CloudError::RowStep { row_step: self.row_step, width: self.width, point_step: self.point_step });
        }
        let need = u64::from(self.height) * u64::from(self.row_step);
        if (self.data.len() as u64) < need {
            return Err(CloudError::DataLength { len: self.data.len(), need, height: self.height, row_step: self.row_step });
        }
        if self.is_empty() {
            // Rows of no points (or no rows): nothing to read, however many are declared.
            return Ok(0);
        }
        let big = self.is_bigendian;
        // Offsets were checked against point_step above, so the slices are in range.
        let read = |p: &[u8], c: Coord| -> f32 {
            let o = c.offset;
            if c.float64 {
                let b: [u8; 8] = p[o..o + 8].try_into().unwrap_or([0; 8]);
                (if big { f64::from_be_bytes(b) } else { f64::from_le_bytes(b) }) as f32
            } else {
                let b: [u8; 4] = p[o..o + 4].try_into().unwrap_or([0; 4]);
                if big { f32::from_be_bytes(b) } else { f32::from_le_bytes(b) }
            }
        };
        let (step, row_step) = (self.point_step as usize, self.row_step as usize);
        out.reserve(self.len() as usize);
        let mut non_finite = 0;
        for row in 0..self.height as usize {
            let row_data = &self.data[row * row_step..row * row_step + self.width as usize * step];
            for p in row_data.chunks_exact(step.max(1)).take(self.width as usize) {
                let v = [read(p, x), read(p, y), read(p, z)];
                non_finite += usize::from(!v.iter().all(|c| c.is_finite()));
                out.push(v);
            }
        }
        Ok(non_finite)
    }
}

/// One hypothesis of a detection: `vision_msgs/msg/ObjectHypothesisWithPose`.
#[derive(Debug, Clone, PartialEq)]
pub struct Hypothesis {
    /// The detector's class id (a name or a number).
    pub class_id: String,
    /// Its score.
    pub score: f64,
    /// Pose of the object (unused for 2D boxes).
    pub pose: Pose,
    /// Row-major 6x6 covariance of the pose.
    pub covariance: [f64; 36],
}

impl Hypothesis {
    /// Writes `results` as a CDR sequence of `ObjectHypothesisWithPose`.
    pub(crate) fn write_all(results: &[Hypothesis], w: &mut CdrWriter) {
        w.u32(results.len() as u32);
        for h in results {
            w.string(&h.class_id).f64(h.score);
            h.pose.write(w);
            for v in &h.covariance {
                w.f64(*v);
            }
        }
    }
}

/// `vision_msgs/msg/Detection2D` (Humble, vision_msgs 4): a box given by its centre and
/// size in image pixels, with the class hypotheses.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection2D {
    /// Stamp and frame.
    pub header: Header,
    /// Class hypotheses, any order.
    pub results: Vec<Hypothesis>,
    /// `bbox.center.position` (x, y), pixels.
    pub center: [f64; 2],
    /// `bbox.center.theta`, radians.
    pub theta: f64,
    /// `bbox.size_x`, `bbox.size_y`, pixels.
    pub size: [f64; 2],
    /// The detection's id.
    pub id: String,
}

impl Detection2D {
    /// The hypothesis with the highest score.
    pub fn best(&self) -> Option<&Hypothesis> {
        self.results.iter().max_by(|a, b| a.score.total_cmp(&b.score))
    }
}

/// `vision_msgs/msg/Detection2DArray`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Detection2DArray {
    /// Stamp and frame of the image.
    pub header: Header,
    /// The detections.
    pub detections: Vec<Detection2D>,
}

impl Detection2DArray {
    /// Decodes a CDR payload (with its encapsulation header).
    pub fn decode(payload: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        let header = Header::read(&mut r)?;
        // A detection takes at least 60 bytes; a hypothesis at least 356.
        let n = r.seq_len("detections", 60)?;
        let mut detections = Vec::with_capacity(n);
        for _ in 0..n {
            let header = Header::read(&mut r)?;
            let m = r.seq_len("detections.results", 356)?;
            let mut results = Vec::with_capacity(m);
            for _ in 0..m {
                results.push(Hypothesis {
                    class_id: r.string("results.hypothesis.class_id")?,
                    score: r.f64("results.hypothesis.score")?,
                    pose: Pose::read(&mut r)?,
                    covariance: r.f64_array("results.pose.covariance")?,
                });
            }
            let [cx, cy, theta, sx, sy] = r.f64_array("bbox")?;
            let id = r.string("detections.id")?;
            detections.push(Detection2D { header, results, center: [cx, cy], theta, size: [sx, sy], id });
        }
        Ok(Self { header, detections })
    }

    /// Encodes with the encapsulation header of `endian`.
    pub fn encode(&self, endian: Endianness) -> Vec<u8> {
        let mut w = CdrWriter::new(endian);
        self.header.write(&mut w);
        w.u32(self.detections.len() as u32);
        for d in &self.detections {
            d.header.write(&mut w);
            Hypothesis::write_all(&d.results, &mut w);
            for v in [d.center[0], d.center[1], d.theta, d.size[0], d.size[1]] {
                w.f64(v);
            }
            w.string(&d.id);
        }
        w.finish()
    }
}

/// `sensor_msgs/msg/Image`: raw pixels, borrowed from the payload.
#[derive(Debug, Clone, PartialEq)]
pub struct Image<'a> {
    /// Stamp and frame of the camera.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding (`rgb8`, `bgr8`, `mono8`, ...).
    pub encoding: String,
    /// Byte order of multi-byte pixels.
    pub is_bigendian: bool,
    /// Bytes per row.
    pub step: u32,
    /// The pixels' bytes.
    pub data: &'a [u8],
}

/// Why an image's pixels cannot be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ImageError {
    /// The payload is not CDR of an Image.
    #[error(transparent)]
    Cdr(#[from] CdrError),
    /// An encoding other than `rgb8`, `bgr8` or `mono8`.
    #[error("image encoding {0:?} is not taken; use rgb8, bgr8 or mono8 (or a JPEG CompressedImage)")]
    Encoding(String),
    /// The sizes do not fit the data.
    #[error("image {width}x{height} with step {step} needs {need} bytes, data has {len}")]
    Size {
        /// Columns.
        width: u32,
        /// Rows.
        height: u32,
        /// Bytes per row.
        step: u32,
        /// Bytes the sizes need.
        need: u64,
        /// Bytes there are.
        len: usize,
    },
}

impl<'a> Image<'a> {
    /// Decodes a CDR payload (with its encapsulation header), borrowing the pixels.
    pub fn decode(payload: &'a [u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        let header = Header::read(&mut r)?;
        let height = r.u32("height")?;
        let width = r.u32("width")?;
        let encoding = r.string("encoding")?;
        let is_bigendian = r.u8("is_bigendian")? != 0;
        let step = r.u32("step")?;
        let len = r.seq_len("data", 1)?;
        let data = r.bytes("data", len)?;
        Ok(Self { header, height, width, encoding, is_bigendian, step, data })
    }

    /// Encodes with the encapsulation header of `endian`.
    pub fn encode(&self, endian: Endianness) -> Vec<u8> {
        let mut w = CdrWriter::new(endian);
        self.header.write(&mut w);
        w.u32(self.height).u32(self.width).string(&self.encoding).u8(u8::from(self.is_bigendian)).u32(self.step);
        w.u32(self.data.len() as u32).bytes(self.data);
        w.finish()
    }

    /// Channels of the encoding: 3 for `rgb8` and `bgr8`, 1 for `mono8`.
    pub fn channels(&self) -> Result<usize, ImageError> {
        match self.encoding.as_str() {
            "rgb8" | "bgr8" => Ok(3),
            "mono8" => Ok(1),
            other => Err(ImageError::Encoding(other.to_string())),
        }
    }

    /// The pixels as packed RGB rows (`width * height * 3` bytes) into `out`: BGR is
    /// swapped, grey repeated, row padding dropped.
    pub fn to_rgb8(&self, out: &mut Vec<u8>) -> Result<(), ImageError> {
        let channels = self.channels()?;
        let (w, h, step) = (self.width as usize, self.height as usize, self.step as usize);
        out.clear();
        if w == 0 || h == 0 {
            // No pixel (and no row loop: a zero-width image may claim 4 billion rows).
            return Ok(());
        }
        let need = (h as u64 - 1) * step as u64 + (w * channels) as u64;
        if step < w * channels || need > self.data.len() as u64 {
            return Err(ImageError::Size { width: self.width, height: self.height, step: self.step, need, len: self.data.len() });
        }
        out.reserve(w * h * 3);
        for row in 0..h {
            let px = &self.data[row * step..row * step + w * channels];
            match self.encoding.as_str() {
                "rgb8" => out.extend_from_slice(px),
                "bgr8" => px.chunks_exact(3).for_each(|p| out.extend_from_slice(&[p[2], p[1], p[0]])),
                _ => px.iter().for_each(|&g| out.extend_from_slice(&[g, g, g])),
            }
        }
        Ok(())
    }
}

/// `sensor_msgs/msg/CompressedImage`: an encoded image (`format` names it, e.g.
/// `jpeg` or `rgb8; jpeg compressed bgr8`), borrowed from the payload.
#[derive(Debug, Clone, PartialEq)]
pub struct CompressedImage<'a> {
    /// Stamp and frame of the camera.
    pub header: Header,
    /// The encoding as image_transport writes it.
    pub format: String,
    /// The encoded bytes.
    pub data: &'a [u8],
}

impl<'a> CompressedImage<'a> {
    /// Decodes a CDR payload (with its encapsulation header), borrowing the bytes.
    pub fn decode(payload: &'a [u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        let header = Header::read(&mut r)?;
        let format = r.string("format")?;
        let len = r.seq_len("data", 1)?;
        let data = r.bytes("data", len)?;
        Ok(Self { header, format, data })
    }

    /// Encodes with the encapsulation header of `endian`.
    pub fn encode(&self, endian: Endianness) -> Vec<u8> {
        let mut w = CdrWriter::new(endian);
        self.header.write(&mut w);
        w.string(&self.format).u32(self.data.len() as u32).bytes(self.data);
        w.finish()
    }
}
