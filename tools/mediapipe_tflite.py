"""Convert MediaPipe's face graphs from TFLite to ONNX, custom operators included (build time only).

tflite2onnx converts neither float16 weights (``DEQUANTIZE`` of constants) nor MediaPipe's
custom operators.  The face landmark graphs use a small operator set, so this converter walks
the flatbuffer (the ``tflite`` package) and emits one ONNX node group per operator:

* ``CONV_2D``, ``DEPTHWISE_CONV_2D``, ``MAX_POOL_2D``, ``PAD``, ``ADD``, ``MUL``, ``PRELU``
  (as the exact identity ``x + (a - 1) * min(x, 0)``, which onnxruntime runs faster),
  ``RESHAPE``, ``STRIDED_SLICE``; constant ``DEQUANTIZE`` is folded to float32.
* ``Landmarks2TransformMatrix`` (v2), ``TransformTensorBilinear`` (v2) and
  ``TransformLandmarks`` (v2), as documented in MediaPipe's
  ``mediapipe/util/tflite/operations``: the attention mesh computes an affine crop of a feature
  map around the lips and each eye from its own coarse landmarks, refines the points there, and
  maps them back.  The crop is an ONNX ``GridSample`` (bilinear, corners aligned, zero outside
  the map, as the operator's kernel).

Feature maps (4-D tensors) are NCHW inside the ONNX graph and are transposed back to TFLite's
NHWC wherever a layout-dependent operator (reshape, slice, graph output) reads them; the
graph's image input stays NHWC-free: ``(1, 3, H, W)`` float32.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import onnx
import tflite
from flatbuffers import flexbuffers
from mediapipe_custom_ops import ConversionError, MediaPipeCustomOps  # beside this script
from onnx import TensorProto, helper, numpy_helper

OPSET = 18
NHWC_TO_NCHW = (0, 3, 1, 2)
NCHW_TO_NHWC = (0, 2, 3, 1)
TFLITE_DTYPES = {
    tflite.TensorType.FLOAT32: np.float32,
    tflite.TensorType.FLOAT16: np.float16,
    tflite.TensorType.INT32: np.int32,
    tflite.TensorType.INT64: np.int64,
}
ACTIVATIONS = {
    tflite.ActivationFunctionType.NONE: None,
    tflite.ActivationFunctionType.RELU: "Relu",
}
BUILTIN_NAMES = {v: k for k, v in tflite.BuiltinOperator.__dict__.items() if not k.startswith("_")}


@dataclass
class Value:
    """An ONNX value standing for a TFLite tensor: its name, TFLite shape and whether it is
    stored NCHW (a 4-D feature map) in the ONNX graph."""

    name: str
    shape: tuple[int, ...]
    nchw: bool = False


@dataclass
class Builder:
    """The ONNX graph being written."""

    nodes: list = field(default_factory=list)
    initializers: list = field(default_factory=list)
    counter: int = 0

    def fresh(self, hint: str) -> str:
        self.counter += 1
        return f"{hint}__{self.counter}"

    def const(self, array: np.ndarray, hint: str = "const") -> str:
        name = self.fresh(hint)
        self.initializers.append(numpy_helper.from_array(np.array(array, copy=True, order="C"), name))
        return name

    def node(self, op: str, inputs: list[str], hint: str, outputs: int = 1, **attrs) -> list[str] | str:
        names = [self.fresh(hint) for _ in range(outputs)]
        self.nodes.append(helper.make_node(op, inputs, names, **attrs))
        return names[0] if outputs == 1 else names


class Converter(MediaPipeCustomOps):
    """One TFLite subgraph -> one ONNX model."""

    def __init__(self, buffer: bytes):
        self.model = tflite.Model.GetRootAsModel(buffer, 0)
        if self.model.SubgraphsLength() != 1:
            raise ConversionError("only single-subgraph models are supported")
        self.graph = self.model.Subgraphs(0)
        self.b = Builder()
        self.values: dict[int, Value] = {}
        self.constants: dict[int, np.ndarray] = {}

    # -- tensors ---------------------------------------------------------------------------
    def tensor_shape(self, index: int) -> tuple[int, ...]:
        t = self.graph.Tensors(index)
        return tuple(int(v) for v in t.ShapeAsNumpy()) if t.ShapeLength() else ()

    def constant(self, index: int) -> np.ndarray | None:
        """The tensor's constant data (float16 widened later by DEQUANTIZE), or None."""
        if index in self.constants:
            return self.constants[index]
        t = self.graph.Tensors(index)
        data = self.model.Buffers(t.Buffer()).DataAsNumpy()
        if isinstance(data, int) or data.size == 0:
            return None
        dtype = TFLITE_DTYPES.get(t.Type())
        if dtype is None:
            raise ConversionError(f"tensor {t.Name().decode()}: unsupported type {t.Type()}")
        array = np.frombuffer(data.tobytes(), dtype).reshape(self.tensor_shape(index))
        self.constants[index] = array
        return array

    def value(self, index: int, nchw: bool | None = None) -> Value:
        """The ONNX value of tensor ``index``; ``nchw`` asks for a layout (a transpose if needed)."""
        if index not in self.values:
            array = self.constant(index)
            if array is None:
                raise ConversionError(f"tensor {index} is read before it is written")
            self.values[index] = Value(self.b.const(array.astype(np.float32)), array.shape)
        v = self.values[index]
        if nchw is None or len(v.shape) != 4 or v.nchw == nchw:
            return v
        perm = NHWC_TO_NCHW if nchw else NCHW_TO_NHWC
        return Value(self.b.node("Transpose", [v.name], "transpose", perm=list(perm)), v.shape, nchw)

    def feature_const(self, index: int) -> str:
        """A constant operand of a feature-map op, broadcastable against NCHW."""
        array = self.constant(index)
        if array is None:
            return self.value(index, nchw=True).name
        array = array.astype(np.float32)
        if array.ndim == 4:
            array = array.transpose(NHWC_TO_NCHW)
        elif array.ndim in (1, 3) and array.size > 1:
            array = np.moveaxis(array.reshape(-1, array.shape[-1]), -1, 0).reshape(array.shape[-1], -1, 1)
            if array.shape[1] != 1:
                raise ConversionError("a per-position constant on a feature map is not supported")
        return self.b.const(array)

    # -- operators -------------------------------------------------------------------------
    def options(self, op, cls):
        table = op.BuiltinOptions()
        opts = cls()
        opts.Init(table.Bytes, table.Pos)
        return opts

    def activation(self, name: str, code: int) -> str:
        if code not in ACTIVATIONS:
            raise ConversionError(f"fused activation {code} is not supported")
        kind = ACTIVATIONS[code]
        return name if kind is None else self.b.node(kind, [name], kind.lower())

    def same_pads(self, shape_nhwc, kernel, strides, dilations) -> list[int]:
        pads = []
        for size, k, s, d in zip(shape_nhwc[1:3], kernel, strides, dilations, strict=True):
            out = -(-size // s)
            total = max((out - 1) * s + (k - 1) * d + 1 - size, 0)
            pads.append((total // 2, total - total // 2))
        return [pads[0][0], pads[1][0], pads[0][1], pads[1][1]]

    def conv(self, op, inputs, outputs, depthwise: bool) -> None:
        cls = tflite.DepthwiseConv2DOptions if depthwise else tflite.Conv2DOptions
        o = self.options(op, cls)
        x = self.value(inputs[0], nchw=True)
        kernel = self.constant(inputs[1]).astype(np.float32)
        if depthwise:  # (1, kh, kw, C*M) -> (C*M, 1, kh, kw)
            weight = kernel.transpose(3, 0, 1, 2)
            group = x.shape[3]
        else:  # (O, kh, kw, I) -> (O, I, kh, kw)
            weight = kernel.transpose(0, 3, 1, 2)
            group = 1
        strides = [o.StrideH(), o.StrideW()]
        dilations = [o.DilationHFactor(), o.DilationWFactor()]
        ksize = list(weight.shape[2:])
        pads = (
            self.same_pads(x.shape, ksize, strides, dilations)
            if o.Padding() == tflite.Padding.SAME
            else [0, 0, 0, 0]
        )
        ins = [x.name, self.b.const(weight)]
        if len(inputs) > 2 and inputs[2] >= 0:
            ins.append(self.b.const(self.constant(inputs[2]).astype(np.float32)))
        y = self.b.node(
            "Conv",
            ins,
            "conv",
            strides=strides,
            dilations=dilations,
            pads=pads,
            group=group,
            kernel_shape=ksize,
        )
        self.set(outputs[0], self.activation(y, o.FusedActivationFunction()), nchw=True)

    def max_pool(self, op, inputs, outputs) -> None:
        o = self.options(op, tflite.Pool2DOptions)
        x = self.value(inputs[0], nchw=True)
        kernel = [o.FilterHeight(), o.FilterWidth()]
        strides = [o.StrideH(), o.StrideW()]
        pads = (
            self.same_pads(x.shape, kernel, strides, [1, 1])
            if o.Padding() == tflite.Padding.SAME
            else [0] * 4
        )
        y = self.b.node("MaxPool", [x.name], "maxpool", kernel_shape=kernel, strides=strides, pads=pads)
        self.set(outputs[0], self.activation(y, o.FusedActivationFunction()), nchw=True)

    def binary(self, op, inputs, outputs, kind: str) -> None:
        cls = tflite.AddOptions if kind == "Add" else tflite.MulOptions
        o = self.options(op, cls)
        shape = self.tensor_shape(outputs[0])
        if len(shape) == 4:
            operands = [
                self.value(i, nchw=True).name if self.constant(i) is None else self.feature_const(i)
                for i in inputs
            ]
            nchw = True
        else:
            operands = [self.value(i, nchw=False).name for i in inputs]
            nchw = False
        y = self.b.node(kind, operands, kind.lower())
        self.set(outputs[0], self.activation(y, o.FusedActivationFunction()), nchw=nchw)

    def prelu(self, inputs, outputs) -> None:
        x = self.value(inputs[0], nchw=True)
        alpha = self.constant(inputs[1]).astype(np.float32)
        slope = self.b.const((alpha.reshape(-1, alpha.shape[-1]).transpose(1, 0) - 1.0).reshape(-1, 1, 1))
        if alpha.reshape(-1, alpha.shape[-1]).shape[0] != 1:
            raise ConversionError("PRELU with a per-position slope is not supported")
        zero = self.b.const(np.zeros((), np.float32))
        negative = self.b.node("Min", [x.name, zero], "prelu_min")
        y = self.b.node("Add", [x.name, self.b.node("Mul", [negative, slope], "prelu_mul")], "prelu")
        self.set(outputs[0], y, nchw=True)

    def pad(self, inputs, outputs) -> None:
        x = self.value(inputs[0], nchw=True)
        paddings = self.constant(inputs[1]).astype(np.int64)  # (4, 2) NHWC
        nchw = paddings[list(NHWC_TO_NCHW)]
        pads = self.b.const(np.concatenate([nchw[:, 0], nchw[:, 1]]).astype(np.int64))
        self.set(outputs[0], self.b.node("Pad", [x.name, pads], "pad", mode="constant"), nchw=True)

    def reshape(self, inputs, outputs) -> None:
        x = self.value(inputs[0], nchw=False)
        shape = self.b.const(np.asarray(self.tensor_shape(outputs[0]), np.int64))
        self.set(outputs[0], self.b.node("Reshape", [x.name, shape], "reshape"), nchw=False)

    def strided_slice(self, op, inputs, outputs) -> None:
        o = self.options(op, tflite.StridedSliceOptions)
        if o.EllipsisMask() or o.NewAxisMask() or o.ShrinkAxisMask():
            raise ConversionError("STRIDED_SLICE masks other than begin/end are not supported")
        x = self.value(inputs[0], nchw=False)
        begin, end, strides = (self.constant(i).astype(np.int64) for i in inputs[1:4])
        shape = np.asarray(x.shape, np.int64)
        begin = np.where([(o.BeginMask() >> a) & 1 for a in range(len(shape))], 0, begin)
        end = np.where([(o.EndMask() >> a) & 1 for a in range(len(shape))], shape, end)
        args = [
            x.name,
            self.b.const(begin),
            self.b.const(end),
            self.b.const(np.arange(len(shape), dtype=np.int64)),
        ]
        args.append(self.b.const(strides))
        self.set(outputs[0], self.b.node("Slice", args, "slice"), nchw=False)

    def dequantize(self, inputs, outputs) -> None:
        array = self.constant(inputs[0])
        if array is None:
            raise ConversionError("DEQUANTIZE of a non-constant tensor is not supported")
        self.constants[outputs[0]] = array.astype(np.float32)

    # -- driver ----------------------------------------------------------------------------
    def set(self, index: int, name: str, nchw: bool) -> None:
        self.values[index] = Value(
            name, self.tensor_shape(index), nchw and len(self.tensor_shape(index)) == 4
        )

    def convert_op(self, op) -> None:
        code = self.model.OperatorCodes(op.OpcodeIndex())
        builtin = max(code.BuiltinCode(), code.DeprecatedBuiltinCode())
        name = BUILTIN_NAMES.get(builtin, str(builtin))
        inputs = [int(i) for i in op.InputsAsNumpy()]
        outputs = [int(i) for i in op.OutputsAsNumpy()]
        if name == "CUSTOM":
            custom = code.CustomCode().decode()
            params = flexbuffers.Loads(bytes(op.CustomOptionsAsNumpy())) if op.CustomOptionsLength() else {}
            handler = {
                "Landmarks2TransformMatrix": self.landmarks_to_transform_matrix,
                "TransformTensorBilinear": self.transform_tensor_bilinear,
                "TransformLandmarks": self.transform_landmarks,
            }.get(custom)
            if handler is None or code.Version() != 2:
                raise ConversionError(f"custom operator {custom} v{code.Version()} is not supported")
            handler(params, inputs, outputs)
        elif name == "CONV_2D":
            self.conv(op, inputs, outputs, depthwise=False)
        elif name == "DEPTHWISE_CONV_2D":
            self.conv(op, inputs, outputs, depthwise=True)
        elif name == "MAX_POOL_2D":
            self.max_pool(op, inputs, outputs)
        elif name in ("ADD", "MUL"):
            self.binary(op, inputs, outputs, name.capitalize())
        elif name == "PRELU":
            self.prelu(inputs, outputs)
        elif name == "PAD":
            self.pad(inputs, outputs)
        elif name == "RESHAPE":
            self.reshape(inputs, outputs)
        elif name == "STRIDED_SLICE":
            self.strided_slice(op, inputs, outputs)
        elif name == "DEQUANTIZE":
            self.dequantize(inputs, outputs)
        else:
            raise ConversionError(f"operator {name} is not supported")

    def convert(self, input_name: str = "input") -> onnx.ModelProto:
        g = self.graph
        if g.InputsLength() != 1:
            raise ConversionError("only single-input models are supported")
        index = int(g.Inputs(0))
        shape = self.tensor_shape(index)  # (1, H, W, 3)
        self.values[index] = Value(input_name, shape, nchw=True)
        for i in range(g.OperatorsLength()):
            self.convert_op(g.Operators(i))
        outputs = []
        for i in range(g.OutputsLength()):
            out = int(g.Outputs(i))
            v = self.value(out, nchw=False)
            name = g.Tensors(out).Name().decode()
            self.b.nodes.append(helper.make_node("Identity", [v.name], [name]))
            outputs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, list(v.shape)))
        nchw_shape = [shape[0], shape[3], shape[1], shape[2]]
        graph = helper.make_graph(
            self.b.nodes,
            "mediapipe",
            [helper.make_tensor_value_info(input_name, TensorProto.FLOAT, nchw_shape)],
            outputs,
            self.b.initializers,
        )
        model = helper.make_model(
            graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="facepersona"
        )
        model.ir_version = 8
        onnx.checker.check_model(model)
        return model


def convert_file(path: Path, input_name: str = "input") -> onnx.ModelProto:
    """The ONNX model of the TFLite file ``path`` (input ``(1, 3, H, W)`` float32, outputs as
    the TFLite graph names and shapes them)."""
    return Converter(Path(path).read_bytes()).convert(input_name)
