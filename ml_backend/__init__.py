"""FacePersona engine: personalized face models (Chaudhuri et al., ECCV 2020) without bpy.

This package never imports ``bpy``.  numpy and onnxruntime serve inference;
torch is imported lazily by the training modules only.
"""

__version__ = "0.1.0"
