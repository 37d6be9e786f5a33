"""The model registry: built-in cards, imported user models, and where each model's .onnx comes from.

No torch here.  Built-in cards live in ``perception/cards/*.yaml``.  Where the
ONNX of a model comes from (:func:`resolve_onnx`):

* **built-in, trained**: the card names files shipped in the repository
  (``weights.onnx``, ``weights.checkpoint``; paths relative to the perception
  package folder, e.g. ``weights/rtsmono-xs.pt`` = ``perception/weights/``).
  At the shipped ONNX's own input size (read from the file) that file is used
  as it is, without torch.  At any other size the shipped checkpoint is
  exported into the cache like an untrained model (below), which needs torch.
  A shipped file that is missing is a :class:`UserError` (a broken install).
* **built-in, untrained**: exported once from the seeded PyTorch definition by
  ``python -m perception.export`` run in a *subprocess* (so the calling
  process never imports torch), into the cache ``$UAVDEPTH_MODEL_CACHE``
  (default ``~/.cache/uavdepth/models``) as ``NAME-VERSION-WxH-seedS.onnx``
  (``...-ckpt-HASH.onnx`` when exported from a checkpoint, keyed by its path
  and mtime).  Export takes a few seconds; it is done once per model and input
  size, under a file lock (parallel processes wait for one export).  Without
  torch installed this is a :class:`UserError` that says to install the
  ``train`` extra or import an exported file.  Nothing is ever downloaded.
* **user models**: ``uavdepth models import FILE.onnx --card CARD.yaml`` checks
  the file against its card and copies both into ``$UAVDEPTH_MODELS`` (default
  ``~/.local/share/uavdepth/models``) as ``NAME/model.onnx`` + ``NAME/card.yaml``;
  they are listed next to the built-ins with weights status ``user``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import fcntl
import functools
import hashlib
import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

from flights.common.errors import UserError
from perception.card import ModelCard, load_card
from perception.nets import ARCHITECTURES  # a torch-free module: torch loads only inside nets.build()

CARDS_DIR = Path(__file__).parent / "cards"
BUILTIN_NAMES = ARCHITECTURES  # every architecture we define ships as a built-in card of the same name
EXPORT_TIMEOUT_S = 600


def model_cache() -> Path:
    return Path(os.environ.get("UAVDEPTH_MODEL_CACHE") or Path.home() / ".cache" / "uavdepth" / "models")


def user_models_dir() -> Path:
    return Path(os.environ.get("UAVDEPTH_MODELS") or Path.home() / ".local" / "share" / "uavdepth" / "models")


# The largest network input accepted anywhere (CLI sizes, spec input_size): 4K UHD.  Depth networks here run
# at 640x192 to 1024x320; 64000x19200 once took 24 GB in an export and set off the OOM killer.
MAX_INPUT_SIDE = 3840
MAX_INPUT_PIXELS = 3840 * 2160


def check_size(w: int, h: int, what: str = "size") -> tuple[int, int]:
    """``(w, h)`` if it is a network input size we accept, else a UserError saying the bound."""
    if w < 16 or h < 16:
        raise UserError(f"{what} {w}x{h}: each side must be at least 16 pixels")
    if max(w, h) > MAX_INPUT_SIDE or w * h > MAX_INPUT_PIXELS:
        raise UserError(f"{what} {w}x{h}: larger than the {MAX_INPUT_SIDE}x2160 (4K) cap on network inputs; "
                        f"depth networks run at 640x192 to 1024x320")  # fmt: skip
    return w, h


def parse_size(text: str, what: str = "size") -> tuple[int, int]:
    """'640x192' -> (640, 192), within :func:`check_size`'s bounds."""
    from flights.common.sizes import parse_wxh

    return check_size(*parse_wxh(text, what, example="640x192"), what)


def builtin_cards() -> list[ModelCard]:
    return [load_card(CARDS_DIR / f"{name}.yaml") for name in BUILTIN_NAMES]


def user_cards() -> list[ModelCard]:
    root = user_models_dir()
    if not root.is_dir():
        return []
    cards = []
    for card_path in sorted(root.glob("*/card.yaml")):
        try:
            cards.append(load_card(card_path))
        except UserError:
            continue  # a broken imported card must not hide the others; `models import` re-checks
    return cards


def list_models() -> list[ModelCard]:
    """Every model this installation knows: the built-ins, then imported user models."""
    return builtin_cards() + user_cards()


def known_names() -> list[str]:
    return [c.name for c in list_models()]


def get_card(name: str) -> ModelCard:
    """The card of a registered model; an unknown name is a :class:`UserError` listing the known ones."""
    if name in BUILTIN_NAMES:
        return load_card(CARDS_DIR / f"{name}.yaml")
    user = user_models_dir() / name / "card.yaml"
    if user.exists():
        return load_card(user)
    names = known_names()
    hint = difflib.get_close_matches(name, names, n=1)
    extra = f" (did you mean '{hint[0]}'?)" if hint else ""
    raise UserError(f"unknown model {name!r}{extra}; known models: {', '.join(names)}")


def is_user_model(card: ModelCard) -> bool:
    return card.architecture is None or card.weights.status == "user"


def _shipped(rel: str | None) -> Path | None:
    """A path written in a built-in card, relative to the perception package folder (the one holding cards/)."""
    if not rel:
        return None
    return (CARDS_DIR.parent / Path(rel).expanduser()).resolve()  # an absolute path stays as it is


def shipped_onnx(card: ModelCard) -> Path | None:
    """Where a built-in's shipped ONNX file should be (it may be missing), or None if it ships none."""
    return None if is_user_model(card) else _shipped(card.weights.onnx)


def shipped_checkpoint(card: ModelCard) -> Path | None:
    """Where a built-in's checkpoint should be (it may be missing), or None if its card names none."""
    return None if is_user_model(card) else _shipped(card.weights.checkpoint)


@functools.lru_cache(maxsize=32)
def _input_size_of(path: str, mtime_ns: int) -> tuple[int, int] | None:
    import onnx  # not torch; imported here because only trained built-ins need it

    try:
        model = onnx.load(path, load_external_data=False)
    except Exception:
        return None
    dims = [d.dim_value if d.HasField("dim_value") else None for d in model.graph.input[0].type.tensor_type.shape.dim]
    if len(dims) == 4 and dims[2] and dims[3]:
        return dims[3], dims[2]
    meta = {p.key: p.value for p in model.metadata_props}
    return parse_size(meta["input_size"]) if "input_size" in meta else None


def onnx_input_size(path: Path) -> tuple[int, int]:
    """(width, height) an ONNX file runs at, from its input shape (or our ``input_size`` metadata)."""
    size = _input_size_of(str(path), path.stat().st_mtime_ns)
    if size is None:
        raise UserError(f"{path}: not a readable ONNX file with a fixed (N, C, H, W) input; reinstall uavdepth")
    return size


def _shipped_onnx_for(card: ModelCard) -> Path | None:
    """The shipped ONNX if it runs at ``card``'s input size; a shipped file that is missing is a UserError."""
    path = shipped_onnx(card)
    if path is None:
        return None
    if not path.exists():
        raise UserError(
            f"model {card.name}: its shipped ONNX file {path} is missing (the card names weights.onnx: "
            f"{card.weights.onnx}); this installation is incomplete: reinstall uavdepth"
        )
    return path if onnx_input_size(path) == card.input.size else None


def cached_onnx_path(card: ModelCard) -> Path:
    """``NAME-VERSION-WxH-seedS.onnx``; a card with a checkpoint gets a tag of the checkpoint's path and mtime."""
    w, h = card.input.size
    tag = f"seed{card.weights.seed}"
    ckpt = shipped_checkpoint(card)
    if ckpt is not None:
        stamp = f"{ckpt}:{ckpt.stat().st_mtime_ns if ckpt.exists() else 0}"
        tag = "ckpt-" + hashlib.sha1(stamp.encode()).hexdigest()[:10]
    return model_cache() / f"{card.name}-{card.version}-{w}x{h}-{tag}.onnx"


def onnx_present(card: ModelCard) -> bool:
    if is_user_model(card):
        return (user_models_dir() / card.name / "model.onnx").exists()
    shipped = shipped_onnx(card)
    if shipped is not None and shipped.exists() and onnx_input_size(shipped) == card.input.size:
        return True
    return cached_onnx_path(card).exists()


def torch_available() -> bool:
    try:
        return importlib.util.find_spec("torch") is not None
    except (ImportError, ValueError):
        return False


@contextlib.contextmanager
def _locked(path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def resolve_onnx(card: ModelCard) -> Path:
    """The .onnx file of ``card`` at its input size: the shipped one, the user's, or one exported into the cache."""
    if is_user_model(card):
        path = user_models_dir() / card.name / "model.onnx"
        if not path.exists():
            raise UserError(f"model {card.name}: {path} is missing; import it again with `uavdepth models import`")
        return path
    shipped = _shipped_onnx_for(card)
    if shipped is not None:
        return shipped
    w, h = card.input.size
    ckpt = shipped_checkpoint(card)
    if card.weights.status == "trained":
        if ckpt is None:
            raise UserError(
                f"model {card.name} ships trained weights at {_shipped_sizes(card)} only, with no checkpoint to "
                f"export {w}x{h} from; leave perception.input_size / --input-size unset to run it at its own size"
            )
        if not ckpt.exists():
            raise UserError(
                f"model {card.name}: its shipped checkpoint {ckpt} is missing (the card names weights.checkpoint: "
                f"{card.weights.checkpoint}); this installation is incomplete: reinstall uavdepth"
            )
    path = cached_onnx_path(card)
    if path.exists():
        return path
    if not torch_available():
        raise UserError(_needs_torch(card))
    with _locked(path):
        if path.exists():  # another process exported it while we waited
            return path
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        cmd = [sys.executable, "-m", "perception.export", card.name, "--size", f"{w}x{h}", "--out", str(tmp)]
        if ckpt is not None:
            cmd += ["--checkpoint", str(ckpt)]  # absolute: the child's working folder is not the package's
        try:
            with _first_use_notice(f"exporting {card.name} to ONNX at {w}x{h} (first use; cached in {path.parent})"):
                proc = subprocess.run(cmd, capture_output=True, text=True, timeout=EXPORT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            tmp.unlink(missing_ok=True)
            raise UserError(f"exporting {card.name} to ONNX took over {EXPORT_TIMEOUT_S} s; try again") from None
        if proc.returncode != 0 or not tmp.exists():
            tmp.unlink(missing_ok=True)
            tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
            raise UserError(f"exporting {card.name} to ONNX failed: {tail}")
        os.replace(tmp, path)
    return path


@contextlib.contextmanager
def _first_use_notice(text: str):
    """A spinner with ``text`` on a terminal's stderr while the block runs; one plain line when stderr is not one."""
    if sys.stderr.isatty():
        from rich.console import Console

        with Console(stderr=True).status(text):
            yield
    else:
        print(text + " …", file=sys.stderr, flush=True)
        yield


def _needs_torch(card: ModelCard) -> str:
    w, h = card.input.size
    install = "install the train extra (pip install 'uavdepth[train]')"
    if card.weights.status != "trained":
        return (
            f"model {card.name} ({card.weights.status}) has no ONNX file in {model_cache()} yet, and making one "
            f"needs PyTorch: {install}, or export it elsewhere with `uavdepth models export {card.name}` and load "
            "that file"
        )
    sizes = _shipped_sizes(card)
    if sizes == "none":
        return f"model {card.name} ships only a PyTorch checkpoint; exporting it at {w}x{h} needs PyTorch: {install}"
    return (
        f"model {card.name} at {w}x{h}: its trained weights ship as ONNX at {sizes} only; any other size is exported "
        f"from the shipped checkpoint, which needs PyTorch: {install}, or run it at {sizes} (leave "
        "perception.input_size / --input-size unset)"
    )


def _shipped_sizes(card: ModelCard) -> str:
    """The sizes a trained built-in runs at without torch, for messages: '320x96' or 'none'."""
    path = shipped_onnx(card)
    if path is None or not path.exists():
        return "none"
    return "{}x{}".format(*onnx_input_size(path))


def import_model(
    onnx_path: str | Path, card_path: str | Path | None = None, name: str | None = None, force: bool = False
) -> ModelCard:
    """Check a user ONNX model against its card (or the card embedded in it) and add it to the registry.

    An imported model of the same name is replaced only with ``force``: records name models, and a silent
    replacement would make the same name mean two networks.
    """
    from perception.runtime import card_from_onnx, check_contract

    src = Path(onnx_path)
    if not src.exists():
        raise UserError(f"{src}: no such file")
    if card_path is not None:
        card = load_card(card_path)
    else:
        card = card_from_onnx(src)
        if card is None:
            raise UserError(f"{src}: has no embedded uavdepth card; pass --card CARD.yaml")
    if name:
        card = dataclasses.replace(card, name=name)
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", card.name):
        raise UserError(f"model name {card.name!r}: use letters, digits, '.', '_' and '-' only")
    if card.name in BUILTIN_NAMES:
        raise UserError(f"model name {card.name!r} is a built-in; give the import another name with --name")
    card = dataclasses.replace(card.with_weights("user", None), architecture=None)
    check_contract(src, card)
    dest = user_models_dir() / card.name
    if (dest / "model.onnx").exists() and not force:
        raise UserError(f"model {card.name!r} is already imported ({dest}); pass --force to replace it, or --name")
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dest / "model.onnx")
    (dest / "card.yaml").write_text(yaml.safe_dump(card.to_dict(), sort_keys=False))
    return card


__all__ = [
    "BUILTIN_NAMES",
    "get_card",
    "import_model",
    "list_models",
    "model_cache",
    "check_size",
    "parse_size",
    "onnx_input_size",
    "resolve_onnx",
    "shipped_checkpoint",
    "shipped_onnx",
    "user_models_dir",
]
