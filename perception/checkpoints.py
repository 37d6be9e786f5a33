"""Loading weights (needs torch): our checkpoints and the official Lite-Mono ones, strictly.

* :func:`load_checkpoint` — a whole network (export, evaluation): a folder
  saved by the official Lite-Mono trainer (``encoder.pth`` + ``depth.pth``),
  a file ``{"encoder": sd, "decoder": sd, ...}`` (our trainer), or a file
  with the whole model's state dict.
* :func:`load_encoder_init` — only the encoder, for ``uavdepth train --init``:
  an official folder, its ``encoder.pth``, the official ImageNet-pretrained
  file (``{"model": sd}`` with a classifier ``norm``/``head``) or our own
  checkpoint; into a Lite-Mono or RTS-Mono network of the matching encoder
  variant (RTS-Mono-XS takes lite-mono-small, RTS-Mono-S takes lite-mono).

"Strictly" means the key set and every shape must be the network's, with a
:class:`UserError` naming the first differences otherwise.  The only entries
let through are the ones the official files are known to carry besides
tensors: ``height``/``width``/``use_stereo`` in ``encoder.pth`` and, in the
ImageNet file, the classifier's ``norm.*``/``head.*``.  One allowance for our
own files written before the CDC blocks got their (unused, see
:class:`perception.nets.litemono.CDCBlock`) ``norm``: if *all* those unused
keys are missing and nothing else, they keep their initial value (they never
affect the output).

The official trainer's ``height``/``width`` also pick the encoder's dilations
(its model is built with the set published for that size, and its inference
scripts do the same), so :func:`load_checkpoint` switches the encoder to the
checkpoint's dilations when they are one of the published sizes.
"""

from __future__ import annotations

from pathlib import Path

from flights.common.errors import UserError

# non-tensor entries the official trainer adds to encoder.pth
OFFICIAL_ENCODER_EXTRAS = ("height", "width", "use_stereo")
# the classifier of the official ImageNet pre-training, absent from the depth encoder
IMAGENET_HEAD_KEYS = ("norm.weight", "norm.bias", "head.weight", "head.bias")


def _read(f: Path) -> tuple[dict, dict]:
    """(state dict, extras) of one file; extras are the official non-tensor entries."""
    import argparse

    import torch

    try:
        # the official ImageNet pre-training also saves its argparse options ("args")
        with torch.serialization.safe_globals([argparse.Namespace]):
            sd = torch.load(f, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise UserError(f"{f}: no such checkpoint file") from None
    except IsADirectoryError:
        raise UserError(f"{f}: is a folder; a checkpoint folder needs encoder.pth and depth.pth") from None
    except Exception as exc:  # pickle/zip errors: not a checkpoint
        raise UserError(f"{f}: not a readable PyTorch checkpoint ({type(exc).__name__}: {exc})") from None
    if not isinstance(sd, dict):
        raise UserError(f"{f}: expected a state dict, got {type(sd).__name__}")
    for key in ("state_dict", "model"):
        if key in sd and isinstance(sd[key], dict):
            sd = sd[key]
    extras = {k: sd[k] for k in OFFICIAL_ENCODER_EXTRAS if k in sd}
    return {k: v for k, v in sd.items() if k not in OFFICIAL_ENCODER_EXTRAS}, extras


def _unused_keys(module) -> set[str]:
    """State-dict keys of ``module`` that no forward pass reads (the CDC blocks' layout-only norms)."""
    from perception.nets.litemono import CDCBlock

    return {
        f"{name}.norm.{p}" if name else f"norm.{p}"
        for name, m in module.named_modules()
        if isinstance(m, CDCBlock)
        for p in ("weight", "bias")
    }


def official_variant(sd: dict) -> str | None:
    """Our Lite-Mono variant name ('tiny', 'small', 'base', '8m') of an encoder state dict, from its shapes."""
    from perception.nets.litemono import VARIANTS

    try:
        dims = tuple(int(sd[f"downsample_layers.{i}.0.conv.weight"].shape[0]) for i in range(3))
    except (KeyError, AttributeError, IndexError):
        return None
    depths = []
    for s in range(3):
        blocks = {k.split(".")[2] for k in sd if k.startswith(f"stages.{s}.")}
        depths.append(1 + max((int(j) for j in blocks if j.isdigit()), default=-1))
    for name, (d, n) in VARIANTS.items():
        if (d, tuple(depths)) == (dims, n):
            return name
    return None


def _describe(variant: str | None) -> str:
    from perception.nets.litemono import OFFICIAL_NAMES, VARIANTS

    if variant is None:
        return "not a Lite-Mono encoder"
    dims, depths = VARIANTS[variant]
    return f"a {OFFICIAL_NAMES[variant]} encoder (dims {'/'.join(map(str, dims))}, depths {'/'.join(map(str, depths))})"


def _load_strict(module, sd: dict, where: Path, what: str = "this architecture") -> None:
    """Load ``sd`` into ``module`` with exact keys and shapes, or raise a UserError naming the differences."""
    import torch

    expected = module.state_dict()
    missing = [k for k in expected if k not in sd]
    unexpected = [k for k in sd if k not in expected]
    unused = _unused_keys(module)
    if missing and set(missing) == unused:  # our own pre-norm files: the layout-only norms keep their init
        sd = {**sd, **{k: expected[k] for k in missing}}
        missing = []
    wrong = [
        f"{k} {tuple(getattr(v, 'shape', ()))} != {tuple(expected[k].shape)}"
        if isinstance(v, torch.Tensor)
        else f"{k} is a {type(v).__name__}, not a tensor"
        for k, v in sd.items()
        if k in expected and not (isinstance(v, torch.Tensor) and v.shape == expected[k].shape)
    ]
    if missing or unexpected or wrong:
        parts = []
        if missing:
            parts.append(f"{len(missing)} missing keys: {', '.join(missing[:5])}")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected keys: {', '.join(unexpected[:5])}")
        if wrong:
            parts.append(f"{len(wrong)} mis-shaped (file != network): {', '.join(wrong[:5])}")
        hint = "check the model name"
        encoder = _lite_mono_encoder(module)
        if encoder is module:
            found = official_variant(sd)
            hint = f"the file holds {_describe(found)}, the network is {_describe(encoder.variant)}"
        elif sd and all(k.startswith("decoder.") for k in sd) and not any(k.startswith("decoder.") for k in expected):
            hint = "it holds Lite-Mono's depth decoder; take only its encoder (train --init) for this network"
        raise UserError(f"{where}: does not match {what} ({'; '.join(parts)}); {hint}")
    module.load_state_dict(sd, strict=True)


def _lite_mono_encoder(net):
    from perception.nets.litemono import LiteMonoEncoder

    if isinstance(net, LiteMonoEncoder):
        return net
    enc = getattr(net, "encoder", None)
    return enc if isinstance(enc, LiteMonoEncoder) else None


def _adopt_dilations(net, extras: dict) -> None:
    """Give a Lite-Mono encoder the dilations an official checkpoint was trained with (its height/width)."""
    from perception.nets.litemono import default_dilations

    encoder = _lite_mono_encoder(net)
    h, w = extras.get("height"), extras.get("width")
    if encoder is None or not isinstance(h, int) or not isinstance(w, int):
        return
    if (w, h) in ((640, 192), (1024, 320)):  # the official code defines dilations for these sizes only
        encoder.set_dilations(default_dilations(encoder.variant, w, h))


def load_checkpoint(net, path: str | Path) -> None:
    """Load weights strictly into ``net`` (an encoder/decoder model or PoseNet).

    Accepted: a folder holding the official Lite-Mono ``encoder.pth`` and
    ``depth.pth`` (their extra ``height``/``width``/``use_stereo`` entries are
    read for the dilations, not loaded); a file with ``{"encoder": sd,
    "decoder": sd}``; or a file holding the whole model's state dict
    (optionally under ``"state_dict"`` or ``"model"``).
    """
    p = Path(path)
    if p.is_dir():
        enc, dec = p / "encoder.pth", p / "depth.pth"
        if not enc.exists() or not dec.exists():
            raise UserError(f"{p}: a checkpoint folder needs encoder.pth and depth.pth (the official Lite-Mono layout)")
        enc_sd, extras = _read(enc)
        dec_sd, _ = _read(dec)
        _load_strict(net.encoder, enc_sd, enc)
        _load_strict(net.decoder, dec_sd, dec)
        _adopt_dilations(net, extras)
        return
    sd, extras = _read(p)
    if "encoder" in sd and "decoder" in sd and isinstance(sd["encoder"], dict):
        _load_strict(net.encoder, sd["encoder"], p)
        _load_strict(net.decoder, sd["decoder"], p)
    else:
        _load_strict(net, sd, p)
    _adopt_dilations(net, extras)


def load_encoder_init(net, path: str | Path) -> str:
    """Initialise the Lite-Mono encoder of ``net`` (LiteMono, RTS-Mono or the encoder itself) from ``path``.

    ``path``: an official checkpoint folder (its ``encoder.pth`` is used), an
    ``encoder.pth``, the official ImageNet-pretrained file, or our own
    checkpoint (its ``"encoder"``).  The encoder is loaded strictly; the
    decoder is left as it is.  Dilations stay the network's (they follow the
    training size, as with the official trainer's ``--mypretrain``).  An
    encoder of another variant is a UserError saying which one the file holds.
    Returns the variant loaded ('tiny', 'small', 'base' or '8m').
    """
    from perception.nets.litemono import OFFICIAL_NAMES

    encoder = _lite_mono_encoder(net)
    if encoder is None:
        raise UserError(
            f"--init {path}: only networks with a Lite-Mono encoder (litemono*, rtsmono-*) take encoder weights, "
            f"not {type(net).__name__}"
        )
    p = Path(path)
    f = p / "encoder.pth" if p.is_dir() else p
    if p.is_dir() and not f.exists():
        raise UserError(f"{p}: no encoder.pth in this folder (the official Lite-Mono checkpoint layout)")
    sd, _ = _read(f)
    if isinstance(sd.get("encoder"), dict):  # our trainer's {"encoder", "decoder", "pose"}
        sd = sd["encoder"]
    sd = {k: v for k, v in sd.items() if k not in IMAGENET_HEAD_KEYS}
    found = official_variant(sd)
    if found is None:
        raise UserError(f"{f}: not a Lite-Mono encoder checkpoint (no downsample_layers/stages of a known variant)")
    if found != encoder.variant:
        takes = {"small": " (rtsmono-xs takes lite-mono-small)", "base": " (rtsmono-s takes lite-mono)"}
        raise UserError(
            f"{f}: the file holds {_describe(found)}, but the network's encoder is "
            f"{OFFICIAL_NAMES[encoder.variant]}{takes.get(encoder.variant, '')}; pick the matching checkpoint"
        )
    _load_strict(encoder, sd, f, what=f"the {OFFICIAL_NAMES[encoder.variant]} encoder")
    return found
