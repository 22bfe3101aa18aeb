"""onnxruntime sessions for the networks the engine runs (face detector, FaceMesh, ...)."""
