"""The one table of ``facepersona`` verbs: each verb's name, the module that holds it, its help.

A verb module has ``configure(parser)``, which adds the verb's options, and ``command(args) ->
int``, which runs it; an optional ``DESCRIPTION`` is the verb's ``--help`` text.  Modules are
imported only to build the parser: heavy libraries (onnxruntime, torch, bpy) are imported inside
``command``, so ``--help`` stays fast.  ``bench`` is a verb group: its sub-verbs are listed in
:data:`BENCHES` and registered the same way.
"""

from __future__ import annotations

import argparse
import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class Verb:
    """One verb: its name, the module with its ``configure`` / ``command``, its one-line help."""

    name: str
    module: str
    help: str
    blender: bool = False
    """Runs in a Python with bpy (``blender_bridge``): every argument after the verb is the
    Blender side's, ``--help`` included."""


VERBS: tuple[Verb, ...] = (
    Verb("template", "ml_backend.cli.template", "inspect / export the template face model"),
    Verb(
        "analyze",
        "ml_backend.cli.analyze",
        "detect the face, landmarks, crops and parsing maps in a video, image folder or image",
    ),
    Verb(
        "blend",
        "ml_backend.cli.blender_bridge",
        "write a .blend: persona object, shape keys, dynamic-albedo material, animation",
        blender=True,
    ),
    Verb(
        "retarget",
        "ml_backend.cli.blender_bridge",
        "retarget a motion onto a rig .blend's shape keys as a new action",
        blender=True,
    ),
    Verb(
        "generate-keys",
        "ml_backend.cli.blender_bridge",
        "give a head mesh in a .blend the persona's ARKit shape keys (deformation transfer)",
        blender=True,
    ),
    Verb("train", "ml_backend.cli.train", "train ModelNet + TrackNet on the synthetic corpus, export ONNX"),
    Verb("export", "ml_backend.cli.export", "export a training checkpoint to ONNX (+ parity check)"),
    Verb("bench", "ml_backend.cli.bench", "benchmarks"),
    Verb(
        "personalize",
        "ml_backend.cli.personalize",
        "ModelNet over selected frames -> a persona (feed-forward)",
    ),
    Verb("track", "ml_backend.cli.track", "the landmark expression solve over a whole video -> a motion"),
    Verb(
        "export-motion",
        "ml_backend.cli.export_motion",
        "motion -> Live Link Face CSV; persona -> OBJ (+ albedo PNG)",
    ),
    Verb(
        "train-personalization",
        "ml_backend.cli.finetune",
        "fine-tune ModelNet + TrackNet on one person's frames (self-supervised, bounded in time)",
    ),
    Verb("demo", "ml_backend.cli.demo", "the main job end to end on the embedded sample (make demo)"),
    Verb(
        "preview",
        "ml_backend.cli.preview",
        "input beside the persona at the tracked pose and expression (mp4)",
    ),
    Verb(
        "clean",
        "ml_backend.cli.clean",
        "show a work folder's size by part and remove what a finished take no longer needs",
    ),
)
"""Every verb, in the order ``facepersona --help`` lists them."""

BENCHES: tuple[Verb, ...] = (
    Verb("table1", "ml_backend.bench.table1", "the paper's Table 1 (ablation) on a held-out synthetic set"),
    Verb(
        "engine",
        "ml_backend.bench.engine",
        "one table: analyze fps, personalize / fine-tune time and gain, tracking ms/frame and NME",
    ),
    Verb(
        "expressions",
        "ml_backend.bench.expressions",
        "tracked expression weights vs the truth on Cycles renders of unseen identities",
    ),
    Verb(
        "real",
        "ml_backend.bench.real_clips",
        "tracking on real clips against labels made by eye (docs/real_clips.md)",
    ),
    Verb(
        "texture",
        "ml_backend.bench.texture",
        "photometric error at held-out frames: the net's albedo vs the texture baked from frames",
    ),
    Verb(
        "neutral",
        "ml_backend.bench.neutral",
        "the persona's neutral against the truth on the Cycles expression set",
    ),
    Verb(
        "analyze",
        "ml_backend.bench.analyze",
        "the video front end: model latency, analyze fps, peak memory on long 1080p videos",
    ),
    Verb(
        "nets",
        "ml_backend.bench.nets",
        "latency of the shipped ONNX nets against a plain ResNet-18 at 224 px",
    ),
    Verb(
        "render",
        "ml_backend.bench.render",
        "the differentiable renderer: raster, forward, forward + backward time and memory",
    ),
    Verb(
        "train-step",
        "ml_backend.bench.train_step",
        "training step time per Table 1 row, float32 against bf16",
    ),
    Verb(
        "blender",
        "ml_backend.bench.blender",
        "the Blender side: build a persona object, key a 10-minute motion, retarget it",
    ),
    Verb(
        "soak",
        "ml_backend.bench.soak",
        "a long take through analyze, personalize, track and blend; an analysis killed and resumed",
    ),
)
"""The ``bench`` sub-verbs, in the order ``facepersona bench --help`` lists them."""

BLENDER_VERBS: frozenset[str] = frozenset(verb.name for verb in VERBS if verb.blender)


def add_verbs(subparsers: argparse._SubParsersAction, table: tuple[Verb, ...]) -> None:
    """Add a sub-parser per verb of ``table``: its module configures it, its ``command`` runs it."""
    for verb in table:
        module = importlib.import_module(verb.module)
        description = verb.help if verb.blender else getattr(module, "DESCRIPTION", None)
        parser = subparsers.add_parser(
            verb.name, help=verb.help, description=description, add_help=not verb.blender
        )
        module.configure(parser)
        if hasattr(module, "command"):
            parser.set_defaults(func=module.command)
