"""The runtime runs an exported ONNX in a process where importing torch is impossible."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]

BLOCK_TORCH = textwrap.dedent(
    """
    import sys
    class BlockTorch:
        def find_spec(self, name, path=None, target=None):
            if name == "torch" or name.startswith("torch."):
                raise ImportError("torch is blocked in this process")
            return None
    sys.meta_path.insert(0, BlockTorch())
    """
)


def run_blocked(code: str, env: dict) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", BLOCK_TORCH + textwrap.dedent(code)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, **env},
        timeout=120,
    )


def test_exported_onnx_runs_without_torch_and_matches_pytorch(tmp_path):
    torch = pytest.importorskip("torch")
    from perception.bench import synthetic_scene
    from perception.export import deploy_module, export_model
    from perception.registry import get_card
    from perception.runtime import Postprocessor, Preprocessor

    card = get_card("rtsmono-s").at_size(192, 64)  # untrained: the seeded definition on both sides
    onnx_path = tmp_path / "s.onnx"
    export_model(card, onnx_path)
    img = synthetic_scene(300, 200, seed=5)
    np.save(tmp_path / "img.npy", img)
    out = run_blocked(
        f"""
        import json, numpy as np
        from perception import load_estimator
        est = load_estimator({str(onnx_path)!r}, backend="onnxruntime", threads=1)
        res = est.infer(np.load({str(tmp_path / "img.npy")!r}))
        np.save({str(tmp_path / "depth.npy")!r}, res.depth_m)
        try:
            import torch
            blocked = False
        except ImportError:
            blocked = True
        print(json.dumps({{"torch_loaded": "torch" in sys.modules, "blocked": blocked, "card": est.card.name,
                          "weights": est.card.weights_status}}))
        """,
        {},
    )
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout.strip().splitlines()[-1])
    assert info == {"torch_loaded": False, "blocked": True, "card": "rtsmono-s", "weights": "untrained"}
    # the same frame through PyTorch, with the runtime's own pre/post-processing
    x, geo = Preprocessor(card)(img)
    with torch.no_grad():
        disp = deploy_module(card)(torch.from_numpy(x[None])).numpy()[0, 0]
    expected = Postprocessor(card)(disp, geo)
    got = np.load(tmp_path / "depth.npy")
    assert got.shape == (200, 300)
    np.testing.assert_allclose(got, expected, rtol=1e-4)


def test_builtin_without_onnx_and_without_torch_says_what_to_do(tmp_path):
    out = run_blocked(
        """
        from flights.common.errors import UserError
        from perception import load_estimator
        try:
            load_estimator("rtsmono-xs", input_size=(192, 64))
        except UserError as e:
            print("USERERROR", e)
        """,
        {"UAVDEPTH_MODEL_CACHE": str(tmp_path / "empty-cache")},
    )
    assert out.returncode == 0, out.stderr
    assert "USERERROR" in out.stdout and "needs PyTorch" in out.stdout and "uavdepth[train]" in out.stdout
