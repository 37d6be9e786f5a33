"""Trained built-ins: card fields, the shipped ONNX used as it is, other sizes from the shipped checkpoint, labels.

The real repository ships no trained file yet, so these tests build a package folder of their own in a temp
folder (every real card, with litemono-tiny replaced by a trained-looking card whose ONNX and checkpoint are a
seeded network exported here) and point the registry at it.
"""

import argparse
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from flights.common.config import ConfigError
from flights.common.errors import UserError
from flights.compare import _is_untrained
from flights.report import _label, _untrained_note
from perception import registry
from perception.card import load_card
from perception.cli import cmd_info, cmd_list

NAME = "litemono-tiny"
SHIPPED = (96, 32)  # the size of the shipped ONNX, and the trained card's input.size
OTHER = (128, 32)
TRAINED_SEED = 123  # the "trained" weights: a seed other than the card's 0, so an export from the seed would differ

TRAINED = """\
weights: {status: trained, seed: 0, checkpoint: weights/litemono-tiny.pt, onnx: weights/litemono-tiny-96x32.onnx}
training:
  data: 'synthetic test frames'
  recipe: 'none: a seeded initialisation standing in for trained weights'
  resolution: [96, 32]
  steps: 0
  wall_time_s: 0.0
  hardware: 'none'
heldout_metrics: {abs_rel: 0.125, sq_rel: 0.9, rmse: 4.8, rmse_log: 0.2, a1: 0.861, a2: 0.95, a3: 0.98, frames: 697}
"""


def trained_card_text() -> str:
    lines = (registry.CARDS_DIR / f"{NAME}.yaml").read_text().splitlines(keepends=True)
    out = [ln.replace("size: [640, 192]", "size: [96, 32]") for ln in lines if not ln.startswith("weights:")]
    return "".join(out) + TRAINED


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    """A perception package folder: cards/ (litemono-tiny trained) and weights/ (its checkpoint and ONNX)."""
    torch = pytest.importorskip("torch")
    from perception.export import export_model
    from perception.nets import build

    root = tmp_path_factory.mktemp("pkg")
    shutil.copytree(registry.CARDS_DIR, root / "cards")
    (root / "cards" / f"{NAME}.yaml").write_text(trained_card_text())
    (root / "weights").mkdir()
    ckpt = root / "weights" / f"{NAME}.pt"
    torch.save(build(NAME, SHIPPED[1], SHIPPED[0], seed=TRAINED_SEED).state_dict(), ckpt)
    card = load_card(root / "cards" / f"{NAME}.yaml")
    export_model(card, root / "weights" / f"{NAME}-96x32.onnx", checkpoint=ckpt)
    return root


@pytest.fixture
def pkg(package, tmp_path, monkeypatch):
    """The package folder copied (tests may break it), the registry pointed at it, an empty model cache."""
    root = tmp_path / "pkg"
    shutil.copytree(package, root)
    monkeypatch.setattr(registry, "CARDS_DIR", root / "cards")
    monkeypatch.setenv("UAVDEPTH_MODEL_CACHE", str(tmp_path / "cache"))
    return root


def cache_files(tmp_path) -> list[Path]:
    cache = tmp_path / "cache"
    return [p for p in cache.iterdir() if p.suffix == ".onnx"] if cache.exists() else []


def test_trained_card_states_how_it_was_trained(pkg):
    card = registry.get_card(NAME)
    assert card.weights_status == "trained" and card.input_size == SHIPPED
    assert card.training.resolution == (96, 32) and card.training.steps == 0
    assert card.heldout_metrics.a1 == pytest.approx(0.861) and card.heldout_metrics.frames == 697
    plain = card.to_dict()
    assert plain["training"]["data"] == "synthetic test frames" and plain["heldout_metrics"]["abs_rel"] == 0.125
    untrained = registry.get_card("rtsmono-s").to_dict()
    assert "training" not in untrained and "heldout_metrics" not in untrained


@pytest.mark.parametrize(
    "old, new, words",
    [
        ("a1: 0.861", "a1: 1.5", "heldout_metrics.a1: 1.5 is out of range"),
        ("frames: 697", "frames: 697, psnr: 3", "heldout_metrics.psnr: unknown key"),
        ("  steps: 0\n", "", "training.steps: required key is missing"),
        ("status: trained", "status: untrained", "weights: weights.onnx: only trained weights ship an ONNX file"),
    ],
)
def test_bad_training_fields_name_the_key(tmp_path, old, new, words):
    text = trained_card_text()
    assert old in text
    (tmp_path / "c.yaml").write_text(text.replace(old, new))
    with pytest.raises(ConfigError, match=words.replace("(", r"\(")):
        load_card(tmp_path / "c.yaml")


def test_untrained_card_cannot_claim_heldout_metrics(tmp_path):
    text = trained_card_text().replace(TRAINED.splitlines()[0], "weights: {status: untrained, seed: 0}")
    (tmp_path / "c.yaml").write_text(text)
    with pytest.raises(ConfigError, match="describe trained weights"):
        load_card(tmp_path / "c.yaml")


def test_shipped_onnx_is_used_as_it_is_without_torch_or_export(pkg, tmp_path, monkeypatch):
    def no_export(*a, **k):
        raise AssertionError("the shipped ONNX must be used without an export")

    monkeypatch.setattr(registry.subprocess, "run", no_export)
    monkeypatch.setattr(registry, "torch_available", lambda: False)
    card = registry.get_card(NAME)
    assert registry.resolve_onnx(card) == pkg / "weights" / f"{NAME}-96x32.onnx"
    assert registry.onnx_present(card) and registry.onnx_input_size(registry.shipped_onnx(card)) == SHIPPED
    from perception import load_estimator

    est = load_estimator(NAME, backend="onnxruntime", threads=1)  # no input_size: the card's own
    res = est.infer(np.full((45, 120, 3), 100, np.uint8))
    assert res.depth_m.shape == (45, 120) and est.card.weights_status == "trained"
    assert cache_files(tmp_path) == []


def test_other_size_is_exported_from_the_shipped_checkpoint(pkg, tmp_path, capfd):
    torch = pytest.importorskip("torch")
    import onnx
    import onnxruntime as ort

    from perception.export import deploy_module, sample_input

    card = registry.get_card(NAME).at_size(*OTHER)
    path = registry.resolve_onnx(card)
    assert path.parent == tmp_path / "cache" and "-128x32-ckpt-" in path.name and cache_files(tmp_path) == [path]
    # the first use says what it is doing (a spinner on a terminal, one line otherwise), with the model's name
    assert f"exporting {NAME} to ONNX at 128x32 (first use" in capfd.readouterr().err
    assert registry.resolve_onnx(card) == path  # exported once
    assert "exporting" not in capfd.readouterr().err
    ckpt = pkg / "weights" / f"{NAME}.pt"
    embedded = json.loads({p.key: p.value for p in onnx.load(str(path)).metadata_props}["uavdepth.card"])
    assert embedded["weights"]["status"] == "trained" and embedded["weights"]["checkpoint"] == str(ckpt)
    # the file holds the checkpoint's weights, not the card's seeded initialisation
    x = sample_input(card)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = sess.run(None, {sess.get_inputs()[0].name: x})[0]
    with torch.no_grad():
        want = deploy_module(card, ckpt)(torch.from_numpy(x)).numpy()
        seeded = deploy_module(card.with_weights("untrained", None))(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(got, want, atol=1e-4)
    assert np.abs(got - seeded).max() > 1e-3


def test_other_size_without_torch_names_the_shipped_size(pkg, monkeypatch):
    monkeypatch.setattr(registry, "torch_available", lambda: False)
    with pytest.raises(UserError) as err:
        registry.resolve_onnx(registry.get_card(NAME).at_size(*OTHER))
    msg = str(err.value)
    assert "128x32" in msg and "ship as ONNX at 96x32 only" in msg and "uavdepth[train]" in msg


def test_missing_shipped_files_are_a_broken_install(pkg):
    (pkg / "weights" / f"{NAME}.pt").unlink()
    card = registry.get_card(NAME)
    registry.resolve_onnx(card)  # the ONNX alone still serves the shipped size
    with pytest.raises(UserError, match=r"shipped checkpoint .*litemono-tiny\.pt is missing.*reinstall"):
        registry.resolve_onnx(card.at_size(*OTHER))
    (pkg / "weights" / f"{NAME}-96x32.onnx").unlink()
    with pytest.raises(UserError, match=r"shipped ONNX file .*litemono-tiny-96x32\.onnx is missing.*reinstall"):
        registry.resolve_onnx(card)


def test_runs_without_torch_in_a_process_that_cannot_import_it(pkg, tmp_path):
    from tests.perception.test_torch_free import run_blocked

    out = run_blocked(
        f"""
        import json
        from pathlib import Path
        import numpy as np
        from perception import load_estimator, registry
        registry.CARDS_DIR = Path({str(pkg / "cards")!r})
        est = load_estimator({NAME!r}, backend="onnxruntime", threads=1)
        est.infer(np.zeros((32, 96, 3), np.uint8))
        print(json.dumps({{"torch": "torch" in sys.modules, "path": str(est.path)}}))
        """,
        {"UAVDEPTH_MODEL_CACHE": str(tmp_path / "cache")},
    )
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout.strip().splitlines()[-1])
    assert info == {"torch": False, "path": str(pkg / "weights" / f"{NAME}-96x32.onnx")}


def test_untrained_label_only_on_untrained_models(pkg, capsys):
    cmd_list(argparse.Namespace(json=False))
    rows = {ln.split("│")[1].strip(): ln for ln in capsys.readouterr().out.splitlines() if ln.count("│") > 5}
    assert "untrained" not in rows[NAME] and "trained" in rows[NAME]
    assert "shipped" in rows[NAME] and "AbsRel 0.125" in rows[NAME]
    for other in ("rtsmono-s", "litemono-small", "posenet"):  # built-ins that ship no weights
        assert "untrained" in rows[other]
    trained, untrained = registry.get_card(NAME).to_dict(), registry.get_card("rtsmono-s").to_dict()
    assert not _is_untrained(trained) and _is_untrained(untrained)
    from types import SimpleNamespace as Result  # the report reads a flights.compare.Comparison by attribute

    result = Result(models={NAME: Result(untrained=_is_untrained(trained)), "rtsmono-s": Result(untrained=True)})
    assert _label(NAME, result.models[NAME]) == NAME and _label("rtsmono-s", result.models["rtsmono-s"]).endswith("†")
    assert NAME not in _untrained_note(result) and "rtsmono-s" in _untrained_note(result)


def test_models_info_shows_training_and_where_the_files_are(pkg, capsys):
    cmd_info(argparse.Namespace(name=NAME))
    out = capsys.readouterr().out
    assert "training:" in out and "heldout_metrics:" in out and "wall_time_s: 0.0" in out
    assert f"# weights.onnx: {pkg / 'weights' / f'{NAME}-96x32.onnx'}" in out
    cmd_info(argparse.Namespace(name="litemono-small"))  # a built-in that ships no weights
    out = capsys.readouterr().out
    assert "training:" not in out and "heldout_metrics" not in out and "# weights" not in out


def test_the_repository_ships_what_its_cards_name():
    """Real cards: every shipped file is there, and the model runs at its card's size without torch."""
    for card in registry.builtin_cards():
        for path in (registry.shipped_onnx(card), registry.shipped_checkpoint(card)):
            assert path is None or path.exists(), f"{card.name}: {path} is named in its card but missing"
        if card.weights.onnx:
            size = registry.onnx_input_size(registry.shipped_onnx(card))
            assert size == card.input_size, f"{card.name}: shipped ONNX is {size}, card input.size {card.input_size}"
