"""Training of ModelNet + TrackNet (paper sections 3.4 and 4) on a synthetic corpus (torch).

Training-only: nothing here is imported by ``import ml_backend`` or by inference.  Modules:
``losses`` (eq. 3-8), ``corpus`` (synthetic identities and frames), ``compose`` (nets +
template + renderer -> reconstructions and loss terms), ``checkpoint`` (safetensors),
``loop`` (two-stage training, DDP), ``logs`` (CSV + loss-curve PNG), ``cli`` (verbs).
"""
