//! Any bytes as the other ROS 2 messages sitetrack decodes: no panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sitetrack_ros::{CompressedImage, Detection2DArray, Image, Odometry, PoseStamped};

fuzz_target!(|data: &[u8]| {
    let _ = Odometry::decode(data);
    let _ = PoseStamped::decode(data);
    let _ = Detection2DArray::decode(data);
    if let Ok(image) = Image::decode(data) {
        let _ = image.to_rgb8(&mut Vec::new());
    }
    let _ = CompressedImage::decode(data);
});
