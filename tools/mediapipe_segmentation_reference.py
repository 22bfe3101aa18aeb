"""MediaPipe 0.10.21's own run of a segmentation .tflite on given images (parity reference).

Runs in the Python 3.12 environment of ``tools/setup_mediapipe_reference.sh`` (the product never
imports mediapipe): a MediaPipe graph of ``TensorConverterCalculator`` (uint8 -> [0, 1], up to
4 channels, as the hair graph's ``TfLiteConverterCalculator``), ``InferenceCalculator`` with
MediaPipe's custom-operator resolver (``TfLiteCustomOpResolverCalculator``: the real
``MaxPoolingWithArgmax2D``, ``MaxUnpooling2D`` and ``Convolution2DTransposeBias`` kernels) and
``TensorsToFloatsCalculator``, so the model's raw output tensor comes back.

Usage: ``.venv-mediapipe/bin/python tools/mediapipe_segmentation_reference.py MODEL.tflite
IN.npy OUT.npy``: IN ``(N, H, W, C)`` uint8 at the model's input size (C = 3 or 4), OUT
``(N, H, W, K)`` float32, the model's output tensor for each image.
"""

from __future__ import annotations

import sys

import mediapipe as mp
import mediapipe.calculators.tensor.inference_calculator_pb2  # registers the options
import mediapipe.calculators.tensor.tensor_converter_calculator_pb2
import numpy as np
from google.protobuf import text_format
from mediapipe.framework import calculator_pb2
from mediapipe.python import packet_creator, packet_getter

GRAPH = """
input_stream: "image"
output_stream: "floats"
node {{
  calculator: "TensorConverterCalculator"
  input_stream: "IMAGE:image"
  output_stream: "TENSORS:tensors"
  options: {{ [mediapipe.TensorConverterCalculatorOptions.ext] {{
    zero_center: false max_num_channels: {channels} }} }}
}}
node {{ calculator: "TfLiteCustomOpResolverCalculator" output_side_packet: "OP_RESOLVER:op_resolver" }}
node {{
  calculator: "InferenceCalculator"
  input_stream: "TENSORS:tensors"
  output_stream: "TENSORS:output"
  input_side_packet: "OP_RESOLVER:op_resolver"
  options: {{ [mediapipe.InferenceCalculatorOptions.ext] {{
    model_path: "{model}" delegate {{ tflite {{}} }} }} }}
}}
node {{ calculator: "TensorsToFloatsCalculator" input_stream: "TENSORS:output" output_stream: "FLOATS:floats" }}
"""


def run(model: str, images: np.ndarray) -> np.ndarray:
    """The model's output for each ``(H, W, C)`` uint8 image, ``(N, H, W, K)`` float32."""
    n, h, w, channels = images.shape
    config = text_format.Parse(
        GRAPH.format(channels=channels, model=model), calculator_pb2.CalculatorGraphConfig()
    )
    graph = mp.CalculatorGraph(graph_config=config)
    outputs: list[np.ndarray] = []
    graph.observe_output_stream(
        "floats", lambda _, packet: outputs.append(np.array(packet_getter.get_float_list(packet), np.float32))
    )
    graph.start_run()
    image_format = mp.ImageFormat.SRGBA if channels == 4 else mp.ImageFormat.SRGB
    for i in range(n):
        frame = packet_creator.create_image_frame(
            image_format=image_format, data=np.ascontiguousarray(images[i])
        )
        graph.add_packet_to_input_stream("image", frame.at(i))
    graph.close()
    return np.stack(outputs).reshape(n, h, w, -1)


def main(argv: list[str]) -> int:
    model, source, target = argv
    np.save(target, run(model, np.load(source)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
