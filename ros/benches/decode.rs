//! PointCloud2 decoding: a 1600-point scan (the paper's scale) and a 128x1024 one
//! (~131k points) in FAST-LIO's 48-byte layout, CDR decode plus reading x/y/z.
//! `cargo bench -p sitetrack-ros --bench decode`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sitetrack_ros::msgs::datatype;
use sitetrack_ros::{Endianness, Header, PointCloud2, PointField};

fn payload(points: usize) -> Vec<u8> {
    let mut data = vec![0u8; points * 48];
    for (i, p) in data.chunks_exact_mut(48).enumerate() {
        let v = [i as f32 * 0.01, (i % 97) as f32 * 0.1, 0.5];
        for (k, x) in v.iter().enumerate() {
            p[4 * k..4 * k + 4].copy_from_slice(&x.to_le_bytes());
        }
    }
    let fields = ["x", "y", "z", "intensity"]
        .iter()
        .zip([0, 4, 8, 16])
        .map(|(n, o)| PointField { name: (*n).into(), offset: o, datatype: datatype::FLOAT32, count: 1 })
        .collect();
    PointCloud2 {
        header: Header { stamp_ns: 1, frame_id: "camera_init".into() },
        height: 1,
        width: points as u32,
        fields,
        is_bigendian: false,
        point_step: 48,
        row_step: 48 * points as u32,
        data: &data,
        is_dense: true,
    }
    .encode(Endianness::Little)
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("pointcloud2");
    for (name, n) in [("1600_points", 1600), ("131072_points", 128 * 1024)] {
        let bytes = payload(n);
        let mut out = Vec::with_capacity(n);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(name, |b| {
            b.iter(|| {
                out.clear();
                let cloud = PointCloud2::decode(std::hint::black_box(&bytes)).expect("valid");
                cloud.read_xyz(&mut out).expect("valid")
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
