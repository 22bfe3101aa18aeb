"""The contact-sheet tool renders blendshapes through bpy, and the engine side stays bpy/torch-free."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
BLOCK_HEAVY = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('bpy', 'torch'):
            raise ImportError('blocked ' + name)
sys.meta_path.insert(0, Block())
import ml_backend.template as t, ml_backend.model.uvmap, ml_backend.model.uvmap_torch, ml_backend.template.mesh_ops
import ml_backend.cli.template, ml_backend.template.build
tpl = t.load()
print(tpl.num_vertices)
"""


def test_template_and_uvmap_import_without_bpy_or_torch():
    result = subprocess.run(
        [sys.executable, "-c", BLOCK_HEAVY], capture_output=True, text=True, cwd=REPO_ROOT
    )
    assert result.returncode == 0, result.stderr
    assert int(result.stdout.strip()) > 0


@pytest.mark.blender
def test_contact_sheet_tiles_show_the_shape(tmp_path):
    pytest.importorskip("bpy")
    sys.path.insert(0, str(REPO_ROOT / "tools"))
    import render_contact_sheet

    # Render in a child process: a Workbench (GL) render in the pytest process makes a later
    # first `import torch` segfault (seen with test_demo run after this file).
    out = tmp_path / "tiles.npz"
    script = (
        f"import sys; sys.path[:0] = [{str(REPO_ROOT)!r}, {str(REPO_ROOT / 'tools')!r}]\n"
        "import numpy as np, render_contact_sheet\n"
        "from ml_backend.template import load\n"
        "tiles = render_contact_sheet.render_tiles(load(), ['jawOpen'], 96)\n"
        f"np.savez({str(out)!r}, labels=np.array([l for l, _ in tiles]), images=np.stack([i for _, i in tiles]))\n"
    )
    subprocess.run([sys.executable, "-c", script], check=True, capture_output=True, timeout=600)
    with np.load(out, allow_pickle=False) as data:
        tiles = list(zip(data["labels"].tolist(), data["images"], strict=True))
    labels = [label for label, _ in tiles]
    assert labels == ["neutral", "jawOpen"]
    neutral, jaw_open = (image.astype(np.int16) for _, image in tiles)
    assert neutral.std() > 10, "the face is visible"
    changed = np.abs(neutral - jaw_open).max(axis=2) > 30
    rows = np.flatnonzero(changed.any(axis=1))
    assert changed.sum() > 50 and rows.min() > neutral.shape[0] // 3, "jawOpen changes the lower face only"
    sheet = render_contact_sheet.compose(tiles, 96)
    assert sheet.shape == (96 + render_contact_sheet.LABEL_HEIGHT_PX, 96 * render_contact_sheet.COLUMNS, 3)
