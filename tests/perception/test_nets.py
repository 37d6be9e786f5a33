"""PyTorch definitions: published sizes, configurable dilations (official checkpoints: test_official_checkpoint)."""

import pytest

torch = pytest.importorskip("torch")

from perception.nets import ARCHITECTURES, PAPER, build, count_gflops, count_params  # noqa: E402
from perception.nets.litemono import LiteMonoEncoder  # noqa: E402
from perception.registry import get_card  # noqa: E402


@pytest.mark.parametrize("name", sorted(PAPER))
def test_params_within_5_percent_of_the_paper(name):
    params_m = count_params(build(name)) / 1e6
    assert params_m == pytest.approx(PAPER[name][0], rel=0.05)


def test_sdecoder_is_about_0_2m_params():
    for name in ("rtsmono-xs", "rtsmono-s"):
        assert count_params(build(name).decoder) / 1e6 == pytest.approx(0.2, rel=0.15)
    # the base encoder alone is the published 2.848 M (counting the CDC blocks' unused norms, as the paper does)
    assert count_params(build("rtsmono-s").encoder) / 1e6 == pytest.approx(2.848, abs=0.0005)


@pytest.mark.parametrize("name", ["rtsmono-xs", "rtsmono-s"])
def test_flops_within_15_percent_of_the_paper(name):
    assert count_gflops(build(name), 192, 640) == pytest.approx(PAPER[name][1], rel=0.15)


@pytest.mark.parametrize("name", ["rtsmono-xs", "litemono-tiny", "resnet18", "posenet"])
def test_cards_carry_the_measured_sizes(name):
    card, net = get_card(name), build(name)
    assert card.params == count_params(net)
    w, h = card.input.size
    assert card.gflops == pytest.approx(count_gflops(net, h, w), rel=0.01)


@pytest.mark.parametrize("name", ARCHITECTURES)
def test_every_card_carries_the_measured_params(name):
    assert get_card(name).params == count_params(build(name))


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
