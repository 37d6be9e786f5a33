"""PyTorch definitions: published sizes, official Lite-Mono state-dict layout, configurable dilations."""

import pytest

torch = pytest.importorskip("torch")

from flights.common.errors import UserError  # noqa: E402
from perception.export import load_checkpoint  # noqa: E402
from perception.nets import PAPER, build, count_gflops, count_params  # noqa: E402
from perception.nets.litemono import LiteMono, LiteMonoEncoder  # noqa: E402
from perception.registry import get_card  # noqa: E402


@pytest.mark.parametrize("name", sorted(PAPER))
def test_params_within_5_percent_of_the_paper(name):
    params_m = count_params(build(name)) / 1e6
    assert params_m == pytest.approx(PAPER[name][0], rel=0.05)


def test_sdecoder_is_about_0_2m_params():
    for name in ("rtsmono-xs", "rtsmono-s"):
        assert count_params(build(name).decoder) / 1e6 == pytest.approx(0.2, rel=0.15)
    # the base encoder alone is the published 2.848 M
    assert count_params(build("rtsmono-s").encoder) / 1e6 == pytest.approx(2.848, rel=0.01)


@pytest.mark.parametrize("name", ["rtsmono-xs", "rtsmono-s"])
def test_flops_within_15_percent_of_the_paper(name):
    assert count_gflops(build(name), 192, 640) == pytest.approx(PAPER[name][1], rel=0.15)


@pytest.mark.parametrize("name", ["rtsmono-xs", "litemono-tiny", "resnet18", "posenet"])
def test_cards_carry_the_measured_sizes(name):
    card, net = get_card(name), build(name)
    assert card.params == count_params(net)
    w, h = card.input.size
    assert card.gflops == pytest.approx(count_gflops(net, h, w), rel=0.01)


def _official_encoder_keys(dims, depths):
    """The key -> shape layout of the official Lite-Mono encoder.pth, written from its published naming."""
    d0 = dims[0]
    keys = {}

    def bn(prefix, c):
        for k in ("weight", "bias", "running_mean", "running_var"):
            keys[f"{prefix}.{k}"] = (c,)
        keys[f"{prefix}.num_batches_tracked"] = ()

    keys["downsample_layers.0.0.conv.weight"] = (d0, 3, 3, 3)
    for i in range(3):
        if i:
            keys[f"downsample_layers.0.{i}.conv.weight"] = (d0, d0, 3, 3)
        bn(f"downsample_layers.0.{i}.bn_gelu.bn", d0)
    keys["stem2.0.conv.weight"] = (d0, d0 + 3, 3, 3)
    for i in (1, 2):
        keys[f"downsample_layers.{i}.0.conv.weight"] = (dims[i], 2 * dims[i - 1] + 3, 3, 3)
    for s, (c, n) in enumerate(zip(dims, depths)):
        for j in range(n - 1):
            p = f"stages.{s}.{j}"
            keys[f"{p}.ddwconv.conv.weight"] = (c, 1, 3, 3)
            bn(f"{p}.bn1", c)
            keys[f"{p}.pwconv1.weight"], keys[f"{p}.pwconv1.bias"] = (6 * c, c), (6 * c,)
            keys[f"{p}.pwconv2.weight"], keys[f"{p}.pwconv2.bias"] = (c, 6 * c), (c,)
            keys[f"{p}.gamma"] = (c,)
        p = f"stages.{s}.{n - 1}"
        if s == 0:
            keys[f"{p}.pos_embd.token_projection.weight"] = (c, 64, 1, 1)
            keys[f"{p}.pos_embd.token_projection.bias"] = (c,)
        for norm in ("norm_xca", "norm"):
            keys[f"{p}.{norm}.weight"], keys[f"{p}.{norm}.bias"] = (c,), (c,)
        keys[f"{p}.gamma_xca"], keys[f"{p}.gamma"] = (c,), (c,)
        keys[f"{p}.xca.temperature"] = (8, 1, 1)
        keys[f"{p}.xca.qkv.weight"], keys[f"{p}.xca.qkv.bias"] = (3 * c, c), (3 * c,)
        keys[f"{p}.xca.proj.weight"], keys[f"{p}.xca.proj.bias"] = (c, c), (c,)
        keys[f"{p}.pwconv1.weight"], keys[f"{p}.pwconv1.bias"] = (6 * c, c), (6 * c,)
        keys[f"{p}.pwconv2.weight"], keys[f"{p}.pwconv2.bias"] = (c, 6 * c), (c,)
    return keys


def _official_decoder_keys(dims):
    dec = [c // 2 for c in dims]
    keys, k = {}, 0
    for i in (2, 1, 0):
        c_in = dims[-1] if i == 2 else dec[i + 1]
        keys[f"decoder.{k}.conv.conv.weight"], keys[f"decoder.{k}.conv.conv.bias"] = (dec[i], c_in, 3, 3), (dec[i],)
        c_in = dec[i] + (dims[i - 1] if i > 0 else 0)
        keys[f"decoder.{k + 1}.conv.conv.weight"] = (dec[i], c_in, 3, 3)
        keys[f"decoder.{k + 1}.conv.conv.bias"] = (dec[i],)
        k += 2
    for s in range(3):
        keys[f"decoder.{6 + s}.conv.weight"], keys[f"decoder.{6 + s}.conv.bias"] = (1, dec[s], 3, 3), (1,)
    return keys


def _random_state(layout, seed):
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


@pytest.mark.parametrize(
    "variant,arch,dims,depths",
    [("base", "litemono", (48, 80, 128), (4, 4, 10)), ("tiny", "litemono-tiny", (32, 64, 128), (4, 4, 7))],
)
def test_official_lite_mono_checkpoint_loads_strictly(tmp_path, variant, arch, dims, depths):
    enc_layout, dec_layout = _official_encoder_keys(dims, depths), _official_decoder_keys(dims)
    net = LiteMono(variant)
    # our layout is exactly the official one: same names, same shapes
    assert {k: tuple(v.shape) for k, v in net.encoder.state_dict().items()} == enc_layout
    assert {k: tuple(v.shape) for k, v in net.decoder.state_dict().items()} == dec_layout
    enc, dec = _random_state(enc_layout, 1), _random_state(dec_layout, 2)
    torch.save({**enc, "height": 192, "width": 640}, tmp_path / "encoder.pth")  # the official files carry these
    torch.save(dec, tmp_path / "depth.pth")
    net.encoder.load_state_dict(enc, strict=True)
    fresh = build(arch)
    load_checkpoint(fresh, tmp_path)
    key = "stages.2.3.pwconv1.weight"
    assert torch.equal(fresh.encoder.state_dict()[key], enc[key])
    assert torch.equal(fresh.decoder.state_dict()["decoder.7.conv.weight"], dec["decoder.7.conv.weight"])
    if variant == "tiny":  # exporting from the official files: a trained model, parity-checked
        import onnx

        from perception.export import export_model

        card = get_card(arch).at_size(192, 64)
        report = export_model(card, tmp_path / "t.onnx", checkpoint=tmp_path)
        assert report["max_abs_diff"] <= 1e-4
        meta = {p.key: p.value for p in onnx.load(report["path"]).metadata_props}
        assert meta["weights"] == "trained"


def test_checkpoint_with_wrong_names_is_a_clear_error(tmp_path):
    net = build("litemono-tiny")
    sd = {k.replace("stem2", "stem_two"): v for k, v in net.state_dict().items()}
    torch.save(sd, tmp_path / "model.pth")
    with pytest.raises(UserError, match=r"model.pth: does not match .*missing keys: encoder.stem2.0.conv.weight"):
        load_checkpoint(build("litemono-tiny"), tmp_path / "model.pth")
    (tmp_path / "junk.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(UserError, match="not a readable PyTorch checkpoint"):
        load_checkpoint(net, tmp_path / "junk.pth")


def test_any_size_divisible_by_16_and_configurable_dilations():
    enc = LiteMonoEncoder("small", 320, 1024)
    assert enc.dilations[2] == (1, 2, 5, 2, 4, 10)  # the published 1024x320 setting
    assert LiteMonoEncoder("base").dilations[2] == (1, 2, 3, 1, 2, 3, 2, 4, 6)
    custom = LiteMonoEncoder("tiny", dilations=((1, 1, 1), (1, 1, 1), (1, 1, 1, 1, 1, 1)))
    assert custom.stages[2][0].ddwconv.conv.dilation == (1, 1)
    with pytest.raises(ValueError, match="dilations"):
        LiteMonoEncoder("tiny", dilations=((1, 2), (1, 2, 3), (1, 2, 3, 2, 4, 6)))
    with torch.no_grad():
        feats = custom(torch.rand(1, 3, 80, 208))
    assert [tuple(f.shape[1:]) for f in feats] == [(32, 20, 52), (64, 10, 26), (128, 5, 13)]
    with pytest.raises(ValueError, match="divisible by 16"):
        custom.fix_input_size(81, 208)


def test_rtsmono_and_resnet_output_full_resolution_disparity():
    x = torch.rand(2, 3, 64, 192)
    with torch.no_grad():
        for name in ("rtsmono-xs", "resnet18"):
            disp = build(name)(x)[("disp", 0)]
            assert disp.shape == (2, 1, 64, 192) and float(disp.min()) >= 0 and float(disp.max()) <= 1
        pose = build("posenet")(torch.rand(2, 6, 64, 192))
    assert pose.shape == (2, 6) and float(pose.abs().max()) < 1.0
