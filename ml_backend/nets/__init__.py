"""ModelNet and TrackNet (paper sections 3.2-3.3), their configuration and ONNX export.

``config`` is plain Python (no torch); ``modelnet``, ``tracknet``, ``blocks`` and ``export``
import torch and are training-only: inference runs the exported ONNX files through
onnxruntime.  Importing this package imports nothing heavy.
"""
