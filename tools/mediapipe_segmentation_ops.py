"""The operators MediaPipe's segmentation graphs add to ``tools/mediapipe_tflite.py`` (build time only).

``SegmentationConverter`` extends ``mediapipe_tflite.Converter`` with what the hair segmenter
(``hair_segmentation.tflite``) and the selfie segmenter (``selfie_segmentation.tflite``) use
beyond the face landmark graphs:

* builtins ``CONCATENATION``, ``AVERAGE_POOL_2D``, ``RESIZE_BILINEAR`` (half-pixel centers
  -> ONNX ``Resize`` ``half_pixel``, edge-clamped as TFLite's kernel), ``HARD_SWISH``,
  ``LOGISTIC``, ``RELU`` and the fused ``RELU6``;
* MediaPipe's custom operators from ``mediapipe/util/tflite/operations``, whose options are a
  raw ``TfLitePoolParams`` / ``TfLiteTransposeConvParams`` C struct (int32 words), not a
  flexbuffer:

  - ``MaxPoolingWithArgmax2D`` v1: max pooling that also returns, per output, the window
    offset ``dy * filter_w + dx`` of the first maximum (as float).  Its only consumer is
    ``MaxUnpooling2D``, so it becomes an ONNX ``MaxPool`` with its ``Indices`` output (the
    first maximum as well; flattened NCHW positions), which ``MaxUnpool`` reads back;
  - ``MaxUnpooling2D`` v1: each value written at its argmax position of the 2x larger map,
    zeros elsewhere -> ONNX ``MaxUnpool`` on those indices;
  - ``Convolution2DTransposeBias`` v1: a transposed convolution plus bias whose ``SAME``
    output is ``stride * (in - 1) + k - pad`` with ``pad = max(0, k - (in - 1) % stride - 1)``,
    ``pad // 2`` cut at the start -> ONNX ``ConvTranspose`` with those pads (weights OHWI ->
    ``(I, O, kh, kw)``).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import tflite
from mediapipe_custom_ops import ConversionError  # beside this script
from mediapipe_tflite import BUILTIN_NAMES, Converter

NHWC_AXIS_IN_NCHW = {0: 0, 1: 2, 2: 3, 3: 1}
TFLITE_PADDING_SAME, TFLITE_PADDING_VALID = 1, 2
RELU6 = tflite.ActivationFunctionType.RELU6


def struct_words(op) -> list[int]:
    """A custom operator's options as the int32 words of the C struct MediaPipe reads."""
    return np.frombuffer(bytes(op.CustomOptionsAsNumpy()), np.int32).tolist()


class SegmentationConverter(Converter):
    """``Converter`` plus the segmentation graphs' operators (see the module docstring)."""

    def __init__(self, buffer: bytes):
        super().__init__(buffer)
        self.argmax: dict[int, str] = {}  # TFLite indices tensor -> ONNX MaxPool Indices output

    # -- activations -----------------------------------------------------------------------
    def activation(self, name: str, code: int) -> str:
        if code == RELU6:
            lo, hi = self.b.const(np.float32(0.0)), self.b.const(np.float32(6.0))
            return self.b.node("Clip", [name, lo, hi], "relu6")
        return super().activation(name, code)

    def unary(self, inputs, outputs, kind: str) -> None:
        x = self.value(inputs[0])
        self.set(outputs[0], self.b.node(kind, [x.name], kind.lower()), nchw=x.nchw)

    # -- builtins --------------------------------------------------------------------------
    def concatenation(self, op, inputs, outputs) -> None:
        o = self.options(op, tflite.ConcatenationOptions)
        shape = self.tensor_shape(outputs[0])
        axis = o.Axis() % len(shape)
        if len(shape) == 4:
            names = [self.value(i, nchw=True).name for i in inputs]
            axis, nchw = NHWC_AXIS_IN_NCHW[axis], True
        else:
            names = [self.value(i, nchw=False).name for i in inputs]
            nchw = False
        y = self.b.node("Concat", names, "concat", axis=axis)
        self.set(outputs[0], self.activation(y, o.FusedActivationFunction()), nchw=nchw)

    def average_pool(self, op, inputs, outputs) -> None:
        o = self.options(op, tflite.Pool2DOptions)
        x = self.value(inputs[0], nchw=True)
        kernel = [o.FilterHeight(), o.FilterWidth()]
        strides = [o.StrideH(), o.StrideW()]
        if kernel == list(x.shape[1:3]) and self.tensor_shape(outputs[0])[1:3] == (1, 1):
            y = self.b.node("GlobalAveragePool", [x.name], "gap")
        else:
            pads = (
                self.same_pads(x.shape, kernel, strides, [1, 1])
                if o.Padding() == tflite.Padding.SAME
                else [0] * 4
            )
            # TFLite averages over the window's pixels inside the map only
            y = self.b.node(
                "AveragePool",
                [x.name],
                "avgpool",
                kernel_shape=kernel,
                strides=strides,
                pads=pads,
                count_include_pad=0,
            )
        self.set(outputs[0], self.activation(y, o.FusedActivationFunction()), nchw=True)

    def resize_bilinear(self, op, inputs, outputs) -> None:
        o = self.options(op, tflite.ResizeBilinearOptions)
        x = self.value(inputs[0], nchw=True)
        _, out_h, out_w, channels = self.tensor_shape(outputs[0])
        if o.AlignCorners():
            mode = "align_corners"
        elif o.HalfPixelCenters():
            mode = "half_pixel"
        else:
            mode = "asymmetric"
        sizes = self.b.const(np.array([x.shape[0], channels, out_h, out_w], np.int64))
        y = self.b.node(
            "Resize",
            [x.name, "", "", sizes],
            "resize",
            mode="linear",
            coordinate_transformation_mode=mode,
        )
        self.set(outputs[0], y, nchw=True)

    # -- MediaPipe custom operators ----------------------------------------------------------
    def pool_params(self, op) -> tuple[int, int, int, int, int, int]:
        """TfLitePoolParams: padding, stride_w, stride_h, filter_w, filter_h, activation."""
        words = struct_words(op)
        if len(words) < 6:
            raise ConversionError(f"pool options of {len(words)} words (expected TfLitePoolParams)")
        return tuple(words[:6])

    def max_pool_argmax(self, op, inputs, outputs) -> None:
        padding, stride_w, stride_h, filter_w, filter_h, act = self.pool_params(op)
        x = self.value(inputs[0], nchw=True)
        _, in_h, in_w, _ = x.shape
        if act != 0 or (in_h % stride_h or in_w % stride_w) or (filter_h, filter_w) != (stride_h, stride_w):
            raise ConversionError("MaxPoolingWithArgmax2D other than non-overlapping unpadded windows")
        if padding not in (TFLITE_PADDING_SAME, TFLITE_PADDING_VALID):
            raise ConversionError(f"MaxPoolingWithArgmax2D padding {padding}")
        values, indices = self.b.node(
            "MaxPool",
            [x.name],
            "maxpool_argmax",
            outputs=2,
            kernel_shape=[filter_h, filter_w],
            strides=[stride_h, stride_w],
        )
        self.set(outputs[0], values, nchw=True)
        self.argmax[outputs[1]] = indices

    def max_unpool(self, op, inputs, outputs) -> None:
        padding, stride_w, stride_h, filter_w, filter_h, act = self.pool_params(op)
        if act != 0 or padding != TFLITE_PADDING_VALID or (filter_h, filter_w) != (stride_h, stride_w):
            raise ConversionError("MaxUnpooling2D other than non-overlapping VALID windows")
        if inputs[1] not in self.argmax:
            raise ConversionError("MaxUnpooling2D whose indices do not come from MaxPoolingWithArgmax2D")
        x = self.value(inputs[0], nchw=True)
        y = self.b.node(
            "MaxUnpool",
            [x.name, self.argmax[inputs[1]]],
            "maxunpool",
            kernel_shape=[filter_h, filter_w],
            strides=[stride_h, stride_w],
        )
        self.set(outputs[0], y, nchw=True)

    def transpose_conv_bias(self, op, inputs, outputs) -> None:
        words = struct_words(op)  # TfLiteTransposeConvParams: padding, stride_w, stride_h
        padding, stride_w, stride_h = words[:3]
        x = self.value(inputs[0], nchw=True)
        _, in_h, in_w, _ = x.shape
        kernel = self.constant(inputs[1]).astype(np.float32)  # (O, kh, kw, I)
        bias = self.constant(inputs[2]).astype(np.float32)
        _, kh, kw, _ = kernel.shape
        pads = [0, 0]
        if padding == TFLITE_PADDING_SAME:
            pads = [max(0, kh - (in_h - 1) % stride_h - 1), max(0, kw - (in_w - 1) % stride_w - 1)]
        elif padding != TFLITE_PADDING_VALID:
            raise ConversionError(f"Convolution2DTransposeBias padding {padding}")
        begin = [p // 2 for p in pads]
        end = [p - b for p, b in zip(pads, begin, strict=True)]
        y = self.b.node(
            "ConvTranspose",
            [x.name, self.b.const(kernel.transpose(3, 0, 1, 2)), self.b.const(bias)],
            "convtranspose",
            kernel_shape=[kh, kw],
            strides=[stride_h, stride_w],
            pads=[*begin, *end],
        )
        expected = (stride_h * (in_h - 1) + kh - pads[0], stride_w * (in_w - 1) + kw - pads[1])
        if self.tensor_shape(outputs[0])[1:3] != expected:
            raise ConversionError(f"Convolution2DTransposeBias output {self.tensor_shape(outputs[0])}")
        self.set(outputs[0], y, nchw=True)

    # -- dispatch --------------------------------------------------------------------------
    CUSTOM: ClassVar[dict[str, str]] = {
        "MaxPoolingWithArgmax2D": "max_pool_argmax",
        "MaxUnpooling2D": "max_unpool",
        "Convolution2DTransposeBias": "transpose_conv_bias",
    }
    UNARY: ClassVar[dict[str, str]] = {"HARD_SWISH": "HardSwish", "LOGISTIC": "Sigmoid", "RELU": "Relu"}

    def convert_op(self, op) -> None:
        code = self.model.OperatorCodes(op.OpcodeIndex())
        name = BUILTIN_NAMES.get(max(code.BuiltinCode(), code.DeprecatedBuiltinCode()))
        inputs = [int(i) for i in op.InputsAsNumpy()]
        outputs = [int(i) for i in op.OutputsAsNumpy()]
        if name == "CUSTOM" and code.CustomCode().decode() in self.CUSTOM:
            if code.Version() != 1:
                raise ConversionError(f"custom operator {code.CustomCode().decode()} v{code.Version()}")
            getattr(self, self.CUSTOM[code.CustomCode().decode()])(op, inputs, outputs)
        elif name in self.UNARY:
            self.unary(inputs, outputs, self.UNARY[name])
        elif name == "CONCATENATION":
            self.concatenation(op, inputs, outputs)
        elif name == "AVERAGE_POOL_2D":
            self.average_pool(op, inputs, outputs)
        elif name == "RESIZE_BILINEAR":
            self.resize_bilinear(op, inputs, outputs)
        else:
            super().convert_op(op)
