"""Every command README.md and docs/ show is one the product accepts.

Commands are collected from fenced shell blocks and inline code spans (``facepersona ...``,
``python -m ml_backend.cli ...``, ``blender -b -c facepersona ...``, ``python tools/...``,
``make ...``).  A ``facepersona`` command is parsed by the real parser (the Blender verbs by
the batch parser), so an option the docs show and the product lacks fails here; synopsis
brackets (``[--frames SPEC]``) are dropped first.  ``tools/`` scripts answer ``--help``; ``make``
targets exist (``make -n``).  The batch verbs run for real exactly as docs/extension.md writes
them, on stand-in files of the names it uses, a Live Link ``.csv`` take included.  ``--help``
works on every verb.
"""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO

DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
FENCE = re.compile(r"```[a-z]*\n(.*?)```", re.S)
INLINE = re.compile(r"`([^`\n]+)`")
COMMAND = re.compile(
    r"^(?:\$ )?(?:\.venv/bin/)?(?:python -m ml_backend\.cli|facepersona|blender -b -c facepersona"
    r"|python tools/\S+\.py|make)(?:\s|$)"
)
SYNOPSIS = re.compile(r"\s*\[[^\]]*\]")


def documented_commands() -> list[tuple[str, str]]:
    """``(file name, command)`` for every command line the docs show (comments dropped)."""
    found = []
    for path in DOCS:
        text = path.read_text()
        lines = [line for block in FENCE.findall(text) for line in block.splitlines()]
        lines += INLINE.findall(FENCE.sub("", text))
        for line in lines:
            command = line.split(" #")[0].strip()
            if COMMAND.match(command):
                found.append((path.name, SYNOPSIS.sub("", command)))
    return sorted(set(found))


def facepersona_argv(command: str) -> list[str] | None:
    """The ``facepersona`` arguments of ``command`` (None for other programs)."""
    tokens = shlex.split(command.removeprefix("$ "))
    for prefix in (["python", "-m", "ml_backend.cli"], ["blender", "-b", "-c", "facepersona"]):
        if tokens[: len(prefix)] == prefix:
            return tokens[len(prefix) :]
    if tokens[0] in ("facepersona", ".venv/bin/facepersona"):
        return tokens[1:]
    if tokens[0] == ".venv/bin/python" and tokens[1:3] == ["-m", "ml_backend.cli"]:
        return tokens[3:]
    return None


COMMANDS = documented_commands()


def test_the_docs_show_commands() -> None:
    assert len(COMMANDS) >= 20, COMMANDS


@pytest.mark.parametrize(("doc", "command"), COMMANDS, ids=[f"{d}: {c}"[:90] for d, c in COMMANDS])
def test_a_documented_command_is_accepted(doc: str, command: str) -> None:
    from ml_backend.cli import build_parser
    from ml_backend.cli.verbs import BLENDER_VERBS

    argv = facepersona_argv(command)
    tokens = shlex.split(command.removeprefix("$ "))
    if argv is None and tokens[0] == "make":
        run = subprocess.run(["make", "-n", *tokens[1:]], cwd=REPO, capture_output=True, text=True)
        assert run.returncode == 0, f"{doc}: `{command}`: {run.stderr}"
        return
    if argv is None:
        script = next(t for t in tokens if t.startswith("tools/"))
        run = subprocess.run([sys.executable, script, "--help"], cwd=REPO, capture_output=True, text=True)
        assert run.returncode == 0, f"{doc}: `{command}`: {run.stderr[-400:]}"
        return
    if not argv:
        return  # the program named in prose
    parser = build_parser()
    if argv[0].startswith("-"):  # `facepersona --help`
        with pytest.raises(SystemExit) as done:
            parser.parse_args(argv)
        assert done.value.code == 0, f"{doc}: `{command}` is refused"
        return
    verbs = {a.dest: a for a in parser._actions if a.dest == "verb"}
    known = set(verbs["verb"].choices)
    assert argv[0] in known, f"{doc}: `{command}`: no verb {argv[:1]}; verbs: {sorted(known)}"
    if len(argv) == 1:
        return  # the verb named in prose
    try:
        if argv[0] in BLENDER_VERBS:
            pytest.importorskip("bpy")
            from facepersona_addon.batch import build_parser as batch_parser

            batch_parser().parse_args(argv)
        else:
            parser.parse_args(argv)
    except SystemExit as error:
        if not (error.code == 0 and "--help" in argv):
            pytest.fail(f"{doc}: `{command}` is refused (exit {error.code})")


def _verbs() -> list[list[str]]:
    from ml_backend.cli import build_parser

    out = []
    for action in build_parser()._actions:
        if action.dest != "verb":
            continue
        for name, sub in action.choices.items():
            out.append([name])
            for inner in sub._actions:
                if getattr(inner, "choices", None) and inner.dest == "bench":
                    out += [[name, child] for child in inner.choices]
    return out


@pytest.mark.parametrize("verb", _verbs(), ids=" ".join)
def test_help_works_on_every_verb(verb: list[str]) -> None:
    from ml_backend.cli.verbs import BLENDER_VERBS

    if verb[0] in BLENDER_VERBS:
        pytest.importorskip("bpy")
    run = subprocess.run(
        [sys.executable, "-m", "ml_backend.cli", *verb, "--help"], cwd=REPO, capture_output=True, text=True
    )
    assert run.returncode == 0 and "usage" in run.stdout.lower(), run.stderr[-400:]


@pytest.fixture(scope="module")
def stand_ins(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with the files docs/extension.md's commands name: a persona, a motion, a Live
    Link take of it and the rigs."""
    from ml_backend.formats import livelink
    from ml_backend.formats import motion as motion_format
    from ml_backend.formats import persona as persona_format
    from ml_backend.personalize.feedforward import persona_from_output
    from ml_backend.template import load as load_template

    root = tmp_path_factory.mktemp("documented")
    template = load_template()
    persona_format.save(persona_from_output(template, None, {"frames_used": []}), root / "p.fpersona")
    frames = 12
    weights = np.zeros((frames, template.num_blendshapes), np.float32)
    weights[:, template.index("jawOpen")] = np.linspace(0, 1, frames)
    motion = motion_format.Motion(
        names=template.names,
        weights=weights,
        rotation=np.zeros((frames, 3), np.float32),
        translation=np.zeros((frames, 3), np.float32),
        sh=np.zeros((frames, 27), np.float32),
        fps=30.0,
        frames=np.arange(frames),
    )
    motion_format.save(motion, root / "take.npz")
    livelink.write_csv(motion, root / "take.csv")
    (root / "sample_rigs").mkdir()
    shutil.copy(REPO / "sample_rigs" / "cc4_head.blend", root / "sample_rigs" / "cc4_head.blend")
    shutil.copy(REPO / "sample_rigs" / "stylized_head.blend", root / "rig.blend")
    (root / ".venv" / "bin").mkdir(parents=True)
    (root / ".venv" / "bin" / "facepersona").symlink_to(Path(sys.executable).parent / "facepersona")
    return root


BATCH_RUNS = [c for d, c in COMMANDS if d == "extension.md" and c.startswith(".venv/bin/facepersona")]


@pytest.mark.blender
@pytest.mark.parametrize("command", BATCH_RUNS)
def test_the_batch_commands_run_as_written(stand_ins: Path, command: str) -> None:
    run = subprocess.run(shlex.split(command), cwd=stand_ins, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-800:]
    out = shlex.split(command)[shlex.split(command).index("--out") + 1]
    assert (stand_ins / out).stat().st_size > 0
    (stand_ins / out).unlink()


@pytest.mark.blender
@pytest.mark.parametrize("verb", ["blend", "retarget"])
def test_a_live_link_take_is_a_motion_for_every_motion_verb(stand_ins: Path, verb: str) -> None:
    rig = ["--persona", "p.fpersona"] if verb == "blend" else ["--rig", "rig.blend"]
    out = f"csv_{verb}.blend"
    command = [".venv/bin/facepersona", verb, "--motion", "take.csv", *rig, "--out", out]
    run = subprocess.run(command, cwd=stand_ins, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-800:]
    assert (stand_ins / out).stat().st_size > 0
