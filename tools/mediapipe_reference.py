"""MediaPipe's own face landmarks on a list of images: the reference for front-end parity.

Runs under a Python that has ``mediapipe`` 0.10.21 installed (a Python 3.12 virtual
environment: the product never imports mediapipe; ``tools/setup_mediapipe_reference.sh``
makes one).  Two modes:

* ``pipeline``: MediaPipe's FaceMesh solution (detector, ROI, landmark model; static image mode:
  the detector runs on every image) with ``refine_landmarks`` (the attention mesh, 478 points)
  or without (the base mesh, 468 points).  Landmarks are in source pixels (x, y); images where
  it finds no face are NaN.
* ``model``: the landmark model alone on images that already are its 192 x 192 input (the
  ``FaceLandmarkCpu`` subgraph over the whole image): 478 points in input pixels.

Writes an ``.npz`` with ``landmarks (N, P, 2)`` float32, ``presence (N,)`` (model mode) and
``files``.

Usage: ``python tools/mediapipe_reference.py {pipeline,model} OUT.npz IMAGE [IMAGE ...] [--base]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def load_rgb(path: Path) -> np.ndarray:
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise SystemExit(f"cannot read {path}")
    return np.ascontiguousarray(image[:, :, ::-1])


def pipeline_landmarks(files: list[Path], refine: bool) -> tuple[np.ndarray, np.ndarray]:
    """MediaPipe's FaceMesh graph (static image mode) on each image: landmarks (N, 478 or 468, 2)
    source px and the ROI its landmark model saw, (N, 4): center x, y px, side px, rotation rad."""
    from mediapipe.python.solution_base import SolutionBase
    from mediapipe.python.solutions import face_mesh

    count = 478 if refine else 468
    out = np.full((len(files), count, 2), np.nan, np.float32)
    rois = np.full((len(files), 4), np.nan, np.float32)
    graph = SolutionBase(
        binary_graph_path=face_mesh._BINARYPB_FILE_PATH,
        side_inputs={"num_faces": 1, "with_attention": refine, "use_prev_landmarks": False},
        calculator_params={
            "facedetectionshortrangecpu__facedetectionshortrange__facedetection__"
            "TensorsToDetectionsCalculator.min_score_thresh": 0.5
        },
        outputs=["multi_face_landmarks", "face_rects_from_detections"],
    )
    with graph:
        for i, path in enumerate(files):
            image = load_rgb(path)
            result = graph.process({"image": image})
            if not result.multi_face_landmarks:
                continue
            h, w = image.shape[:2]
            points = result.multi_face_landmarks[0].landmark
            out[i] = np.array([[p.x * w, p.y * h] for p in points], np.float32)
            rect = result.face_rects_from_detections[0]
            rois[i] = (rect.x_center * w, rect.y_center * h, rect.width * w, rect.rotation)
    return out, rois


MODEL_GRAPH = """
input_stream: "image"
input_stream: "roi"
output_stream: "landmarks"
node {
  calculator: "FaceLandmarkCpu"
  input_stream: "IMAGE:image"
  input_stream: "ROI:roi"
  input_side_packet: "WITH_ATTENTION:with_attention"
  output_stream: "LANDMARKS:landmarks"
}
"""


def model_landmarks(files: list[Path], refine: bool) -> np.ndarray:
    """(N, P, 2) input px of the landmark model on 192 x 192 images (the ROI is the whole image)."""
    import os

    import mediapipe as mp
    from mediapipe.framework.formats import rect_pb2
    from mediapipe.python._framework_bindings import resource_util

    resource_util.set_resource_dir(os.path.dirname(os.path.dirname(mp.__file__)))  # as the solutions do
    graph = mp.CalculatorGraph(graph_config=MODEL_GRAPH)
    results: list = []
    graph.observe_output_stream(
        "landmarks", lambda stream, packet: results.append(mp.packet_getter.get_proto(packet))
    )
    graph.start_run({"with_attention": mp.packet_creator.create_bool(refine)})
    count = 478 if refine else 468
    out = np.full((len(files), count, 2), np.nan, np.float32)
    for i, path in enumerate(files):
        image = load_rgb(path)
        h, w = image.shape[:2]
        roi = rect_pb2.NormalizedRect(x_center=0.5, y_center=0.5, width=1.0, height=1.0, rotation=0.0)
        stamp = mp.Timestamp(i + 1)
        before = len(results)
        graph.add_packet_to_input_stream(
            "image",
            mp.packet_creator.create_image_frame(image_format=mp.ImageFormat.SRGB, data=image).at(stamp),
        )
        graph.add_packet_to_input_stream("roi", mp.packet_creator.create_proto(roi).at(stamp))
        graph.wait_until_idle()
        if len(results) > before:
            points = results[-1].landmark
            out[i] = np.array([[p.x * w, p.y * h] for p in points], np.float32)
    graph.close()
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", choices=("pipeline", "model"))
    parser.add_argument("out", type=Path)
    parser.add_argument("images", type=Path, nargs="+")
    parser.add_argument("--base", action="store_true", help="the base mesh (468 points) instead of attention")
    args = parser.parse_args(argv)
    extra = {}
    if args.mode == "pipeline":
        landmarks, extra["rois"] = pipeline_landmarks(args.images, refine=not args.base)
    else:
        landmarks = model_landmarks(args.images, refine=not args.base)
    np.savez(args.out, landmarks=landmarks, files=np.array([str(f) for f in args.images]), **extra)
    found = int(np.isfinite(landmarks[:, 0, 0]).sum())
    print(f"{args.out}: {found}/{len(args.images)} faces, {landmarks.shape[1]} points")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
