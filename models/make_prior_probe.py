"""Writes agent/tests/data/prior-probe.onnx, the fixture of agent/tests/prior.rs: a network
that reads the kinematic prior (input [1, 2·T⁻ + T⁺, 96, 96], mate-track's prior.rs) and
does nothing else with its input. A 1x1 convolution gives, for each future frame t, the
logit 20 · (prior_t − 1/2) to "allo" and 0 to "null" and "ego", so the test can compute from
the prior alone what the agent's forecast must be.

Usage (from the repo root): models/.venv/bin/python models/make_prior_probe.py
"""

import os

import torch

T_PAST, T_FUTURE, CLASSES, ALLO = 5, 5, 3, 2
HISTORY = 2 * T_PAST


def main():
    conv = torch.nn.Conv2d(HISTORY + T_FUTURE, T_FUTURE * CLASSES, 1)
    with torch.no_grad():
        conv.weight.zero_()
        conv.bias.zero_()
        for t in range(T_FUTURE):
            conv.weight[t * CLASSES + ALLO, HISTORY + t] = 20.0
            conv.bias[t * CLASSES + ALLO] = -10.0
    out = os.path.join("agent", "tests", "data", "prior-probe.onnx")
    torch.onnx.export(conv, (torch.zeros(1, HISTORY + T_FUTURE, 96, 96),), out, input_names=["bev_history"],
                      output_names=["occupancy_logits"], opset_version=17, dynamo=False)
    print(f"wrote {out} ({os.path.getsize(out)} B)")


if __name__ == "__main__":
    main()
