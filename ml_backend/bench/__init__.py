"""The benchmarks, each a ``facepersona bench`` sub-verb (``ml_backend.cli.verbs.BENCHES``):
``engine`` (speed and the sample's figures), ``table1`` (the paper's ablation), ``expressions``
(Cycles renders), ``real`` (real clips, ``real_clips.py``), ``texture``, ``neutral``; the speed benchmarks ``analyze`` (the front end), ``nets``,
``render``, ``train-step``, ``blender`` (its bpy side in ``facepersona_addon/bench_blender.py``)
and ``soak`` (a long take).  They run
the whole chain, so they sit above every stage, beside ``cli/``."""
