#!/usr/bin/env python3
"""Writes a ROS 2 bag (MCAP, rosbag2 folder) of a scene exported by
`robot-agent sim --export-scene DIR`, with the outside `rosbags` package and standard
ROS 2 Humble message types, as a robot running FAST-LIO and a YOLO node would record:

- /cloud_registered  sensor_msgs/msg/PointCloud2, FAST-LIO's layout (PCL PointXYZINormal:
  x y z, padding, intensity, normal_x/y/z, curvature; 48-byte points), registered in the
  map frame "camera_init", not dense: a few NaN points per scan;
- /Odometry          nav_msgs/msg/Odometry, the LiDAR pose in "camera_init" at the scan stamp;
- /detections        vision_msgs/msg/Detection2DArray (vision_msgs 4, Humble), boxes on the
  panorama in pixels, stamped 12 ms after the scan (the camera's own clock);
- /imu               sensor_msgs/msg/Imu at 50 Hz, a topic replay must skip;
- with --images raw|compressed, the upward fisheye's images instead of /detections:
  /fisheye/image_raw (sensor_msgs/msg/Image, bgr8) or /fisheye/image_raw/compressed
  (sensor_msgs/msg/CompressedImage, JPEG), 640 x 640, equidistant lens f = 140 px without
  distortion (the camera_info the test writes); each frame's panorama boxes painted
  into it (persons red, vehicles blue, on grey), stamped as the detections would be;
- one undecodable message on /detections, which replay must count and skip.

usage: write_bag.py SCENE_DIR BAG_DIR [--compress none|file|message] [--chunks zstd|lz4]
                    [--images raw|compressed]
  --compress: rosbag2's zstd compression of the file or of each message;
  --chunks:   the .mcap rewritten by Foxglove's `mcap` package with compressed chunks.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

VISION_MSGS = {
    "vision_msgs/msg/Point2D": "float64 x\nfloat64 y\n",
    "vision_msgs/msg/Pose2D": "vision_msgs/Point2D position\nfloat64 theta\n",
    "vision_msgs/msg/BoundingBox2D": "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": "vision_msgs/ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/Detection2D": "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\nvision_msgs/BoundingBox2D bbox\nstring id\n",
    "vision_msgs/msg/Detection2DArray": "std_msgs/Header header\nvision_msgs/Detection2D[] detections\n",
}

CAMERA_DELAY_NS = 12_000_000
NAN_POINTS = 5

# The fisheye of --images, and the panorama of [pipeline.camera]'s defaults.
FISHEYE_SIZE, FISHEYE_F, FISHEYE_C = 640, 140.0, 319.5
PANO_W, PANO_H, PANO_EL_MIN, PANO_EL_MAX, PANO_THETA0 = 1920, 640, -0.6, 1.0, 0.0


def fisheye_to_panorama():
    """Each fisheye pixel's panorama column and row (columns clockwise from theta0)."""
    y, x = np.mgrid[0:FISHEYE_SIZE, 0:FISHEYE_SIZE].astype(np.float64)
    a, b = (x - FISHEYE_C) / FISHEYE_F, (y - FISHEYE_C) / FISHEYE_F
    theta = np.hypot(a, b)  # equidistant, no distortion: r = f * theta
    azimuth = np.arctan2(b, a)
    elevation = np.pi / 2 - theta
    u = PANO_W * np.mod(PANO_THETA0 - azimuth, 2 * np.pi) / (2 * np.pi)
    v = (PANO_EL_MAX - elevation) * (PANO_H - 1) / (PANO_EL_MAX - PANO_EL_MIN)
    return u, v


def paint(boxes, u, v):
    """A BGR fisheye image of grey with each box's panorama rectangle painted in."""
    img = np.full((FISHEYE_SIZE, FISHEYE_SIZE, 3), 100, np.uint8)
    for b in boxes:
        colour = {"person": (40, 40, 220), "vehicle": (220, 40, 40)}.get(b["label"])
        if colour is None or not b.get("rows"):
            continue
        top, bottom = b["rows"]
        du = np.mod(u - b["u_min"], PANO_W)
        inside = (du <= b["u_max"] - b["u_min"]) & (v >= top) & (v <= bottom)
        img[inside] = colour
    return img


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", type=Path)
    ap.add_argument("bag", type=Path)
    ap.add_argument("--compress", choices=["none", "file", "message"], default="none")
    ap.add_argument("--chunks", choices=["zstd", "lz4"])
    ap.add_argument("--images", choices=["raw", "compressed"])
    args = ap.parse_args()
    if args.chunks and args.compress != "none":
        ap.error("--chunks rewrites an uncompressed .mcap; leave --compress out")

    ts = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for name, text in VISION_MSGS.items():
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    PointCloud2, PointField = T["sensor_msgs/msg/PointCloud2"], T["sensor_msgs/msg/PointField"]
    Odometry = T["nav_msgs/msg/Odometry"]
    PoseWithCovariance, Pose = T["geometry_msgs/msg/PoseWithCovariance"], T["geometry_msgs/msg/Pose"]
    TwistWithCovariance, Twist = T["geometry_msgs/msg/TwistWithCovariance"], T["geometry_msgs/msg/Twist"]
    Point, Quaternion, Vector3 = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Vector3"]
    Imu = T["sensor_msgs/msg/Imu"]
    D2A, D2, Hyp, HypPose = T["vision_msgs/msg/Detection2DArray"], T["vision_msgs/msg/Detection2D"], T["vision_msgs/msg/ObjectHypothesis"], T["vision_msgs/msg/ObjectHypothesisWithPose"]
    BBox, Pose2D, Point2D = T["vision_msgs/msg/BoundingBox2D"], T["vision_msgs/msg/Pose2D"], T["vision_msgs/msg/Point2D"]

    scene = json.loads((args.scene / "scene.json").read_text())
    points = np.fromfile(args.scene / scene["points_file"], dtype="<f4").reshape(-1, 3)

    def header(stamp_ns: int, frame: str):
        return Header(stamp=Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000), frame_id=frame)

    fields = [PointField(name=n, offset=o, datatype=PointField.FLOAT32, count=1)
              for n, o in [("x", 0), ("y", 4), ("z", 8), ("intensity", 16), ("normal_x", 20), ("normal_y", 24), ("normal_z", 28), ("curvature", 32)]]
    point_dtype = np.dtype({"names": ["x", "y", "z", "intensity", "normal_x", "normal_y", "normal_z", "curvature"],
                            "formats": ["<f4"] * 8, "offsets": [0, 4, 8, 16, 20, 24, 28, 32], "itemsize": 48})
    zeros36 = np.zeros(36, dtype=np.float64)

    writer = Writer(args.bag, version=8, storage_plugin=StoragePlugin.MCAP)
    if args.compress != "none":
        writer.set_compression(CompressionMode[args.compress.upper()], CompressionFormat.ZSTD)
    with writer:
        cloud_c = writer.add_connection("/cloud_registered", PointCloud2.__msgtype__, typestore=ts)
        odom_c = writer.add_connection("/Odometry", Odometry.__msgtype__, typestore=ts)
        det_c = writer.add_connection("/detections", D2A.__msgtype__, typestore=ts)
        if args.images:
            import cv2

            Image, CompressedImage = T["sensor_msgs/msg/Image"], T["sensor_msgs/msg/CompressedImage"]
            image_type = Image if args.images == "raw" else CompressedImage
            topic = "/fisheye/image_raw" + ("" if args.images == "raw" else "/compressed")
            img_c = writer.add_connection(topic, image_type.__msgtype__, typestore=ts)
            pano_u, pano_v = fisheye_to_panorama()
        imu_c = writer.add_connection("/imu", Imu.__msgtype__, typestore=ts)
        offset = 0
        frames = scene["frames"]
        for k, f in enumerate(frames):
            stamp = f["stamp_ns"]
            n = f["points"]
            xyz = points[offset:offset + n]
            offset += n
            # IMU at 50 Hz between scans.
            for j in range(5):
                t = stamp + j * 20_000_000
                imu = Imu(header=header(t, "body"), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=np.zeros(9),
                          angular_velocity=Vector3(x=0.0, y=0.0, z=0.0), angular_velocity_covariance=np.zeros(9),
                          linear_acceleration=Vector3(x=0.0, y=0.0, z=9.81), linear_acceleration_covariance=np.zeros(9))
                writer.write(imu_c, t, ts.serialize_cdr(imu, Imu.__msgtype__))
            cloud = np.zeros(n + NAN_POINTS, dtype=point_dtype)
            cloud["x"][:n], cloud["y"][:n], cloud["z"][:n] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
            cloud["intensity"][:n] = 30.0
            for c in ("x", "y", "z"):
                cloud[c][n:] = np.nan
            msg = PointCloud2(header=header(stamp, "camera_init"), height=1, width=n + NAN_POINTS, fields=fields, is_bigendian=False,
                              point_step=48, row_step=48 * (n + NAN_POINTS), data=np.frombuffer(cloud.tobytes(), dtype=np.uint8), is_dense=False)
            # Log times as a recorder sees them: the cloud a few ms after its stamp.
            writer.write(cloud_c, stamp + 3_000_000, ts.serialize_cdr(msg, PointCloud2.__msgtype__))
            p, q = f["position"], f["orientation_xyzw"]
            odom = Odometry(header=header(stamp, "camera_init"), child_frame_id="body",
                            pose=PoseWithCovariance(pose=Pose(position=Point(x=p[0], y=p[1], z=p[2]), orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])), covariance=zeros36),
                            twist=TwistWithCovariance(twist=Twist(linear=Vector3(x=0.0, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.0)), covariance=zeros36))
            writer.write(odom_c, stamp + 4_000_000, ts.serialize_cdr(odom, Odometry.__msgtype__))
            dstamp = stamp + CAMERA_DELAY_NS
            if args.images:
                img = paint(f["boxes"], pano_u, pano_v)
                if args.images == "raw":
                    msg = Image(header=header(dstamp, "fisheye"), height=FISHEYE_SIZE, width=FISHEYE_SIZE, encoding="bgr8", is_bigendian=0,
                                step=3 * FISHEYE_SIZE, data=img.reshape(-1))
                else:
                    ok, jpeg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
                    assert ok
                    msg = CompressedImage(header=header(dstamp, "fisheye"), format="jpeg", data=jpeg.reshape(-1))
                data = ts.serialize_cdr(msg, image_type.__msgtype__)
                writer.write(img_c, dstamp + 20_000_000, data)
                if k == len(frames) // 2:
                    # A corrupt image (truncated), which replay must count and skip.
                    writer.write(img_c, dstamp + 21_000_000, data[:40])
                continue
            dets = []
            for b in f["boxes"]:
                hyp = HypPose(hypothesis=Hyp(class_id=b["label"], score=float(b["score"])),
                              pose=PoseWithCovariance(pose=Pose(position=Point(x=0.0, y=0.0, z=0.0), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)), covariance=zeros36))
                # Rows as the detector gives them (size_y 0: a box without rows).
                top, bottom = b["rows"] if b.get("rows") else (0.0, 0.0)
                bbox = BBox(center=Pose2D(position=Point2D(x=(b["u_min"] + b["u_max"]) / 2.0, y=(top + bottom) / 2.0), theta=0.0), size_x=b["u_max"] - b["u_min"], size_y=bottom - top)
                dets.append(D2(header=header(dstamp, "panorama"), results=[hyp], bbox=bbox, id=""))
            arr = D2A(header=header(dstamp, "panorama"), detections=dets)
            writer.write(det_c, dstamp + 20_000_000, ts.serialize_cdr(arr, D2A.__msgtype__))
            if k == len(frames) // 2:
                # A corrupt message (a truncated detection array) on a topic replay reads.
                writer.write(det_c, dstamp + 21_000_000, ts.serialize_cdr(arr, D2A.__msgtype__)[:10])
        if offset != len(points):
            print(f"scene.json counts {offset} points, points.bin has {len(points)}", file=sys.stderr)
            return 2
    if args.chunks:
        rechunk(next(args.bag.glob("*.mcap")), args.chunks)
    print(f"wrote {args.bag} ({len(frames)} scans)")
    return 0


def rechunk(path: Path, compression: str) -> None:
    """Rewrites an MCAP file with Foxglove's writer, its chunks compressed."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer as McapWriter

    tmp = path.with_suffix(".tmp")
    with open(path, "rb") as src, open(tmp, "wb") as dst:
        reader = make_reader(src)
        out = McapWriter(dst, chunk_size=256 * 1024, compression=CompressionType[compression.upper()])
        out.start(profile="ros2", library="write_bag.py")
        schema_ids, channel_ids = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema.id not in schema_ids:
                schema_ids[schema.id] = out.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channel_ids:
                channel_ids[channel.id] = out.register_channel(channel.topic, channel.message_encoding, schema_ids[schema.id], channel.metadata)
            out.add_message(channel_ids[channel.id], message.log_time, message.data, message.publish_time, message.sequence)
        out.finish()
    tmp.replace(path)


if __name__ == "__main__":
    sys.exit(main())
