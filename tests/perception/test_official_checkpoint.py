"""Official Lite-Mono checkpoints: strict loading, the published layout, the official init, encoder-only init.

The expected layout below is written from the official architecture
(noahzn/Lite-Mono: networks/depth_encoder.py ``LiteMono``, networks/depth_decoder.py
``DepthDecoder``, trainer.py ``save_model``), not derived from our modules:

* encoder ``LiteMono(model=...)``: ``downsample_layers.0`` = three ``Conv`` (bias-free
  conv + ``bn_gelu.bn``), ``stem2.0`` and ``downsample_layers.{1,2}.0`` = bias-free
  ``Conv`` without BN; ``stages.{s}`` = depth[s] - 1 ``DilatedConv`` (``ddwconv.conv``
  bias-free depthwise, ``bn1``, an unused ``norm`` LayerNorm, ``pwconv1``, ``pwconv2``,
  ``gamma``) then one ``LGFI`` (``pos_embd.token_projection`` in stage 0 only,
  ``norm_xca``, ``gamma_xca``, ``xca.temperature`` (8 heads), ``xca.qkv`` with bias,
  ``xca.proj``, ``norm``, ``pwconv1``, ``pwconv2``, ``gamma``); expansion 6;
* ``encoder.pth`` = that state dict + ``height``, ``width``, ``use_stereo``;
* ``depth.pth`` = ``DepthDecoder(num_ch_enc, scales=[0, 1, 2])``: ``decoder`` is a
  ModuleList of upconv(2,0), upconv(2,1), upconv(1,0), upconv(1,1), upconv(0,0),
  upconv(0,1) (``ConvBlock`` -> ``conv.conv``), then dispconv 0, 1, 2 (``Conv3x3`` ->
  ``conv``), all 3x3 with bias; decoder channels are num_ch_enc / 2.
"""

import math

import pytest

torch = pytest.importorskip("torch")

from flights.common.errors import UserError  # noqa: E402
from perception.export import load_checkpoint, load_encoder_init  # noqa: E402
from perception.nets import build  # noqa: E402
from perception.nets.litemono import LiteMono, LiteMonoEncoder  # noqa: E402
from perception.registry import get_card  # noqa: E402

# official --model name -> (dims, depths), from the official LiteMono.__init__
OFFICIAL = {
    "lite-mono-tiny": ((32, 64, 128), (4, 4, 7)),
    "lite-mono-small": ((48, 80, 128), (4, 4, 7)),
    "lite-mono": ((48, 80, 128), (4, 4, 10)),
    "lite-mono-8m": ((64, 128, 224), (4, 4, 10)),
}
# our architecture names
ARCH = {
    "lite-mono-tiny": "litemono-tiny",
    "lite-mono-small": "litemono-small",
    "lite-mono": "litemono",
    "lite-mono-8m": "litemono-8m",
}
# tensors in each file (counted by hand from the official modules, see test_key_counts)
ENCODER_TENSORS = {"lite-mono-tiny": 224, "lite-mono-small": 224, "lite-mono": 263, "lite-mono-8m": 263}
DECODER_TENSORS = 18


def official_encoder_layout(model: str) -> dict:
    """key -> shape of the official encoder's state dict (tensors only)."""
    dims, depths = OFFICIAL[model]
    d0 = dims[0]
    keys = {}

    def batchnorm(prefix, c):
        for k in ("weight", "bias", "running_mean", "running_var"):
            keys[f"{prefix}.{k}"] = (c,)
        keys[f"{prefix}.num_batches_tracked"] = ()

    def linear(prefix, c_out, c_in):
        keys[f"{prefix}.weight"], keys[f"{prefix}.bias"] = (c_out, c_in), (c_out,)

    def layernorm(prefix, c):
        keys[f"{prefix}.weight"], keys[f"{prefix}.bias"] = (c,), (c,)

    # stem1: Conv(3->d0, s2, bn_act) + 2x Conv(d0->d0, bn_act)
    for i, c_in in enumerate((3, d0, d0)):
        keys[f"downsample_layers.0.{i}.conv.weight"] = (d0, c_in, 3, 3)
        batchnorm(f"downsample_layers.0.{i}.bn_gelu.bn", d0)
    keys["stem2.0.conv.weight"] = (d0, d0 + 3, 3, 3)
    for i in (1, 2):
        keys[f"downsample_layers.{i}.0.conv.weight"] = (dims[i], 2 * dims[i - 1] + 3, 3, 3)
    for s in range(3):
        c, n = dims[s], depths[s]
        for j in range(n - 1):  # DilatedConv
            p = f"stages.{s}.{j}"
            keys[f"{p}.ddwconv.conv.weight"] = (c, 1, 3, 3)
            batchnorm(f"{p}.bn1", c)
            layernorm(f"{p}.norm", c)  # created, never applied
            linear(f"{p}.pwconv1", 6 * c, c)
            linear(f"{p}.pwconv2", c, 6 * c)
            keys[f"{p}.gamma"] = (c,)
        p = f"stages.{s}.{n - 1}"  # LGFI
        if s == 0:
            keys[f"{p}.pos_embd.token_projection.weight"] = (c, 64, 1, 1)
            keys[f"{p}.pos_embd.token_projection.bias"] = (c,)
        layernorm(f"{p}.norm_xca", c)
        keys[f"{p}.gamma_xca"] = (c,)
        keys[f"{p}.xca.temperature"] = (8, 1, 1)
        linear(f"{p}.xca.qkv", 3 * c, c)
        linear(f"{p}.xca.proj", c, c)
        layernorm(f"{p}.norm", c)
        linear(f"{p}.pwconv1", 6 * c, c)
        linear(f"{p}.pwconv2", c, 6 * c)
        keys[f"{p}.gamma"] = (c,)
    return keys


def official_decoder_layout(model: str) -> dict:
    enc = OFFICIAL[model][0]
    dec = [c // 2 for c in enc]
    keys, k = {}, 0
    for i in (2, 1, 0):
        for c_in in (enc[2] if i == 2 else dec[i + 1], dec[i] + (enc[i - 1] if i > 0 else 0)):
            keys[f"decoder.{k}.conv.conv.weight"], keys[f"decoder.{k}.conv.conv.bias"] = (dec[i], c_in, 3, 3), (dec[i],)
            k += 1
    for s in (0, 1, 2):
        keys[f"decoder.{6 + s}.conv.weight"], keys[f"decoder.{6 + s}.conv.bias"] = (1, dec[s], 3, 3), (1,)
    return keys


def random_state(layout: dict, seed: int) -> dict:
    g = torch.Generator().manual_seed(seed)
    out = {}
    for k, shape in layout.items():
        if k.endswith("num_batches_tracked"):
            out[k] = torch.tensor(7)
        elif k.endswith("running_var"):
            out[k] = torch.rand(shape, generator=g) + 0.5  # variances are positive
        else:
            out[k] = torch.randn(shape, generator=g) * 0.05
    return out


def save_official(folder, model: str, height: int = 192, width: int = 640, seed: int = 1):
    """An official-trainer folder: encoder.pth (state dict + height/width/use_stereo) and depth.pth."""
    folder.mkdir(parents=True, exist_ok=True)
    enc = random_state(official_encoder_layout(model), seed)
    dec = random_state(official_decoder_layout(model), seed + 1)
    torch.save({**enc, "height": height, "width": width, "use_stereo": False}, folder / "encoder.pth")
    torch.save(dec, folder / "depth.pth")
    return enc, dec


def layout(module) -> dict:
    return {k: tuple(v.shape) for k, v in module.state_dict().items()}


@pytest.mark.parametrize("model", sorted(OFFICIAL))
def test_key_counts(model):
    dims, depths = OFFICIAL[model]
    cdc = sum(depths) - 3
    # fixed: 3 stem convs + 3 BNs (5 each) + stem2 + 2 downsampling convs = 21;
    # DilatedConv: conv 1 + BN 5 + norm 2 + 2 linears 4 + gamma 1 = 13; LGFI: 15, +2 in stage 0
    assert len(official_encoder_layout(model)) == 21 + 13 * cdc + 15 * 3 + 2 == ENCODER_TENSORS[model]
    assert sum(k.endswith(".norm.weight") or k.endswith(".norm.bias") for k in official_encoder_layout(model)) == (
        2 * cdc + 2 * 3
    )
    assert len(official_decoder_layout(model)) == DECODER_TENSORS


@pytest.mark.parametrize("model", sorted(OFFICIAL))
def test_official_checkpoint_loads_strictly(tmp_path, model):
    net = build(ARCH[model])
    # our layout is exactly the official one: same names, same shapes
    assert layout(net.encoder) == official_encoder_layout(model)
    assert layout(net.decoder) == official_decoder_layout(model)
    enc, dec = save_official(tmp_path, model)
    load_checkpoint(net, tmp_path)
    got_enc, got_dec = net.encoder.state_dict(), net.decoder.state_dict()
    for key in (
        "downsample_layers.0.1.bn_gelu.bn.running_var",
        "stem2.0.conv.weight",
        "stages.0.1.norm.weight",  # the unused norm, loaded all the same
        "stages.1.2.ddwconv.conv.weight",
        "stages.2.3.pwconv1.weight",
        "stages.0.3.pos_embd.token_projection.weight",
        f"stages.2.{OFFICIAL[model][1][2] - 1}.xca.qkv.bias",
    ):
        assert torch.equal(got_enc[key], enc[key]), key
    for key in ("decoder.0.conv.conv.weight", "decoder.5.conv.conv.bias", "decoder.7.conv.weight"):
        assert torch.equal(got_dec[key], dec[key]), key
    assert all(torch.equal(got_enc[k], v) for k, v in enc.items())
    assert all(torch.equal(got_dec[k], v) for k, v in dec.items())
    with torch.no_grad():
        out = net(torch.rand(1, 3, 64, 192))
    assert sorted(out) == [("disp", 0), ("disp", 1), ("disp", 2)]


def test_missing_misshaped_or_extra_keys_are_refused(tmp_path):
    model = "lite-mono-tiny"
    enc, dec = save_official(tmp_path, model)
    extras = {"height": 192, "width": 640, "use_stereo": False}

    def refused(enc_sd, dec_sd, match):
        torch.save({**enc_sd, **extras}, tmp_path / "encoder.pth")
        torch.save(dec_sd, tmp_path / "depth.pth")
        with pytest.raises(UserError, match=match):
            load_checkpoint(build("litemono-tiny"), tmp_path)

    refused(
        {k: v for k, v in enc.items() if k != "stages.1.2.pwconv2.bias"},
        dec,
        r"1 missing keys: stages.1.2.pwconv2.bias",
    )
    refused({k: v for k, v in enc.items() if k != "stages.1.2.norm.bias"}, dec, r"missing keys: stages.1.2.norm.bias")
    bad = {**enc, "stages.2.0.pwconv1.weight": torch.zeros(768, 64)}
    refused(bad, dec, r"encoder.pth: .*mis-shaped .*stages.2.0.pwconv1.weight \(768, 64\) != \(768, 128\)")
    refused({**enc, "stages.0.0.extra": torch.zeros(1)}, dec, r"unexpected keys: stages.0.0.extra")
    refused(enc, {**dec, "decoder.8.conv.weight": torch.zeros(1, 16, 1, 1)}, r"depth.pth: .*decoder.8.conv.weight")
    (tmp_path / "depth.pth").unlink()
    with pytest.raises(UserError, match="needs encoder.pth and depth.pth"):
        load_checkpoint(build("litemono-tiny"), tmp_path)


def test_other_variant_is_named_in_the_error(tmp_path):
    save_official(tmp_path, "lite-mono-small")
    with pytest.raises(UserError, match=r"holds a lite-mono-small encoder .*the network is a lite-mono encoder"):
        load_checkpoint(build("litemono"), tmp_path)
    # RTS-Mono has its own decoder: an official folder only gives it an encoder
    with pytest.raises(UserError, match=r"depth.pth: .*Lite-Mono's depth decoder; take only its encoder"):
        load_checkpoint(build("rtsmono-xs"), tmp_path)


def test_dilations_follow_the_checkpoint_training_size(tmp_path):
    enc, _ = save_official(tmp_path, "lite-mono-small", height=320, width=1024)
    net = build("litemono-small")  # 640x192 dilations
    assert net.encoder.dilations[2] == (1, 2, 3, 2, 4, 6)
    load_checkpoint(net, tmp_path)
    assert net.encoder.dilations[2] == (1, 2, 5, 2, 4, 10)
    conv = net.encoder.stages[2][5].ddwconv.conv
    assert conv.dilation == conv.padding == (10, 10)
    with torch.no_grad():
        feats = net.encoder(torch.rand(1, 3, 64, 192))
    assert feats[2].shape == (1, 128, 4, 12)


def test_our_checkpoints_without_the_unused_norms_still_load(tmp_path):
    """Files our trainer wrote before the CDC blocks carried the layout-only norm: all of them missing is fine."""
    depths = OFFICIAL["lite-mono-tiny"][1]
    unused = {
        f"encoder.stages.{s}.{j}.norm.{p}" for s in range(3) for j in range(depths[s] - 1) for p in ("weight", "bias")
    }
    assert len(unused) == 24
    net = build("litemono-tiny", seed=3)
    sd = {k: v for k, v in net.state_dict().items() if k not in unused}
    torch.save(sd, tmp_path / "old.pth")
    fresh = build("litemono-tiny")
    load_checkpoint(fresh, tmp_path / "old.pth")
    assert torch.equal(fresh.encoder.stem2[0].conv.weight, net.encoder.stem2[0].conv.weight)
    # but only all of them: one missing alone is a broken file
    torch.save({k: v for k, v in net.state_dict().items() if k != "encoder.stages.0.0.norm.bias"}, tmp_path / "bad.pth")
    with pytest.raises(UserError, match=r"1 missing keys: encoder.stages.0.0.norm.bias"):
        load_checkpoint(fresh, tmp_path / "bad.pth")


def test_checkpoint_with_wrong_names_is_a_clear_error(tmp_path):
    net = build("litemono-tiny")
    sd = {k.replace("stem2", "stem_two"): v for k, v in net.state_dict().items()}
    torch.save(sd, tmp_path / "model.pth")
    with pytest.raises(UserError, match=r"model.pth: does not match .*missing keys: encoder.stem2.0.conv.weight"):
        load_checkpoint(build("litemono-tiny"), tmp_path / "model.pth")
    (tmp_path / "junk.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(UserError, match="not a readable PyTorch checkpoint"):
        load_checkpoint(net, tmp_path / "junk.pth")


def test_export_from_official_files(tmp_path):
    import onnx

    from perception.export import export_model

    save_official(tmp_path / "ckpt", "lite-mono-tiny")
    card = get_card("litemono-tiny").at_size(192, 64)
    report = export_model(card, tmp_path / "t.onnx", checkpoint=tmp_path / "ckpt")
    assert report["max_abs_diff"] <= 1e-4
    model = onnx.load(report["path"])
    assert {p.key: p.value for p in model.metadata_props}["weights"] == "trained"


def test_the_unused_norm_is_frozen_and_has_no_effect():
    net = LiteMonoEncoder("tiny").eval()
    x = torch.rand(1, 3, 64, 192)
    block = net.stages[1][0]
    assert not block.norm.weight.requires_grad and not block.norm.bias.requires_grad
    with torch.no_grad():
        before = net(x)[2]
        block.norm.weight.fill_(3.0)
        block.norm.bias.fill_(-1.0)
        after = net(x)[2]
    assert torch.equal(before, after)


# --- official initialisation ---------------------------------------------------------------


def test_encoder_init_is_the_official_kaiming_fan_out():
    torch.manual_seed(0)
    enc = LiteMonoEncoder("base")
    cases = {
        "downsample_layers.2.0.conv.weight": 128 * 9,  # conv (128, 163, 3, 3): fan_out = 128 * 3 * 3
        "stages.2.0.ddwconv.conv.weight": 128 * 9,  # depthwise (128, 1, 3, 3)
        "stages.2.0.pwconv1.weight": 768,  # Linear(128, 768): fan_out = 768
        "stages.2.9.xca.qkv.weight": 384,
    }
    sd = enc.state_dict()
    for key, fan_out in cases.items():
        w = sd[key]
        assert float(w.mean()) == pytest.approx(0.0, abs=0.1 * math.sqrt(2 / fan_out)), key
        assert float(w.std()) == pytest.approx(math.sqrt(2 / fan_out), rel=0.06), key
    # biases stay at PyTorch's default uniform(+-1/sqrt(fan_in)); norms are 1 / 0; layer scale 1e-6
    bias = sd["stages.2.0.pwconv1.bias"]
    assert 0 < float(bias.abs().max()) <= 1 / math.sqrt(128)
    for key in ("stages.2.9.norm", "stages.2.9.norm_xca", "stages.1.0.bn1", "downsample_layers.0.0.bn_gelu.bn"):
        assert torch.equal(sd[f"{key}.weight"], torch.ones(sd[f"{key}.weight"].shape)), key
        assert not sd[f"{key}.bias"].any(), key
    assert torch.allclose(sd["stages.1.0.gamma"], torch.full((80,), 1e-6))


@pytest.mark.parametrize("arch", ["litemono", "rtsmono-xs"])
def test_decoder_init_is_truncated_normal_0_02_with_zero_bias(arch):
    dec = build(arch).decoder
    weights = [m.weight.flatten() for m in dec.modules() if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear))]
    biases = [m.bias for m in dec.modules() if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear)) and m.bias is not None]
    w = torch.cat(weights).detach()
    assert float(w.std()) == pytest.approx(0.02, rel=0.03)
    assert float(w.abs().max()) < 0.02 * 6
    assert biases and not any(b.any() for b in biases)


# --- load_encoder_init (uavdepth train --init) -----------------------------------------------


@pytest.mark.parametrize("arch,model", [("rtsmono-xs", "lite-mono-small"), ("rtsmono-s", "lite-mono")])
def test_encoder_init_from_an_official_folder(tmp_path, arch, model):
    enc, _ = save_official(tmp_path, model)
    net, fresh = build(arch), build(arch)
    assert load_encoder_init(net, tmp_path) == {"lite-mono-small": "small", "lite-mono": "base"}[model]
    assert all(torch.equal(net.encoder.state_dict()[k], v) for k, v in enc.items())
    # the decoder is left at its initialisation
    assert all(torch.equal(v, fresh.decoder.state_dict()[k]) for k, v in net.decoder.state_dict().items())
    # the encoder.pth file itself works too, and the dilations stay the network's
    net2 = build(arch)
    load_encoder_init(net2, tmp_path / "encoder.pth")
    assert torch.equal(net2.encoder.stages[1][2].pwconv2.weight, enc["stages.1.2.pwconv2.weight"])


def test_encoder_init_of_the_wrong_variant_says_which_it_is(tmp_path):
    save_official(tmp_path, "lite-mono")
    with pytest.raises(UserError, match=r"holds a lite-mono encoder .*depths 4/4/10.*is lite-mono-small"):
        load_encoder_init(build("rtsmono-xs"), tmp_path)
    save_official(tmp_path / "t", "lite-mono-tiny")
    with pytest.raises(UserError, match=r"holds a lite-mono-tiny encoder \(dims 32/64/128"):
        load_encoder_init(LiteMono("8m"), tmp_path / "t")
    torch.save({"conv.weight": torch.zeros(3)}, tmp_path / "other.pth")
    with pytest.raises(UserError, match="not a Lite-Mono encoder checkpoint"):
        load_encoder_init(build("rtsmono-xs"), tmp_path / "other.pth")
    with pytest.raises(UserError, match="Lite-Mono encoder"):
        load_encoder_init(build("resnet18"), tmp_path)


def test_encoder_init_from_imagenet_pretraining_and_our_own_checkpoint(tmp_path):
    import argparse

    enc = random_state(official_encoder_layout("lite-mono-small"), 5)
    head = {"norm.weight": torch.ones(128), "norm.bias": torch.zeros(128)}
    head |= {"head.weight": torch.zeros(1000, 128), "head.bias": torch.zeros(1000)}
    pretrain = {"model": {**enc, **head}, "epoch": 3, "args": argparse.Namespace(lr=1e-3)}
    torch.save(pretrain, tmp_path / "pretrain.pth")
    net = build("rtsmono-xs")
    load_encoder_init(net, tmp_path / "pretrain.pth")
    assert torch.equal(net.encoder.stem2[0].conv.weight, enc["stem2.0.conv.weight"])
    # a mis-shaped tensor in an otherwise right file is still refused
    torch.save({**enc, "stages.0.0.gamma": torch.zeros(3)}, tmp_path / "bad.pth")
    with pytest.raises(UserError, match=r"mis-shaped .*stages.0.0.gamma \(3,\) != \(48,\)"):
        load_encoder_init(build("rtsmono-xs"), tmp_path / "bad.pth")
    ours = build("rtsmono-xs", seed=4)
    torch.save({"encoder": ours.encoder.state_dict(), "decoder": ours.decoder.state_dict()}, tmp_path / "ours.pth")
    load_encoder_init(net, tmp_path / "ours.pth")
    assert torch.equal(net.encoder.stem2[0].conv.weight, ours.encoder.stem2[0].conv.weight)
