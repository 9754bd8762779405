//! Any bytes as the other ROS 2 messages sitetrack decodes: no panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sitetrack_ros::{Detection2DArray, Odometry, PoseStamped};

fuzz_target!(|data: &[u8]| {
    let _ = Odometry::decode(data);
    let _ = PoseStamped::decode(data);
    let _ = Detection2DArray::decode(data);
});
