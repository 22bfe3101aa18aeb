"""A peer tracker's weights (MediaPipe's Face Landmarker) scored beside FacePersona's: the file
format, the peer tool's tables, and the benches' peer rows on the same frames."""

from __future__ import annotations

import importlib.util
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from ml_backend.errors import FormatError, InputError
from ml_backend.formats import peer_weights
from ml_backend.formats.npzio import write_npy_member
from ml_backend.formats.peer_weights import PeerWeights, clip_key, identity_key

REPO = Path(__file__).resolve().parents[1]
NAMES = ("_neutral", "eyeBlinkLeft", "eyeBlinkRight", "jawOpen")


def _tool():
    spec = importlib.util.spec_from_file_location("peer_mediapipe", REPO / "tools" / "peer_mediapipe.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_file_round_trips_and_is_validated(tmp_path: Path) -> None:
    weights = np.array([[0.1, 0.2, 0.3, 0.4], [np.nan] * 4], np.float32)
    path = peer_weights.save(PeerWeights("test peer", NAMES, {clip_key("a"): weights}), tmp_path / "p.npz")
    loaded = peer_weights.load(path)
    assert loaded.source == "test peer" and loaded.names == NAMES
    np.testing.assert_array_equal(loaded.items[clip_key("a")], weights)
    mapped = loaded.for_channels(clip_key("a"), ["jawOpen", "mouthPucker", "eyeBlinkLeft"])
    np.testing.assert_allclose(mapped[0], [0.4, 0.0, 0.2], rtol=1e-6)
    assert np.isnan(mapped[1, 0]) and mapped[1, 1] == 0.0
    with pytest.raises(InputError, match="no 'clip_b'"):
        loaded.for_channels(clip_key("b"), ["jawOpen"])
    with pytest.raises(InputError, match=r"\(T, 4\)"):
        PeerWeights("x", NAMES, {"k": np.zeros((3, 2))})
    with zipfile.ZipFile(tmp_path / "bad.npz", "w") as archive:
        write_npy_member(archive, "format.npy", np.array("other"))
        write_npy_member(archive, "version.npy", np.array(1))
    with pytest.raises(FormatError, match=r"expected facepersona\.peer_weights"):
        peer_weights.load(tmp_path / "bad.npz")
    with pytest.raises(InputError, match="peer_mediapipe"):
        peer_weights.load(tmp_path / "missing.npz")


def test_the_tool_tables_faces_and_misses_without_mediapipe() -> None:
    tool = _tool()

    def detect(index: int, _rgb):
        if index == 1:
            return SimpleNamespace(face_blendshapes=[])
        categories = [SimpleNamespace(category_name=n, score=0.1 * index) for n in NAMES]
        return SimpleNamespace(face_blendshapes=[categories])

    names: list[str] = []
    rows = tool.frame_rows([np.zeros((2, 2, 3))] * 3, detect, names)
    table = tool.as_table(rows, len(names))
    assert names == list(NAMES)
    assert np.isnan(table[1]).all()
    np.testing.assert_allclose(table[2], 0.2)
    with pytest.raises(SystemExit, match="SHA-256"):
        tool.check_task(Path(__file__))


def test_bench_real_scores_the_peer_on_the_same_frames(tmp_path: Path) -> None:
    """Peer weights that open the jaw with the lips and close both eyes on the labelled blink
    frames score r = 1 and every blink caught; a frame the peer missed holds its last weights."""
    from video_synth import jittered_video

    from ml_backend.bench import real_clips as real_clip_bench
    from ml_backend.video import analyze, load_analysis

    video, _ = jittered_video(tmp_path / "clip.mp4", 8, seed=3, blur_every=0)
    analyze(video, tmp_path / "work" / "clip", select=3)
    analysis = load_analysis(tmp_path / "work" / "clip")
    opening = real_clip_bench.lip_opening(np.asarray(analysis.landmarks))
    weights = np.zeros((8, len(NAMES)), np.float32)
    weights[:, 3] = opening
    weights[[2, 3], 1:3] = 0.9
    weights[4] = np.nan  # missed: holds frame 3's closed eyes
    peer = PeerWeights("test peer", NAMES, {clip_key("clip"): weights})
    labels = {"blink": [2, 3, 4], "open": [0, 1, 6]}
    result = real_clip_bench.score_peer("clip", tmp_path / "work" / "clip", labels, peer)
    assert result.tracker == real_clip_bench.PEER_TRACKER
    assert result.blinks_caught == 1.0 and result.open_kept == 1.0
    assert result.jaw_r > 0.9
    assert "| clip | tracker |" in real_clip_bench.format_table([result])


def test_the_expression_bench_adds_the_peer_row() -> None:
    from ml_backend.bench import expressions as bench

    names = np.asarray(
        ["jawOpen", "eyeBlinkLeft"] + [c for c in bench.CHANNELS if c not in ("jawOpen", "eyeBlinkLeft")]
    )
    frames = 4
    deltas = np.zeros((len(names), 5, 3), np.float32)
    deltas[0, :, 1] = -0.01
    true = np.zeros((frames, len(names)), np.float32)
    true[:, 0] = [0.0, 0.3, 0.6, 0.9]
    true[:, 1] = [0.9, 0.0, 0.5, 0.1]
    own = {"deltas": deltas, "names": names, **{row: np.zeros_like(true) for row in bench.ROWS}}
    tracked = {source: dict(own) for source in bench.LANDMARK_SOURCES}
    peer_rows = np.zeros((frames, len(NAMES)), np.float32)
    peer_rows[:, 3] = true[:, 0]
    peer_rows[:, 1] = true[:, 1]
    peer_rows[1] = np.nan
    peer = PeerWeights("p", NAMES, {identity_key(7): peer_rows})
    bench.add_peer(tracked, peer, "7")
    truth = {"weights": true, "vertices": np.zeros((frames, 5, 3)), "neutral": np.zeros((5, 3))}
    truth["vertices"] = np.einsum("tk,kvc->tvc", true, deltas)
    result = {(r.row, r.source): r for r in bench.score_rows([tracked], [truth])}
    row = result[(bench.PEER_ROW, bench.PEER_SOURCE)]
    assert row.r["eyeBlinkLeft"] > 0.99
    assert row.mae["jawOpen"] == pytest.approx(0.3 / frames)  # the missed frame reads no expression
    with pytest.raises(InputError, match="frames of identity 8"):
        bench.add_peer(tracked, PeerWeights("p", NAMES, {identity_key(8): peer_rows[:2]}), "8")


@pytest.mark.parametrize(
    ("member", "value"),
    [
        ("version.npy", np.array("one")),
        ("format.npy", np.array(3)),
        ("names.npy", np.arange(4)),
        ("keys.npy", np.array([[1, 2]])),
        ("item_0.npy", np.zeros((2, 4), np.float64)),
    ],
)
def test_members_of_the_wrong_kind_are_format_errors(tmp_path: Path, member: str, value: np.ndarray) -> None:
    good = peer_weights.save(
        PeerWeights("p", NAMES, {clip_key("a"): np.zeros((2, 4), np.float32)}), tmp_path / "g.npz"
    )
    bad = tmp_path / "odd.npz"
    with zipfile.ZipFile(good) as source, zipfile.ZipFile(bad, "w") as target:
        for name in source.namelist():
            if name == member:
                write_npy_member(target, name, value)
            else:
                target.writestr(name, source.read(name))
    with pytest.raises(FormatError, match=r"odd\.npz"):
        peer_weights.load(bad)
