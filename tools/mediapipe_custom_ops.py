"""MediaPipe's custom TFLite operators as ONNX node groups (build time only).

``Landmarks2TransformMatrix`` (v2), ``TransformTensorBilinear`` (v2) and ``TransformLandmarks``
(v2), as documented in MediaPipe's ``mediapipe/util/tflite/operations``: the attention mesh
computes an affine crop of a feature map around the lips and each eye from its own coarse
landmarks, refines the points there, and maps them back.  Mixed into
``mediapipe_tflite.Converter``, whose ``b`` (the ONNX graph builder), ``value`` and ``set``
these methods use.
"""

from __future__ import annotations

import numpy as np
from onnx import TensorProto


class ConversionError(RuntimeError):
    """The TFLite graph uses something the converter does not implement."""


class MediaPipeCustomOps:
    """The custom operators' converters (see the module docstring)."""

    def landmarks_to_transform_matrix(self, params: dict, inputs, outputs) -> None:
        """``Landmarks2TransformMatrix`` v2: the 4x4 affine (output px -> input units) of a
        crop around ``subset_idxs``, rotated so the left->right landmark line has
        ``target_rotation_radians``, scaled by ``scale_x/y`` over the subset's extent."""
        b = self.b
        landmarks = self.value(inputs[0], nchw=False).name  # (1, N, 3)
        xy = b.node("Slice", [landmarks, *self._slice_args([0], [2], [2])], "l2t_xy")  # (1, N, 2)
        left = b.node("Gather", [xy, b.const(np.int64(params["left_rotation_idx"]))], "l2t_left", axis=1)
        right = b.node("Gather", [xy, b.const(np.int64(params["right_rotation_idx"]))], "l2t_right", axis=1)
        d = b.node("Sub", [right, left], "l2t_d")  # (1, 2): dx, dy
        norm = b.node("ReduceL2", [d, b.const(np.array([1], np.int64))], "l2t_norm", keepdims=1)
        unit = b.node("Div", [d, norm], "l2t_unit")  # cos a, sin a of the landmark line
        target = float(params["target_rotation_radians"])
        # r = target - a: cos r = ct ca + st sa, sin r = st ca - ct sa
        rot = np.array([[np.cos(target), np.sin(target)], [np.sin(target), -np.cos(target)]], np.float32)
        cs = b.node("MatMul", [unit, b.const(rot)], "l2t_cs")  # (1, 2): cos r, sin r
        c = b.node("Slice", [cs, *self._slice_args([0], [1], [1])], "l2t_c")
        s = b.node("Slice", [cs, *self._slice_args([1], [2], [1])], "l2t_s")
        subset = b.node(
            "Gather", [xy, b.const(np.asarray(params["subset_idxs"], np.int64))], "l2t_subset", axis=1
        )  # (1, M, 2)
        px = b.node("Slice", [subset, *self._slice_args([0], [1], [2])], "l2t_px")  # (1, M, 1)
        py = b.node("Slice", [subset, *self._slice_args([1], [2], [2])], "l2t_py")
        c3 = b.node("Unsqueeze", [c, b.const(np.array([1], np.int64))], "l2t_c3")  # (1, 1, 1)
        s3 = b.node("Unsqueeze", [s, b.const(np.array([1], np.int64))], "l2t_s3")
        rx = b.node("Sub", [b.node("Mul", [px, c3], "m"), b.node("Mul", [py, s3], "m")], "l2t_rx")
        ry = b.node("Add", [b.node("Mul", [px, s3], "m"), b.node("Mul", [py, c3], "m")], "l2t_ry")
        axes = b.const(np.array([1], np.int64))
        stats = []
        for r in (rx, ry):
            hi = b.node("ReduceMax", [r, axes], "l2t_max", keepdims=0)  # (1, 1)
            lo = b.node("ReduceMin", [r, axes], "l2t_min", keepdims=0)
            stats.append((hi, lo))
        half = b.const(np.float32(0.5))
        (xmax, xmin), (ymax, ymin) = stats
        width, height = b.node("Sub", [xmax, xmin], "w"), b.node("Sub", [ymax, ymin], "h")
        mx = b.node("Mul", [b.node("Add", [xmax, xmin], "a"), half], "l2t_mx")
        my = b.node("Mul", [b.node("Add", [ymax, ymin], "a"), half], "l2t_my")
        # the crop center back through the inverse rotation
        cx = b.node("Add", [b.node("Mul", [mx, c], "m"), b.node("Mul", [my, s], "m")], "l2t_cx")
        cy = b.node("Sub", [b.node("Mul", [my, c], "m"), b.node("Mul", [mx, s], "m")], "l2t_cy")
        ow, oh = float(params["output_width"]), float(params["output_height"])
        sx = b.node("Mul", [width, b.const(np.float32(params["scale_x"] / ow))], "l2t_sx")
        sy = b.node("Mul", [height, b.const(np.float32(params["scale_y"] / oh))], "l2t_sy")
        a00, a01 = b.node("Mul", [c, sx], "a00"), b.node("Mul", [s, sy], "a01")
        a10 = b.node("Neg", [b.node("Mul", [s, sx], "m")], "a10")
        a11 = b.node("Mul", [c, sy], "a11")
        hw, hh = b.const(np.float32(-ow / 2.0)), b.const(np.float32(-oh / 2.0))
        tx = b.node(
            "Add",
            [cx, b.node("Add", [b.node("Mul", [a00, hw], "m"), b.node("Mul", [a01, hh], "m")], "a")],
            "tx",
        )
        ty = b.node(
            "Add",
            [cy, b.node("Add", [b.node("Mul", [a10, hw], "m"), b.node("Mul", [a11, hh], "m")], "a")],
            "ty",
        )
        zero, one = b.const(np.zeros((1, 1), np.float32)), b.const(np.ones((1, 1), np.float32))
        entries = [a00, a01, zero, tx, a10, a11, zero, ty, zero, zero, one, zero, zero, zero, zero, one]
        flat = b.node("Concat", entries, "l2t_flat", axis=1)  # (1, 16)
        matrix = b.node("Reshape", [flat, b.const(np.array([1, 4, 4], np.int64))], "l2t_matrix")
        self.set(outputs[0], matrix, nchw=False)

    def transform_tensor_bilinear(self, params: dict, inputs, outputs) -> None:
        """``TransformTensorBilinear`` v2: sample the NHWC map at ``M (out_x + .5, out_y + .5) - .5``
        bilinearly; a sample outside ``[0, size - 1]`` is zero."""
        b = self.b
        x = self.value(inputs[0], nchw=True)
        _, in_h, in_w, _ = x.shape
        oh, ow = int(params["output_height"]), int(params["output_width"])
        matrix = self.value(inputs[1], nchw=False).name  # (1, 4, 4)
        affine = b.node(
            "Gather", [matrix, b.const(np.array([0, 1], np.int64))], "ttb_rows", axis=1
        )  # (1, 2, 4)
        affine = b.node("Gather", [affine, b.const(np.array([0, 1, 3], np.int64))], "ttb_cols", axis=2)
        gy, gx = np.meshgrid(
            np.arange(oh, dtype=np.float32) + 0.5, np.arange(ow, dtype=np.float32) + 0.5, indexing="ij"
        )
        grid = np.stack([gx.ravel(), gy.ravel(), np.ones(oh * ow, np.float32)], 0)  # (3, P)
        coords = b.node("MatMul", [affine, b.const(grid)], "ttb_coords")  # (1, 2, P): source x, y (+.5)
        coords = b.node("Sub", [coords, b.const(np.float32(0.5))], "ttb_index")
        limits = np.array([[in_w - 1.0], [in_h - 1.0]], np.float32)
        inside = b.node(
            "And",
            [
                b.node("GreaterOrEqual", [coords, b.const(np.float32(0.0))], "ge"),
                b.node("LessOrEqual", [coords, b.const(limits)], "le"),
            ],
            "ttb_and",
        )
        inside = b.node(
            "Cast",
            [
                b.node(
                    "ReduceMin",
                    [b.node("Cast", [inside], "c", to=TensorProto.FLOAT), b.const(np.array([1], np.int64))],
                    "rm",
                    keepdims=0,
                )
            ],
            "ttb_inside",
            to=TensorProto.FLOAT,
        )  # (1, P)
        normalized = b.node(
            "Sub", [b.node("Mul", [coords, b.const(2.0 / limits)], "m"), b.const(np.float32(1.0))], "ttb_norm"
        )
        grid_t = b.node("Transpose", [normalized], "ttb_t", perm=[0, 2, 1])  # (1, P, 2)
        grid4 = b.node("Reshape", [grid_t, b.const(np.array([1, oh, ow, 2], np.int64))], "ttb_grid")
        sampled = b.node(
            "GridSample",
            [x.name, grid4],
            "ttb_sample",
            align_corners=1,
            mode="bilinear",
            padding_mode="zeros",
        )
        mask = b.node("Reshape", [inside, b.const(np.array([1, 1, oh, ow], np.int64))], "ttb_mask")
        self.set(outputs[0], b.node("Mul", [sampled, mask], "ttb_out"), nchw=True)

    def transform_landmarks(self, params: dict, inputs, outputs) -> None:
        """``TransformLandmarks`` v2: 2-D points ``(1, N, 2)`` through ``M[:2, (0, 1, 3)]``."""
        b = self.b
        points = self.value(inputs[0], nchw=False)
        if points.shape[-1] != 2:
            raise ConversionError("TransformLandmarks on 3-D points is not supported")
        matrix = self.value(inputs[1], nchw=False).name
        affine = b.node("Gather", [matrix, b.const(np.array([0, 1], np.int64))], "tl_rows", axis=1)
        affine = b.node("Gather", [affine, b.const(np.array([0, 1, 3], np.int64))], "tl_cols", axis=2)
        ones = b.const(np.ones((1, points.shape[1], 1), np.float32))
        homog = b.node("Concat", [points.name, ones], "tl_h", axis=2)  # (1, N, 3)
        out = b.node("MatMul", [homog, b.node("Transpose", [affine], "tl_t", perm=[0, 2, 1])], "tl_out")
        self.set(outputs[0], out, nchw=False)

    def _slice_args(self, starts, ends, axes) -> list[str]:
        return [self.b.const(np.asarray(v, np.int64)) for v in (starts, ends, axes)]
