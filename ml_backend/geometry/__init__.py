"""Shared geometry below the stages: the landmark fit of a face model to the 468 landmarks
(``fitting``: weights + pose, and the rigid refit), the landmark lift (``landmark_lift``) and its
FaceMesh calibration (``lift_calibration``).  Used by tracking, personalization and training
alike; imports no stage."""
