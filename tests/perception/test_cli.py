"""`uavdepth models ...` as a user runs it: list, info, export, import, bench; errors exit 2 without a traceback."""

import json
import os

import onnx
import pytest

from perception.registry import get_card
from tests.conftest import run_cli


def env():
    return {k: os.environ[k] for k in ("UAVDEPTH_MODEL_CACHE", "UAVDEPTH_MODELS")}


def test_list_shows_every_model_with_weights_status():
    out = run_cli("models", "list", env=env())
    assert out.returncode == 0, out.stderr
    for name in ("rtsmono-xs", "rtsmono-s", "litemono-tiny", "litemono-small", "litemono", "litemono-8m", "resnet18"):
        assert name in out.stdout
    assert "untrained" in out.stdout and "2.43" in out.stdout and "640x192" in out.stdout
    cards = json.loads(run_cli("models", "list", "--json", env=env()).stdout)
    assert {c["name"] for c in cards} >= {"posenet", "rtsmono-xs"}


def test_unknown_model_exits_2_with_the_known_names():
    out = run_cli("models", "info", "rtsmono-m", env=env())
    assert out.returncode == 2
    assert "unknown model 'rtsmono-m'" in out.stderr and "rtsmono-xs" in out.stderr
    assert "Traceback" not in out.stderr


def test_export_then_import_then_bench(tmp_path):
    pytest.importorskip("torch")
    target = tmp_path / "xs.onnx"
    out = run_cli("models", "export", "rtsmono-xs", "--size", "192x64", "--out", str(target), env=env())
    assert out.returncode == 0, out.stderr
    status = get_card("rtsmono-xs").weights.status
    assert "fp32 opset 17" in out.stdout and f"weights {status};" in out.stdout and target.exists()
    meta = {p.key: p.value for p in onnx.load(str(target)).metadata_props}
    assert meta["input_size"] == "192x64"
    # its embedded card is enough to import it
    out = run_cli("models", "import", str(target), "--name", "xs-small", env=env())
    assert out.returncode == 0, out.stderr
    listed = run_cli("models", "list", env=env()).stdout
    assert "xs-small" in listed and "user" in listed
    # the same name again is refused, not silently replaced; --force replaces it
    again = run_cli("models", "import", str(target), "--name", "xs-small", env=env())
    assert again.returncode == 2 and "already imported" in again.stderr and "--force" in again.stderr
    forced = run_cli("models", "import", str(target), "--name", "xs-small", "--force", env=env())
    assert forced.returncode == 0, forced.stderr
    out = run_cli(
        "models",
        "bench",
        "--models",
        "xs-small",
        "--size",
        "192x64",
        "--seconds",
        "0.2",
        "--no-torch",
        "--backend",
        "onnxruntime",
        "--json",
        env=env(),
    )
    assert out.returncode == 0, out.stderr
    row = json.loads(out.stdout.strip().splitlines()[-1])["models"]["xs-small"]
    assert row["ort_fps"] > 0 and row["best_backend"] == "onnxruntime-fp32" and row["weights"] == "user"


def test_export_errors_exit_2(tmp_path):
    out = run_cli("models", "export", "litemono", "--size", "200x64", env=env())
    assert out.returncode == 2 and "divisible by 16" in out.stderr and "Traceback" not in out.stderr
    out = run_cli("models", "export", "litemono", "--int8", env=env())
    assert out.returncode == 2 and "--int8 needs --calibrate" in out.stderr
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"junk")
    out = run_cli("models", "import", str(junk), env=env())
    assert out.returncode == 2 and "junk.onnx" in out.stderr and "Traceback" not in out.stderr


def test_export_int8_calibrated_on_a_flight_record(tmp_path):
    """`models export --int8 --calibrate RECORD.mcap` on a record as fly writes it: camera frames among JSON stats,
    depth maps and depth previews (it once decoded every channel and died on the JSON ones)."""
    pytest.importorskip("torch")
    from flights.synthetic import write_synthetic_record

    rec = write_synthetic_record(tmp_path / "f.mcap", n_frames=6, size=(128, 64), depth_preview_hz=10.0,
                                 models={"rtsmono-xs": lambda d, r: d * 0.5})  # fmt: skip
    target = tmp_path / "t8.onnx"
    out = run_cli("models", "export", "litemono-tiny", "--size", "128x64", "--int8", "--calibrate", str(rec),
                  "--out", str(target), env=env())  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr and "int8" in out.stdout
    assert "QuantizeLinear" in {n.op_type for n in onnx.load(str(target)).graph.node}
