//! ROS 2 messages without a ROS installation: the CDR encoding ROS 2 uses on the wire,
//! in bags and through zenoh-bridge-ros2dds, and the message types sitetrack takes
//! (`sensor_msgs/PointCloud2`, `nav_msgs/Odometry`, `geometry_msgs/PoseStamped`,
//! `vision_msgs/Detection2DArray`, `sensor_msgs/Image` and `CompressedImage`), and encoders of what it publishes (`vision_msgs/Detection3DArray`,
//! `std_msgs/Float32`, `diagnostic_msgs/DiagnosticArray`). Decoders borrow from the payload where they can and
//! fail with a typed error naming the field; they never panic on any input (see the
//! fuzz target in `fuzz/`).

pub mod cdr;
pub mod msgs;
pub mod out;

pub use cdr::{CdrError, CdrReader, CdrWriter, Endianness};
pub use msgs::{
    CloudError, CompressedImage, Detection2D, Detection2DArray, Header, Hypothesis, Image, ImageError, Odometry, PointCloud2, PointField,
    Pose, PoseStamped,
};
pub use out::{Detection3D, Detection3DArray, DiagnosticArray, DiagnosticLevel, DiagnosticStatus, Float32};
