#!/usr/bin/env python3
"""The outside half of robot-agent's detector test.

  detector_oracle.py model OUT.onnx --width W --height H --stride S
      writes a small ONNX model (the `onnx` package, opset 17) in YOLOv8's output layout,
      [1, 4 + 2, anchors]: one anchor per S x S cell of the input, a fixed box of
      4S x 8S around the cell's centre, and two class scores from the cell's mean colour
      (class 0 "person": red over the other channels; class 1 "vehicle": blue). Its output
      depends on the input's pixels, so loading, pre-processing and decoding are tested
      for real.

  detector_oracle.py run MODEL.onnx PANORAMA.png OUT_DIR --seam PX --score T --iou T --max N
      letterboxes the panorama as YOLOv8 is fed (its first PX columns repeated after its
      end, scaled with OpenCV's INTER_LINEAR, padded grey 114), runs the model with the
      onnxruntime wheel, decodes and suppresses the boxes (per class, across the seam),
      and writes OUT_DIR/input.f32 and output.f32 (raw little-endian float32 tensors) and
      OUT_DIR/boxes.json ({"input_shape", "output_shape", "boxes": [[l, t, r, b, class,
      score], ...]}, panorama pixels, best first).
"""

import argparse
import json
import math
import os

import numpy as np


def build_model(path, width, height, stride):
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    gw, gh = width // stride, height // stride
    n = gw * gh
    ys, xs = np.meshgrid(np.arange(gh), np.arange(gw), indexing="ij")
    cx = ((xs.reshape(-1) + 0.5) * stride).astype(np.float32)
    cy = ((ys.reshape(-1) + 0.5) * stride).astype(np.float32)
    boxes = np.stack([cx, cy, np.full(n, 4.0 * stride, np.float32), np.full(n, 8.0 * stride, np.float32)])[None]
    init = [
        numpy_helper.from_array(boxes.astype(np.float32), "boxes"),
        numpy_helper.from_array(np.array([1, 1, 1], np.int64), "split"),
        numpy_helper.from_array(np.array(0.5, np.float32), "half"),
        numpy_helper.from_array(np.array(6.0, np.float32), "gain"),
        numpy_helper.from_array(np.array(-2.0, np.float32), "bias"),
        numpy_helper.from_array(np.array([1, 2, n], np.int64), "shape"),
    ]
    nodes = [
        helper.make_node("AveragePool", ["images"], ["pooled"], kernel_shape=[stride, stride], strides=[stride, stride]),
        helper.make_node("Split", ["pooled", "split"], ["r", "g", "b"], axis=1),
    ]

    def score(name, own, a, c):
        nodes.extend(
            [
                helper.make_node("Add", [a, c], [name + "_others"]),
                helper.make_node("Mul", [name + "_others", "half"], [name + "_mean"]),
                helper.make_node("Sub", [own, name + "_mean"], [name + "_excess"]),
                helper.make_node("Mul", [name + "_excess", "gain"], [name + "_scaled"]),
                helper.make_node("Add", [name + "_scaled", "bias"], [name + "_logit"]),
                helper.make_node("Sigmoid", [name + "_logit"], [name]),
            ]
        )

    score("person", "r", "g", "b")
    score("vehicle", "b", "r", "g")
    nodes.extend(
        [
            helper.make_node("Concat", ["person", "vehicle"], ["scores_grid"], axis=1),
            helper.make_node("Reshape", ["scores_grid", "shape"], ["scores"]),
            helper.make_node("Concat", ["boxes", "scores"], ["output0"], axis=1),
        ]
    )
    graph = helper.make_graph(
        nodes,
        "sitetrack-test-detector",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, height, width])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 6, n])],
        init,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="sitetrack-tests")
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, path)


def round_half_away(x):
    return int(math.floor(x + 0.5))


def letterbox(pano, seam, in_w, in_h):
    import cv2

    h, w = pano.shape[:2]
    seam = min(seam, w)
    ext = np.concatenate([pano, pano[:, :seam]], axis=1)
    ext_w = w + seam
    scale = min(in_w / ext_w, in_h / h)
    sw = min(max(round_half_away(ext_w * scale), 1), in_w)
    sh = min(max(round_half_away(h * scale), 1), in_h)
    pad_x, pad_y = (in_w - sw) // 2, (in_h - sh) // 2
    resized = cv2.resize(ext, (sw, sh), interpolation=cv2.INTER_LINEAR)
    canvas = np.full((in_h, in_w, 3), 114, np.uint8)
    canvas[pad_y : pad_y + sh, pad_x : pad_x + sw] = resized
    tensor = (canvas.astype(np.float32) / 255.0).transpose(2, 0, 1)[None].copy()
    return tensor, (sw / ext_w, sh / h, pad_x, pad_y, w, h, ext_w)


def iou_on_cylinder(a, b, width):
    area = lambda r: max(r[2] - r[0], 0.0) * max(r[3] - r[1], 0.0)
    ih = max(min(a[3], b[3]) - max(a[1], b[1]), 0.0)
    best = 0.0
    for shift in (-width, 0.0, width):
        iw = max(min(a[2], b[2] + shift) - max(a[0], b[0] + shift), 0.0)
        inter = iw * ih
        union = area(a) + area(b) - inter
        best = max(best, inter / union if union > 0 else 0.0)
    return best


def decode(out, geometry, score_t, iou_t, max_n):
    sx, sy, pad_x, pad_y, w, h, ext_w = geometry
    rows, anchors = out.shape[1], out.shape[2]
    cands = []
    for a in range(anchors):
        scores = out[0, 4:, a]
        cls = int(np.argmax(scores))
        s = float(scores[cls])
        if s < score_t:
            continue
        cx, cy, bw, bh = (float(v) for v in out[0, :4, a])
        l, t = (cx - bw / 2 - pad_x) / sx, (cy - bh / 2 - pad_y) / sy
        r, b = (cx + bw / 2 - pad_x) / sx, (cy + bh / 2 - pad_y) / sy
        t, b = max(t, 0.0), min(b, float(h))
        l, r = max(l, 0.0), min(r, float(ext_w))
        if r <= l or b <= t:
            continue
        if l >= w:
            l, r = l - w, r - w
        cands.append([l, t, r, b, cls, s])
    cands.sort(key=lambda c: (-c[5], c[0], c[1]))
    kept = []
    for c in cands:
        if len(kept) >= max_n:
            break
        if all(k[4] != c[4] or iou_on_cylinder(k, c, float(w)) <= iou_t for k in kept):
            kept.append(c)
    return kept


def run(args):
    import cv2
    import onnxruntime as ort

    pano = cv2.cvtColor(cv2.imread(args.panorama, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    session = ort.InferenceSession(args.model, providers=["CPUExecutionProvider"])
    inp = session.get_inputs()[0]
    in_h, in_w = inp.shape[2], inp.shape[3]
    tensor, geometry = letterbox(pano, args.seam, in_w, in_h)
    out = session.run(None, {inp.name: tensor})[0].astype(np.float32)
    os.makedirs(args.out_dir, exist_ok=True)
    tensor.astype("<f4").tofile(os.path.join(args.out_dir, "input.f32"))
    out.astype("<f4").tofile(os.path.join(args.out_dir, "output.f32"))
    boxes = decode(out, geometry, args.score, args.iou, args.max)
    with open(os.path.join(args.out_dir, "boxes.json"), "w") as f:
        json.dump({"input_shape": list(tensor.shape), "output_shape": list(out.shape), "boxes": boxes}, f)


def main():
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("model")
    m.add_argument("out")
    m.add_argument("--width", type=int, required=True)
    m.add_argument("--height", type=int, required=True)
    m.add_argument("--stride", type=int, required=True)
    r = sub.add_parser("run")
    r.add_argument("model")
    r.add_argument("panorama")
    r.add_argument("out_dir")
    r.add_argument("--seam", type=int, required=True)
    r.add_argument("--score", type=float, required=True)
    r.add_argument("--iou", type=float, required=True)
    r.add_argument("--max", type=int, required=True)
    a = p.parse_args()
    if a.cmd == "model":
        build_model(a.out, a.width, a.height, a.stride)
    else:
        run(a)


if __name__ == "__main__":
    main()
