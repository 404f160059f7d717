"""Does another shape of network close tract's gap to onnxruntime? Exports untrained variants
of the shipped network to ONNX; latency does not depend on the weights, so
`agent bench-forecast --model FILE` on each compares the two engines on that graph.

Variants (all [1, 10, 96, 96] -> [1, 15, 96, 96], as the shipped model):
- patch:      the shipped architecture (forecaster.PatchForecaster).
- head1x1:    the same with a 1x1 output convolution: no im2col for the layer that takes a
              third of tract's time.
- separable:  every 3x3 convolution split into a depthwise 3x3 and a pointwise 1x1
              (MobileNet style), widths 96 / 192 so the capacity stays comparable.

Usage (from the repo root, with the training venv):
  models/.venv/bin/python models/speed_probe.py --out target/speed-probe
  for f in target/speed-probe/*.onnx; do
    target/release/agent bench-forecast --model $f --python target/ort-venv/bin/python
  done
"""

import argparse
import os
import sys

import torch
import torch.nn as nn
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import forecaster as fc  # noqa: E402


def separable(cin, cout, stride=1, dilation=1):
    return nn.Sequential(
        nn.Conv2d(cin, cin, 3, stride=stride, padding=dilation, dilation=dilation, groups=cin, bias=False),
        nn.BatchNorm2d(cin),
        nn.ReLU(inplace=True),
        nn.Conv2d(cin, cout, 1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class SeparableForecaster(fc.PatchForecaster):
    def __init__(self, t_past=5, t_future=5, widths=(96, 192), patch=4):
        super().__init__(t_past, t_future, widths, patch)
        c1, c2 = widths
        self.enc1 = separable(c1, c1)
        self.enc2 = nn.Sequential(separable(c1, c2, stride=2), separable(c2, c2, dilation=2),
                                  separable(c2, c2, dilation=4))
        self.dec1 = separable(c2 + c1, c1)
        out = t_future * fc.CLASSES * patch * patch
        self.out = nn.Sequential(nn.Conv2d(c1, c1, 3, padding=1, groups=c1), nn.Conv2d(c1, out, 1))


class Head1x1Forecaster(fc.PatchForecaster):
    def __init__(self, t_past=5, t_future=5, widths=(48, 96), patch=4):
        super().__init__(t_past, t_future, widths, patch)
        self.out = nn.Conv2d(widths[0], t_future * fc.CLASSES * patch * patch, 1)


VARIANTS = {"patch": fc.PatchForecaster, "head1x1": Head1x1Forecaster, "separable": SeparableForecaster}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="target/speed-probe")
    args = p.parse_args()
    os.makedirs(args.out, exist_ok=True)
    torch.manual_seed(0)
    for name, make in VARIANTS.items():
        net = make().eval()
        path = os.path.join(args.out, f"{name}.onnx")
        torch.onnx.export(net, (torch.zeros(1, 10, 96, 96),), path, input_names=["bev_history"],
                          output_names=["occupancy_logits"], opset_version=17, dynamo=False)
        params = sum(p.numel() for p in net.parameters())
        print(f"{path}: {params / 1e3:.0f} k parameters, {fc.multiply_adds(net) / 1e6:.0f} M multiply-adds")


if __name__ == "__main__":
    main()
