//! The ROS 2 messages sitetrack publishes (encoders, Humble layouts): tracks as
//! `vision_msgs/Detection3DArray` (vision_msgs 4), the speed limit as
//! `std_msgs/Float32`, the safety state as `diagnostic_msgs/DiagnosticArray`.

use crate::cdr::{CdrWriter, Endianness};
use crate::msgs::{Header, Hypothesis, Pose};

/// `std_msgs/msg/Float32`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Float32 {
    /// The value.
    pub data: f32,
}

impl Float32 {
    /// Encodes with the encapsulation header of `endian`.
    pub fn encode(&self, endian: Endianness) -> Vec<u8> {
        let mut w = CdrWriter::new(endian);
        w.f32(self.data);
        w.finish()
    }
}

/// `diagnostic_msgs/msg/DiagnosticStatus` levels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DiagnosticLevel {
    /// `OK = 0`.
    #[default]
    Ok,
    /// `WARN = 1`.
    Warn,
    /// `ERROR = 2`.
    Error,
    /// `STALE = 3`.
    Stale,
}

impl DiagnosticLevel {
    /// The level's byte.
    pub fn byte(self) -> u8 {
        match self {
            DiagnosticLevel::Ok => 0,
            DiagnosticLevel::Warn => 1,
            DiagnosticLevel::Error => 2,
            DiagnosticLevel::Stale => 3,
        }
    }
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DiagnosticStatus {
    /// The level.
    pub level: DiagnosticLevel,
    /// What is reported on, e.g. `sitetrack: safety`.
    pub name: String,
    /// A human-readable summary.
    pub message: String,
    /// The hardware's id (the robot).
    pub hardware_id: String,
    /// `diagnostic_msgs/KeyValue` pairs.
    pub values: Vec<(String, String)>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DiagnosticArray {
    /// Stamp and frame.
    pub header: Header,
    /// The statuses.
    pub status: Vec<DiagnosticStatus>,
}

impl DiagnosticArray {
    /// Encodes with the encapsulation header of `endian`.
    pub fn encode(&self, endian: Endianness) -> Vec<u8> {
        let mut w = CdrWriter::new(endian);
        self.header.write(&mut w);
        w.u32(self.status.len() as u32);
        for s in &self.status {
            w.u8(s.level.byte()).string(&s.name).string(&s.message).string(&s.hardware_id);
            w.u32(s.values.len() as u32);
            for (k, v) in &s.values {
                w.string(k).string(v);
            }
        }
        w.finish()
    }
}

/// `vision_msgs/msg/Detection3D` (vision_msgs 4): a box given by its centre pose and
/// size, with the class hypotheses.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Detection3D {
    /// Stamp and frame.
    pub header: Header,
    /// Class hypotheses (`pose` carries the position and its covariance).
    pub results: Vec<Hypothesis>,
    /// `bbox.center`.
    pub center: Pose,
    /// `bbox.size` (x, y, z), metres.
    pub size: [f64; 3],
    /// The detection's id (the track id).
    pub id: String,
}

/// `vision_msgs/msg/Detection3DArray`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Detection3DArray {
    /// Stamp and frame.
    pub header: Header,
    /// The detections.
    pub detections: Vec<Detection3D>,
}

impl Detection3DArray {
    /// Encodes with the encapsulation header of `endian`.
    pub fn encode(&self, endian: Endianness) -> Vec<u8> {
        let mut w = CdrWriter::new(endian);
        self.header.write(&mut w);
        w.u32(self.detections.len() as u32);
        for d in &self.detections {
            d.header.write(&mut w);
            Hypothesis::write_all(&d.results, &mut w);
            d.center.write(&mut w);
            for v in d.size {
                w.f64(v);
            }
            w.string(&d.id);
        }
        w.finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cdr::CdrReader;

    #[test]
    fn float32_and_diagnostics_lay_out_as_cdr() {
        let f = Float32 { data: 0.25 }.encode(Endianness::Little);
        assert_eq!(f, [0, 1, 0, 0, 0, 0, 0x80, 0x3e]);
        let d = DiagnosticArray {
            header: Header { stamp_ns: 1_500_000_000, frame_id: "map".into() },
            status: vec![DiagnosticStatus {
                level: DiagnosticLevel::Error,
                name: "sitetrack: safety".into(),
                message: "stop".into(),
                hardware_id: "spot-1".into(),
                values: vec![("speed_limit_mps".into(), "0.000".into())],
            }],
        };
        for endian in [Endianness::Little, Endianness::Big] {
            let bytes = d.encode(endian);
            let mut r = CdrReader::new(&bytes).unwrap();
            assert_eq!((r.i32("sec").unwrap(), r.u32("nsec").unwrap()), (1, 500_000_000));
            assert_eq!(r.string("frame").unwrap(), "map");
            assert_eq!(r.u32("n").unwrap(), 1);
            assert_eq!(r.u8("level").unwrap(), 2);
            assert_eq!(r.string("name").unwrap(), "sitetrack: safety");
            assert_eq!(r.string("message").unwrap(), "stop");
            assert_eq!(r.string("hardware_id").unwrap(), "spot-1");
            assert_eq!(r.u32("values").unwrap(), 1);
            assert_eq!((r.string("k").unwrap(), r.string("v").unwrap()), ("speed_limit_mps".into(), "0.000".into()));
            assert_eq!(r.remaining(), 0);
        }
    }

    #[test]
    fn detection3d_array_lays_out_as_cdr() {
        let h = Header { stamp_ns: 7, frame_id: "map".into() };
        let a = Detection3DArray {
            header: h.clone(),
            detections: vec![Detection3D {
                header: h,
                results: vec![Hypothesis {
                    class_id: "person".into(),
                    score: 0.9,
                    pose: Pose { position: [1.0, 2.0, 0.9], orientation_xyzw: [0.0, 0.0, 0.0, 1.0] },
                    covariance: [0.0; 36],
                }],
                center: Pose { position: [1.0, 2.0, 0.9], orientation_xyzw: [0.0, 0.0, 0.0, 1.0] },
                size: [0.5, 0.5, 1.8],
                id: "12".into(),
            }],
        };
        let bytes = a.encode(Endianness::Little);
        let mut r = CdrReader::new(&bytes).unwrap();
        let _ = (r.i32("sec").unwrap(), r.u32("nsec").unwrap(), r.string("frame").unwrap());
        assert_eq!(r.u32("detections").unwrap(), 1);
        let _ = (r.i32("sec").unwrap(), r.u32("nsec").unwrap(), r.string("frame").unwrap());
        assert_eq!(r.u32("results").unwrap(), 1);
        assert_eq!(r.string("class").unwrap(), "person");
        assert_eq!(r.f64("score").unwrap(), 0.9);
        assert_eq!(r.f64_array::<7>("pose").unwrap(), [1.0, 2.0, 0.9, 0.0, 0.0, 0.0, 1.0]);
        let _ = r.f64_array::<36>("covariance").unwrap();
        assert_eq!(r.f64_array::<7>("center").unwrap(), [1.0, 2.0, 0.9, 0.0, 0.0, 0.0, 1.0]);
        assert_eq!(r.f64_array::<3>("size").unwrap(), [0.5, 0.5, 1.8]);
        assert_eq!(r.string("id").unwrap(), "12");
        assert_eq!(r.remaining(), 0);
    }
}
