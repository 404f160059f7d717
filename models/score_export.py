"""Score an ONNX forecaster on an export's samples (X.npy, Y.npy of `sim-server export` or
`coordinator export`) with onnxruntime: mean class accuracy, mean IoU and other agents'
recall per future frame, the metrics of `agent eval-forecast` (metrics.py).

`agent eval-forecast` scores the Rust path on each seed's ground truth; this scores any
export, such as the same seeds driven closed-loop, so that the two can be set side by side:

  target/release/sim-server export scenarios/crisscross.yaml --episodes 40 --seed 0 --out /tmp/gt
  target/release/coordinator export scenarios/crisscross.yaml --closed-loop reactive --episodes 40 --seed 0 --out /tmp/driven
  python models/score_export.py /tmp/gt /tmp/driven --model models/forecaster.onnx

Needs numpy and onnxruntime (requirements-ort.txt).
"""

import argparse
import json
import os
import sys

import numpy as np
import onnxruntime as ort

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import metrics  # noqa: E402

PRIOR_LEVELS = 255.0  # mate-track's prior.rs, as train.py reads it


def score(session, export_dir):
    x = np.load(os.path.join(export_dir, "X.npy"), mmap_mode="r")
    y = np.load(os.path.join(export_dir, "Y.npy"), mmap_mode="r")
    with open(os.path.join(export_dir, "meta.json")) as f:
        meta = json.load(f)
    inp = session.get_inputs()[0]
    channels = inp.shape[1]
    if x.shape[1] != channels:
        sys.exit(f"{export_dir}: samples of {x.shape[1]} channels, the model reads {channels} "
                 "(a model on the prior needs an export with --prior)")
    prior = meta["x"].get("prior")
    first_prior = prior["first_channel"] if prior else channels
    t_future = y.shape[1]
    conf = metrics.Confusion(t_future)
    for i in range(len(x)):
        xi = x[i : i + 1].astype(np.float32)
        xi[:, first_prior:] /= PRIOR_LEVELS
        logits = session.run(None, {inp.name: xi})[0]
        pred = logits.reshape(1, t_future, metrics.CLASSES, *logits.shape[2:]).argmax(2)
        conf.add(pred, y[i : i + 1])
    return len(x), meta.get("episodes_from", {"kind": "ground truth"}), conf


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("exports", nargs="+", help="export directories (X.npy, Y.npy, meta.json)")
    p.add_argument("--model", default="models/forecaster.onnx")
    p.add_argument("--json", help="also write every export's figures here")
    p.add_argument("--check-against", metavar="JSON",
                   help="`agent eval-forecast --json` of the same episodes: fail unless one export's mean "
                        "accuracy and mIoU per frame equal it within 0.1 points (onnxruntime against tract)")
    args = p.parse_args()
    if args.check_against and len(args.exports) != 1:
        p.error("--check-against: give one export")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    session = ort.InferenceSession(args.model, opts, providers=["CPUExecutionProvider"])
    rows = []
    for d in args.exports:
        n, source, conf = score(session, d)
        m = conf.m.astype(np.float64)
        # recall[t][c]: of class c's cells at frame t, the share called c.
        recall = np.diagonal(m, axis1=1, axis2=2) / np.maximum(m.sum(axis=2), 1)
        row = {"export": d, "samples": n, "episodes_from": source,
               "accuracy": conf.accuracy().tolist(), "miou": conf.miou().tolist(),
               "recall": {"null": recall[:, 0].tolist(), "ego": recall[:, 1].tolist(),
                          "allo": recall[:, 2].tolist()}}
        rows.append(row)
        frames = lambda r: ", ".join(f"{100 * v:.1f}" for v in r)  # noqa: E731
        print(f"{d} ({n} samples, {source.get('kind')}{', ' + source['driver'] if 'driver' in source else ''}): "
              f"mean accuracy {100 * conf.accuracy().mean():.1f} %, mIoU {100 * conf.miou().mean():.1f} %; "
              f"recall t = 1..{len(recall)}: ego {frames(recall[:, 1])}; other agents {frames(recall[:, 2])}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    if args.check_against:
        with open(args.check_against) as f:
            rust = json.load(f)
        for key in ("accuracy", "miou"):
            worst = max(abs(a - b) for a, b in zip(rows[0][key], rust[key], strict=True))
            if worst > 1e-3:
                sys.exit(f"{key}: {rows[0][key]} here, {rust[key]} in {args.check_against} "
                         f"({100 * worst:.2f} points apart)")
        print(f"equal to {args.check_against} within 0.1 points")


if __name__ == "__main__":
    main()
