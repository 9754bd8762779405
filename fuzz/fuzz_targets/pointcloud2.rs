//! Any bytes as a CDR `sensor_msgs/PointCloud2`: decoding and reading the points must
//! return a value or an error, never panic, and never read more points than declared.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sitetrack_ros::PointCloud2;

fuzz_target!(|data: &[u8]| {
    if let Ok(cloud) = PointCloud2::decode(data) {
        let mut points = Vec::new();
        if let Ok(non_finite) = cloud.read_xyz(&mut points) {
            assert_eq!(points.len() as u64, cloud.len());
            assert!(non_finite <= points.len());
        } else {
            assert!(points.is_empty());
        }
    }
});
