"""A ROS 2 subscriber's stand-in: decodes what robot-agent publishes to ROS 2 with the
rosbags package's CDR deserializer (an outside decoder), and prints it as JSON.

    python3 tests/ros/decode_outputs.py DIR

DIR holds payloads named `<n>.<kind>.cdr` with kind one of `tracks`
(vision_msgs/msg/Detection3DArray, vision_msgs 4 as released for Humble),
`speed_limit` (std_msgs/msg/Float32) and `diagnostics`
(diagnostic_msgs/msg/DiagnosticArray). Prints one JSON object per file, in name order.
"""

import json
import sys
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

VISION_MSGS_3D = {
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": "vision_msgs/ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/BoundingBox3D": "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size\n",
    "vision_msgs/msg/Detection3D": "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\nvision_msgs/BoundingBox3D bbox\nstring id\n",
    "vision_msgs/msg/Detection3DArray": "std_msgs/Header header\nvision_msgs/Detection3D[] detections\n",
}

TYPES = {
    "tracks": "vision_msgs/msg/Detection3DArray",
    "speed_limit": "std_msgs/msg/Float32",
    "diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


def stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def main() -> int:
    ts = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for name, text in VISION_MSGS_3D.items():
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    for path in sorted(Path(sys.argv[1]).glob("*.cdr"), key=lambda p: int(p.name.split(".")[0])):
        kind = path.name.split(".")[1]
        msg = ts.deserialize_cdr(path.read_bytes(), TYPES[kind])
        if kind == "tracks":
            out = {
                "stamp_ns": stamp_ns(msg.header),
                "frame_id": msg.header.frame_id,
                "detections": [
                    {
                        "id": d.id,
                        "class_id": d.results[0].hypothesis.class_id,
                        "score": d.results[0].hypothesis.score,
                        "x": d.bbox.center.position.x,
                        "y": d.bbox.center.position.y,
                        "size": [d.bbox.size.x, d.bbox.size.y, d.bbox.size.z],
                        "cov_xx": float(d.results[0].pose.covariance[0]),
                    }
                    for d in msg.detections
                ],
            }
        elif kind == "speed_limit":
            out = {"data": float(msg.data)}
        else:
            s = msg.status[0]
            out = {
                "stamp_ns": stamp_ns(msg.header),
                "level": int(s.level[0]) if hasattr(s.level, "__len__") else int(s.level),
                "name": s.name,
                "message": s.message,
                "hardware_id": s.hardware_id,
                "values": {kv.key: kv.value for kv in s.values},
            }
        out["kind"] = kind
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
