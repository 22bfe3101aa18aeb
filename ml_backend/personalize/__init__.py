"""Analysis -> Persona: ModelNet feed-forward (``feedforward``) with the landmark lift (``ml_backend.geometry``), fine-tuning (``finetune``)."""
