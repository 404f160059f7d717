"""The occupancy forecaster Phi (paper eq. 1) and the metrics the paper reports.

Input  X: [B, 2*T_PAST, S, S] float, 0/1 (lidar hits and own footprint per past frame,
          built by mate_wire::history::History, aligned to the current pose).
Output  : [B, T_FUTURE*3, S, S] logits, channel t*3 + c for future frame t+1 and class c
          (0 null, 1 ego, 2 allo). The exported graph ends at the logits and the agent applies
          the softmax over each cell's 3 classes: tract 0.23 ran an in-graph softmax over the
          class axis of the 5-D view in ~50 ms, five times the whole network.

Four architectures (train.py --arch):
- "patch" (shipped): space-to-depth by 4 (a stride-4 4x4 convolution) to 24x24, a small U-Net
  at 24x24 and 12x12 with dilated convolutions, and depth-to-space by 4 back to 96x96 (each
  low-resolution cell predicts its 4x4 block). Every convolution then has 48 to 240 output
  channels: tract's matrix kernels run 16 output rows at a time and pack the im2col operand
  once per column panel, so layers with 15-16 output channels at full resolution (the U-Net's
  head) ran at ~16 G multiply-adds/s against ~60 for 240 (`agent bench-forecast --profile`).
- "motion": the patch network with rectified differences of consecutive lidar frames as
  extra stem input (what filled and what emptied between frames), computed in the graph.
- "residual": the patch network on the kinematic prior (train.py --prior), which it also
  adds to its logits through a learned 1x1 map.
- "unet" (the earlier model): three stride-2 stages to 12x12, nearest upsampling back, and a
  full-resolution head that also sees the input.
Both reach across the raster within the horizon (a car at 14 m/s moves 35 m = 70 cells in
2.5 s): the receptive field spans more than 96 cells.
"""

import torch
import torch.nn as nn
import torch.nn.functional as F

from metrics import CLASSES, Confusion  # noqa: F401  (train.py reads them from here)


def conv(cin, cout, stride=1, dilation=1):
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class UNetForecaster(nn.Module):
    def __init__(self, t_past=5, t_future=5, widths=(16, 32, 64), head=16, prior=0):
        super().__init__()
        c1, c2, c3 = widths
        cin = 2 * t_past + prior
        self.t_future = t_future
        self.enc1 = nn.Sequential(conv(cin, c1, stride=2), conv(c1, c1))
        self.enc2 = nn.Sequential(conv(c1, c2, stride=2), conv(c2, c2))
        self.enc3 = nn.Sequential(conv(c2, c3, stride=2), conv(c3, c3, dilation=2), conv(c3, c3, dilation=4))
        self.dec2 = conv(c3 + c2, c2)
        self.dec1 = conv(c2 + c1, c1)
        self.mix = nn.Sequential(nn.Conv2d(c1 + cin, head, 1), nn.ReLU(inplace=True))
        self.out = nn.Conv2d(head, t_future * CLASSES, 3, padding=1)

    def forward(self, x):
        e1 = self.enc1(x)
        e2 = self.enc2(e1)
        e3 = self.enc3(e2)
        d2 = self.dec2(torch.cat([F.interpolate(e3, scale_factor=2.0, mode="nearest"), e2], 1))
        d1 = self.dec1(torch.cat([F.interpolate(d2, scale_factor=2.0, mode="nearest"), e1], 1))
        full = torch.cat([F.interpolate(d1, scale_factor=2.0, mode="nearest"), x], 1)
        return self.out(self.mix(full))


class PatchForecaster(nn.Module):
    """`prior`: input channels after the History's 2·T⁻, the kinematic prior of
    `sim-server export --prior` (mate-track's prior.rs), read by the stem like the rest."""

    def __init__(self, t_past=5, t_future=5, widths=(48, 96), patch=4, prior=0):
        super().__init__()
        c1, c2 = widths
        self.t_future = t_future
        self.stem = nn.Sequential(
            nn.Conv2d(2 * t_past + prior, c1, patch, stride=patch, bias=False), nn.BatchNorm2d(c1), nn.ReLU(inplace=True)
        )
        self.enc1 = conv(c1, c1)
        self.enc2 = nn.Sequential(conv(c1, c2, stride=2), conv(c2, c2, dilation=2), conv(c2, c2, dilation=4))
        self.dec1 = conv(c2 + c1, c1)
        self.out = nn.Conv2d(c1, t_future * CLASSES * patch * patch, 3, padding=1)
        # DepthToSpace: output channel k takes low-resolution channels k*patch^2 .. +patch^2.
        self.to_full = nn.PixelShuffle(patch)

    def forward(self, x):
        return self.forward_from(x)

    def forward_from(self, x):
        e1 = self.enc1(self.stem(x))
        e2 = self.enc2(e1)
        d1 = self.dec1(torch.cat([F.interpolate(e2, scale_factor=2.0, mode="nearest"), e1], 1))
        return self.to_full(self.out(d1))


class MotionPatchForecaster(PatchForecaster):
    """The patch network given explicit motion: before the stem, the change between each pair
    of consecutive aligned lidar frames, split into cells that filled (relu(h[k+1] - h[k]))
    and cells that emptied (relu(h[k] - h[k+1])). Static structure cancels in an aligned pair,
    so these channels hold only what moved: a car's leading edge fills, its trailing edge
    empties. The stem rectifies only after summing over its 4x4 patch, so by itself it sees a
    patch's net change, not each cell's. The differences are a fixed 1x1 convolution inside
    the graph, so the input tensor (History) is unchanged. Measured: no better than "patch"
    (models/README.md, "Motion input")."""

    def __init__(self, t_past=5, t_future=5, widths=(48, 96), patch=4, prior=0):
        if prior:
            raise ValueError("the motion architecture does not read a prior")
        super().__init__(t_past, t_future, widths, patch)
        c1 = widths[0]
        pairs = t_past - 1
        diff = torch.zeros(2 * pairs, 2 * t_past, 1, 1)
        for k in range(pairs):
            diff[k, 2 * (k + 1)], diff[k, 2 * k] = 1.0, -1.0  # filled
            diff[pairs + k, 2 * k], diff[pairs + k, 2 * (k + 1)] = 1.0, -1.0  # emptied
        self.register_buffer("diff", diff)
        self.stem = nn.Sequential(
            nn.Conv2d(2 * t_past + 2 * pairs, c1, patch, stride=patch, bias=False),
            nn.BatchNorm2d(c1),
            nn.ReLU(inplace=True),
        )

    def forward(self, x):
        moved = F.relu(F.conv2d(x, self.diff))
        return super().forward_from(torch.cat([x, moved], 1))


class ResidualPatchForecaster(PatchForecaster):
    """The patch network on the kinematic prior, which it reads as input and also adds to its
    logits: a learned 1x1 map from the prior's T+ planes to the 3·T+ logit channels, started
    at +4 on each frame's allo logit (a cell the roll-out fills at probability 1 starts about
    as allo as the network's own certain cells). The stem sees the prior only pooled over its
    4x4 patches; this path keeps each cell of it, so the network learns a correction to the
    roll-out rather than the roll-out itself."""

    def __init__(self, t_past=5, t_future=5, widths=(48, 96), patch=4, prior=0):
        if prior != t_future:
            raise ValueError("the residual architecture needs the prior's T+ planes (train.py --prior)")
        super().__init__(t_past, t_future, widths, patch, prior)
        self.prior = prior
        self.skip = nn.Conv2d(prior, t_future * CLASSES, 1, bias=False)
        with torch.no_grad():
            self.skip.weight.zero_()
            for t in range(t_future):
                self.skip.weight[t * CLASSES + 2, t] = 4.0

    def forward(self, x):
        return self.forward_from(x) + self.skip(x[:, -self.prior :])


ARCHITECTURES = {
    "patch": PatchForecaster,
    "motion": MotionPatchForecaster,
    "residual": ResidualPatchForecaster,
    "unet": UNetForecaster,
}


def multiply_adds(net, size=96, channels=10):
    """Multiply-adds of one forward pass, counted over the convolutions."""
    total = 0

    def hook(module, inp, out):
        nonlocal total
        k = module.kernel_size[0] * module.kernel_size[1] * module.in_channels // module.groups
        total += out.numel() * k

    handles = [m.register_forward_hook(hook) for m in net.modules() if isinstance(m, nn.Conv2d)]
    with torch.no_grad():
        net.eval()(torch.zeros(1, channels, size, size))
    for h in handles:
        h.remove()
    return total
