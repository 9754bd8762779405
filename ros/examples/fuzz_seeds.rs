//! Writes valid messages of every decoded type into a folder, as seeds for the fuzz
//! targets in `fuzz/`: `cargo run -p sitetrack-ros --example fuzz_seeds -- DIR`.

use sitetrack_ros::msgs::datatype;
use sitetrack_ros::*;

fn main() -> std::io::Result<()> {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "fuzz/corpus/pointcloud2".into()));
    std::fs::create_dir_all(&dir)?;
    let header = Header { stamp_ns: 1_700_000_000_123_456_789, frame_id: "camera_init".into() };
    let field = |name: &str, offset, datatype| PointField { name: name.into(), offset, datatype, count: 1 };
    // FAST-LIO's 48-byte PointXYZINormal, little endian, with a NaN point.
    let mut data = Vec::new();
    for p in [[1.0f32, 2.0, 0.5], [f32::NAN; 3], [-3.0, 0.25, 1.5]] {
        let mut point = [0u8; 48];
        for (o, v) in [0usize, 4, 8].into_iter().zip(p) {
            point[o..o + 4].copy_from_slice(&v.to_le_bytes());
        }
        data.extend_from_slice(&point);
    }
    let fields = vec![
        field("x", 0, datatype::FLOAT32),
        field("y", 4, datatype::FLOAT32),
        field("z", 8, datatype::FLOAT32),
        field("intensity", 16, datatype::FLOAT32),
    ];
    let c = PointCloud2 {
        header: header.clone(),
        height: 1,
        width: 3,
        fields,
        is_bigendian: false,
        point_step: 48,
        row_step: 144,
        data: &data,
        is_dense: false,
    };
    std::fs::write(dir.join("cloud_fast_lio_le"), c.encode(Endianness::Little))?;
    // FLOAT64, big endian, two rows with padding.
    let mut data = vec![0u8; 2 * 56];
    for (i, v) in [0.5f64, -1.0, 2.0].iter().enumerate() {
        data[8 * i..8 * i + 8].copy_from_slice(&v.to_be_bytes());
        data[56 + 8 * i..56 + 8 * i + 8].copy_from_slice(&v.to_be_bytes());
    }
    let fields = vec![field("x", 0, datatype::FLOAT64), field("y", 8, datatype::FLOAT64), field("z", 16, datatype::FLOAT64)];
    let c = PointCloud2 {
        header: header.clone(),
        height: 2,
        width: 1,
        fields,
        is_bigendian: true,
        point_step: 24,
        row_step: 56,
        data: &data,
        is_dense: true,
    };
    std::fs::write(dir.join("cloud_f64_be"), c.encode(Endianness::Big))?;
    let o = Odometry { header: header.clone(), child_frame_id: "body".into(), ..Odometry::default() };
    std::fs::write(dir.join("odometry"), o.encode(Endianness::Little))?;
    std::fs::write(dir.join("pose_stamped"), PoseStamped { header: header.clone(), pose: Pose::default() }.encode(Endianness::Big))?;
    let hyp = Hypothesis { class_id: "person".into(), score: 0.9, pose: Pose::default(), covariance: [0.0; 36] };
    let d = Detection2DArray {
        header: header.clone(),
        detections: vec![Detection2D {
            header: header.clone(),
            results: vec![hyp],
            center: [800.0, 240.0],
            theta: 0.0,
            size: [60.0, 180.0],
            id: "1".into(),
        }],
    };
    std::fs::write(dir.join("detections"), d.encode(Endianness::Little))?;
    // A 2x2 bgr8 image with a padded row, and a (truncated) JPEG.
    let pixels = [10u8, 20, 30, 40, 50, 60, 0, 0, 70, 80, 90, 100, 110, 120, 0, 0];
    let i = Image { header: header.clone(), height: 2, width: 2, encoding: "bgr8".into(), is_bigendian: false, step: 8, data: &pixels };
    std::fs::write(dir.join("image_bgr8"), i.encode(Endianness::Little))?;
    let jpeg = [0xffu8, 0xd8, 0xff, 0xe0, 0, 16, b'J', b'F', b'I', b'F', 0];
    std::fs::write(dir.join("compressed_image"), CompressedImage { header, format: "jpeg".into(), data: &jpeg }.encode(Endianness::Big))?;
    println!("seeds written to {}", dir.display());
    Ok(())
}
