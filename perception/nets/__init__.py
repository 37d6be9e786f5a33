"""PyTorch definitions of the networks (needs the ``train`` extra: torch).

:func:`build` makes a network by its card's ``architecture`` name, seeded so
an untrained built-in is the same network everywhere; :data:`PAPER` holds the
published sizes the tests check against.
"""

from __future__ import annotations

ARCHITECTURES = (
    "rtsmono-xs",
    "rtsmono-s",
    "litemono-tiny",
    "litemono-small",
    "litemono",
    "litemono-8m",
    "resnet18",
    "posenet",
)

# Published sizes: (params in millions, GFLOPs at 640x192 or None when the paper gives none we check).
PAPER = {
    "rtsmono-xs": (2.4, 6.0),
    "rtsmono-s": (3.0, 6.3),
    "litemono-tiny": (2.2, None),
    "litemono-small": (2.5, None),
    "litemono": (3.1, None),
    "litemono-8m": (8.7, None),
    "resnet18": (14.3, None),  # Monodepth2's ResNet-18 depth network
}


def build(architecture: str, height: int = 192, width: int = 640, seed: int = 0, dilations=None):
    """A network in eval mode, initialised from ``torch.manual_seed(seed)``."""
    import torch

    torch.manual_seed(seed)
    kw = {} if dilations is None else {"dilations": dilations}
    if architecture.startswith("rtsmono-"):
        from perception.nets.rtsmono import RTSMono

        net = RTSMono(architecture.split("-", 1)[1], height, width, **kw)
    elif architecture.startswith("litemono"):
        from perception.nets.litemono import LiteMono

        variant = {"litemono": "base", "litemono-tiny": "tiny", "litemono-small": "small", "litemono-8m": "8m"}
        if architecture not in variant:
            raise ValueError(f"unknown architecture {architecture!r}")
        net = LiteMono(variant[architecture], height, width, **kw)
    elif architecture == "resnet18":
        from perception.nets.resnet import ResNetDepth

        net = ResNetDepth()
    elif architecture == "posenet":
        from perception.nets.resnet import PoseNet

        net = PoseNet()
    else:
        raise ValueError(f"unknown architecture {architecture!r}; known: {', '.join(ARCHITECTURES)}")
    return net.eval()


def count_params(net) -> int:
    return sum(p.numel() for p in net.parameters())


def count_gflops(net, height: int = 192, width: int = 640) -> float:
    """Multiply-accumulates x 1e-9 of one forward pass (torch's FLOP counter / 2: convs, linears, matmuls)."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    channels = 6 if net.__class__.__name__ == "PoseNet" else 3
    x = torch.rand(1, channels, height, width)
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        net(x)
    return counter.get_total_flops() / 2e9
