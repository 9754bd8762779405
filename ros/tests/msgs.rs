//! Round trips and malformed input for every decoder.
#![allow(clippy::unwrap_used)]

use proptest::prelude::*;
use sitetrack_ros::msgs::datatype;
use sitetrack_ros::*;

fn header(stamp_ns: i64, frame: &str) -> Header {
    Header { stamp_ns, frame_id: frame.into() }
}

fn field(name: &str, offset: u32, datatype: u8) -> PointField {
    PointField { name: name.into(), offset, datatype, count: 1 }
}

/// FAST-LIO's `/cloud_registered` layout (PCL PointXYZINormal): x y z, 4 bytes of
/// padding, intensity, normal_x..z, curvature; 48-byte points.
fn fast_lio_cloud(points: &[[f32; 3]], big: bool) -> (Vec<PointField>, Vec<u8>) {
    let fields = ["x", "y", "z"].iter().enumerate().map(|(i, n)| field(n, 4 * i as u32, datatype::FLOAT32)).chain(
        ["intensity", "normal_x", "normal_y", "normal_z", "curvature"]
            .iter()
            .enumerate()
            .map(|(i, n)| field(n, 16 + 4 * i as u32, datatype::FLOAT32)),
    );
    let mut data = Vec::new();
    for p in points {
        let mut point = [0u8; 48];
        let values = [p[0], p[1], p[2], 7.0, 0.1, 0.2, 0.3, 0.01];
        for (o, v) in [0, 4, 8, 16, 20, 24, 28, 32].into_iter().zip(values) {
            point[o..o + 4].copy_from_slice(&if big { v.to_be_bytes() } else { v.to_le_bytes() });
        }
        data.extend_from_slice(&point);
    }
    (fields.collect(), data)
}

fn cloud<'a>(
    fields: Vec<PointField>,
    data: &'a [u8],
    width: u32,
    height: u32,
    point_step: u32,
    row_step: u32,
    big: bool,
) -> PointCloud2<'a> {
    PointCloud2 {
        header: header(1_700_000_000_123_456_789, "camera_init"),
        height,
        width,
        fields,
        is_bigendian: big,
        point_step,
        row_step,
        data,
        is_dense: false,
    }
}

#[test]
fn fast_lio_cloud_round_trips_in_both_byte_orders_and_counts_nan_points() {
    let points = [[1.0, 2.0, 0.5], [f32::NAN, f32::NAN, f32::NAN], [-3.25, 0.0, 1.5], [4.0, f32::INFINITY, 0.0]];
    for cdr in [Endianness::Little, Endianness::Big] {
        for big in [false, true] {
            let (fields, data) = fast_lio_cloud(&points, big);
            let c = cloud(fields, &data, 4, 1, 48, 192, big);
            let bytes = c.encode(cdr);
            let back = PointCloud2::decode(&bytes).unwrap();
            assert_eq!(back, c);
            let mut out = Vec::new();
            assert_eq!(back.read_xyz(&mut out).unwrap(), 2, "one NaN and one infinite point");
            assert_eq!(out[0], [1.0, 2.0, 0.5]);
            assert_eq!(out[2], [-3.25, 0.0, 1.5]);
            assert!(out[1].iter().all(|v| v.is_nan()));
        }
    }
}

#[test]
fn float64_coordinates_in_any_order_with_padded_rows() {
    // z first, then x and y as FLOAT64, a uint16 ring; 2 rows of 3 points, rows padded
    // to 100 bytes.
    let fields = vec![
        field("z", 0, datatype::FLOAT64),
        field("ring", 8, datatype::UINT16),
        field("x", 16, datatype::FLOAT64),
        field("y", 24, datatype::FLOAT64),
    ];
    let mut data = vec![0u8; 200];
    let mut expect = Vec::new();
    for row in 0..2 {
        for col in 0..3 {
            let (x, y, z) = (row as f64 + 0.5, col as f64 * 2.0, -1.0f64);
            let o = row * 100 + col * 32;
            data[o..o + 8].copy_from_slice(&z.to_le_bytes());
            data[o + 16..o + 24].copy_from_slice(&x.to_le_bytes());
            data[o + 24..o + 32].copy_from_slice(&y.to_le_bytes());
            expect.push([x as f32, y as f32, z as f32]);
        }
    }
    let c = cloud(fields, &data, 3, 2, 32, 100, false);
    let mut out = Vec::new();
    assert_eq!(PointCloud2::decode(&c.encode(Endianness::Little)).unwrap().read_xyz(&mut out).unwrap(), 0);
    assert_eq!(out, expect);
}

#[test]
fn bad_layouts_are_named() {
    let (fields, data) = fast_lio_cloud(&[[1.0, 2.0, 3.0]; 2], false);
    let mut out = Vec::new();
    let no_x: Vec<PointField> = fields.iter().filter(|f| f.name != "x").cloned().collect();
    assert_eq!(cloud(no_x, &data, 2, 1, 48, 96, false).read_xyz(&mut out), Err(CloudError::NoField("x")));
    let mut int_y = fields.clone();
    int_y[1].datatype = datatype::INT32;
    assert_eq!(cloud(int_y, &data, 2, 1, 48, 96, false).read_xyz(&mut out), Err(CloudError::FieldType { name: "y", datatype: 5 }));
    // A point_step too small for the z field, one that overruns the rows, and data
    // shorter than the rows claim.
    assert!(matches!(
        cloud(fields.clone(), &data, 2, 1, 10, 96, false).read_xyz(&mut out),
        Err(CloudError::FieldOutsidePoint { name: "z", .. })
    ));
    assert!(matches!(cloud(fields.clone(), &data, 2, 1, 64, 96, false).read_xyz(&mut out), Err(CloudError::RowStep { .. })));
    assert!(matches!(cloud(fields.clone(), &data, 2, 2, 48, 96, false).read_xyz(&mut out), Err(CloudError::DataLength { need: 192, .. })));
    assert!(out.is_empty(), "nothing appended on error");
    // An empty cloud is fine; so are four billion rows of no points, returned at once (the
    // fuzzer found a loop over them that took 21 s).
    assert_eq!(cloud(fields.clone(), &[], 0, 1, 48, 0, false).read_xyz(&mut out), Ok(0));
    assert_eq!(cloud(fields, &[], 0, u32::MAX, 48, 0, false).read_xyz(&mut out), Ok(0));
}

#[test]
fn every_truncation_of_every_message_is_an_error() {
    let (fields, data) = fast_lio_cloud(&[[1.0, 2.0, 3.0]; 3], false);
    let c = cloud(fields, &data, 3, 1, 48, 144, false).encode(Endianness::Little);
    let odom = Odometry { header: header(5, "map"), child_frame_id: "body".into(), ..Odometry::default() }.encode(Endianness::Little);
    let pose = PoseStamped { header: header(5, "map"), pose: Pose::default() }.encode(Endianness::Big);
    let det = detections().encode(Endianness::Little);
    for n in 0..c.len() {
        assert!(PointCloud2::decode(&c[..n]).is_err(), "cloud cut at {n}");
    }
    for n in 0..odom.len() {
        assert!(Odometry::decode(&odom[..n]).is_err(), "odometry cut at {n}");
    }
    for n in 0..pose.len() {
        assert!(PoseStamped::decode(&pose[..n]).is_err(), "pose cut at {n}");
    }
    for n in 0..det.len() {
        assert!(Detection2DArray::decode(&det[..n]).is_err(), "detections cut at {n}");
    }
}

#[test]
fn odometry_and_pose_stamped_round_trip() {
    let mut o = Odometry { header: header(-1_500_000_000, "camera_init"), child_frame_id: "body".into(), ..Odometry::default() };
    o.pose = Pose { position: [1.0, -2.0, 0.4], orientation_xyzw: [0.0, 0.0, 0.38268343, 0.92387953] };
    o.pose_covariance[0] = 0.01;
    o.twist_linear = [0.5, 0.0, 0.0];
    o.twist_covariance[35] = 0.2;
    for e in [Endianness::Little, Endianness::Big] {
        assert_eq!(Odometry::decode(&o.encode(e)).unwrap(), o);
        let p = PoseStamped { header: o.header.clone(), pose: o.pose };
        assert_eq!(PoseStamped::decode(&p.encode(e)).unwrap(), p);
    }
    assert!(o.pose.is_valid());
    assert!(!Pose { position: [f64::NAN, 0.0, 0.0], ..Pose::default() }.is_valid());
    assert!(!Pose { orientation_xyzw: [0.0; 4], ..Pose::default() }.is_valid());
    // A bad nanosecond field.
    let mut bad = o.encode(Endianness::Little);
    bad[8..12].copy_from_slice(&2_000_000_000u32.to_le_bytes());
    assert!(matches!(Odometry::decode(&bad), Err(CdrError::Invalid(_))));
}

fn detections() -> Detection2DArray {
    let hyp = |c: &str, s: f64| Hypothesis { class_id: c.into(), score: s, pose: Pose::default(), covariance: [0.0; 36] };
    Detection2DArray {
        header: header(1_700_000_000_000_000_000, "panorama"),
        detections: vec![
            Detection2D {
                header: header(1_700_000_000_000_000_000, "panorama"),
                results: vec![hyp("person", 0.91), hyp("chair", 0.05)],
                center: [812.5, 240.0],
                theta: 0.0,
                size: [64.0, 180.0],
                id: "a".into(),
            },
            Detection2D {
                header: header(1_700_000_000_000_000_000, ""),
                results: vec![],
                center: [1900.0, 200.0],
                theta: 0.0,
                size: [80.0, 100.0],
                id: String::new(),
            },
        ],
    }
}

#[test]
fn detections_round_trip_and_pick_the_best_hypothesis() {
    let d = detections();
    for e in [Endianness::Little, Endianness::Big] {
        assert_eq!(Detection2DArray::decode(&d.encode(e)).unwrap(), d);
    }
    assert_eq!(d.detections[0].best().unwrap().class_id, "person");
    assert!(d.detections[1].best().is_none());
    let empty = Detection2DArray { header: header(3, "panorama"), detections: vec![] };
    assert_eq!(Detection2DArray::decode(&empty.encode(Endianness::Little)).unwrap(), empty);
}

#[test]
fn images_round_trip_and_read_as_rgb_whatever_their_encoding() {
    // 2x2 pixels with 2 bytes of row padding.
    let bgr = [1u8, 2, 3, 4, 5, 6, 0, 0, 7, 8, 9, 10, 11, 12, 0, 0];
    let image = |encoding: &str, data| Image {
        header: header(7, "fisheye"),
        height: 2,
        width: 2,
        encoding: encoding.into(),
        is_bigendian: false,
        step: 8,
        data,
    };
    for e in [Endianness::Little, Endianness::Big] {
        let i = image("bgr8", &bgr);
        let payload = i.encode(e);
        assert_eq!(Image::decode(&payload).unwrap(), i);
        for n in 0..payload.len() {
            assert!(Image::decode(&payload[..n]).is_err(), "image cut at {n}");
        }
    }
    let mut out = Vec::new();
    image("bgr8", &bgr).to_rgb8(&mut out).unwrap();
    assert_eq!(out, [3, 2, 1, 6, 5, 4, 9, 8, 7, 12, 11, 10]);
    image("rgb8", &bgr).to_rgb8(&mut out).unwrap();
    assert_eq!(out, [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]);
    let mono = [1u8, 2, 0, 0, 0, 0, 0, 0, 3, 4];
    image("mono8", &mono).to_rgb8(&mut out).unwrap();
    assert_eq!(out, [1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4]);
    assert!(matches!(image("rgb16", &bgr).to_rgb8(&mut out), Err(ImageError::Encoding(e)) if e == "rgb16"));
    assert!(matches!(image("bgr8", &bgr[..13]).to_rgb8(&mut out), Err(ImageError::Size { need: 14, len: 13, .. })));
    // No width and four billion rows: nothing to read, and no loop over the rows.
    let empty = Image { width: 0, height: u32::MAX, step: 0, ..image("bgr8", &[]) };
    empty.to_rgb8(&mut out).unwrap();
    assert!(out.is_empty());
    let narrow = Image { step: 5, ..image("bgr8", &bgr) };
    assert!(matches!(narrow.to_rgb8(&mut out), Err(ImageError::Size { .. })), "a row step below width x channels");

    let jpeg = [0xffu8, 0xd8, 0xff, 0xd9];
    let c = CompressedImage { header: header(9, "fisheye"), format: "rgb8; jpeg compressed bgr8".into(), data: &jpeg };
    for e in [Endianness::Little, Endianness::Big] {
        let payload = c.encode(e);
        assert_eq!(CompressedImage::decode(&payload).unwrap(), c);
        for n in 0..payload.len() {
            assert!(CompressedImage::decode(&payload[..n]).is_err(), "compressed image cut at {n}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn no_input_makes_a_decoder_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600), kind in 0u8..2) {
        let mut payload = vec![0, kind, 0, 0];
        payload.extend_from_slice(&bytes);
        if let Ok(c) = PointCloud2::decode(&payload) {
            let mut out = Vec::new();
            if c.read_xyz(&mut out).is_ok() {
                prop_assert_eq!(out.len() as u64, c.len());
            }
        }
        let _ = Odometry::decode(&payload);
        let _ = PoseStamped::decode(&payload);
        let _ = Detection2DArray::decode(&payload);
        if let Ok(i) = Image::decode(&payload) {
            let mut out = Vec::new();
            if i.to_rgb8(&mut out).is_ok() {
                prop_assert_eq!(out.len(), i.width as usize * i.height as usize * 3);
            }
        }
        let _ = CompressedImage::decode(&payload);
    }

    #[test]
    fn random_xyz_clouds_round_trip(points in proptest::collection::vec(proptest::array::uniform3(-100.0f32..100.0), 0..50), big in any::<bool>(), pad in 0u32..3) {
        let step = 12 + 4 * pad;
        let mut data = Vec::new();
        for p in &points {
            for v in p {
                data.extend_from_slice(&if big { v.to_be_bytes() } else { v.to_le_bytes() });
            }
            data.extend(std::iter::repeat_n(0u8, 4 * pad as usize));
        }
        let fields = vec![field("x", 0, datatype::FLOAT32), field("y", 4, datatype::FLOAT32), field("z", 8, datatype::FLOAT32)];
        let c = cloud(fields, &data, points.len() as u32, 1, step, step * points.len() as u32, big);
        let mut out = Vec::new();
        PointCloud2::decode(&c.encode(Endianness::Little)).unwrap().read_xyz(&mut out).unwrap();
        prop_assert_eq!(out, points);
    }
}
