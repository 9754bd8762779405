"""Where OpenCV's fisheye model puts camera-frame directions in the image: the outside
oracle for robot-agent's fisheye model and panorama (robot-agent/tests/panorama.rs).

Reads JSON on stdin: {"K": 3x3, "D": [k1..k4], "directions": [[azimuth, elevation], ...]}
(radians; camera frame = the fisheye's OpenCV optical frame, z up, azimuth atan2(y, x),
elevation pi/2 - theta; elevations > 0, in front of the lens). Writes JSON on stdout:
{"pixels": [[u, v], ...]} from cv2.fisheye.distortPoints of the normalised points.
"""

import json
import math
import sys

import cv2
import numpy as np


def main() -> None:
    req = json.load(sys.stdin)
    k = np.array(req["K"], dtype=np.float64)
    d = np.array(req["D"], dtype=np.float64)
    normalised = []
    for az, el in req["directions"]:
        theta = math.pi / 2 - el
        if theta >= math.pi / 2:
            raise SystemExit(f"elevation {el} is not in front of the lens")
        r = math.tan(theta)
        normalised.append([r * math.cos(az), r * math.sin(az)])
    pts = np.array([normalised], dtype=np.float64)
    out = cv2.fisheye.distortPoints(pts, k, d)
    json.dump({"pixels": out[0].tolist(), "opencv": cv2.__version__}, sys.stdout)


if __name__ == "__main__":
    main()
