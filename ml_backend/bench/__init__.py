"""The benchmarks, each a ``facepersona bench`` sub-verb (``ml_backend.cli.verbs.BENCHES``):
``engine`` (speed and the sample's figures), ``table1`` (the paper's ablation), ``expressions``
(Cycles renders), ``real`` (real clips, ``real_clips.py``), ``texture``, ``neutral``.  They run
the whole chain, so they sit above every stage, beside ``cli/``."""
