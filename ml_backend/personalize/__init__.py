"""Analysis -> Persona: ModelNet feed-forward (``feedforward``), the landmark lift and its calibration, fine-tuning (``finetune``)."""
