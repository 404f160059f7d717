"""Train the occupancy forecaster on freshly generated CoBEV-Sim scenarios and export ONNX.

Each epoch generates new episodes of every family (the paper: novel scenarios every epoch)
through the `mate` Python package (`pip install ./python`), or with `--data export` through
`sim-server export` and its .npy files; both give the same samples
(python/tests/test_export.py); with `--closed-loop OTHERS` some of them are driven closed-loop
by mate's drivers instead (`coordinator export`). It trains with cross-entropy (paper eq. 1),
validates on a fixed validation set, and keeps the best model. Seeds: training episodes use
TRAIN_SEED + epoch * 1000 + family offset; validation uses VAL_SEED. Both ranges are far
from the evaluation suites, which are recorded in the scenario files and never used here.

Usage (from the repo root):
  python models/train.py --out models/forecaster.onnx
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import forecaster as fc  # noqa: E402

FAMILIES = ["scenarios/crisscross.yaml", "scenarios/blind_corner.yaml", "scenarios/red_light.yaml"]
# mate-track's prior.rs: T⁺ channels of the kinematic prior, bytes of 1/255.
PRIOR_CHANNELS, PRIOR_LEVELS = 5, 255.0


def export(command, scenario, episodes, seed, out, extra):
    cmd = command + [scenario, "--episodes", str(episodes), "--seed", str(seed), "--out", out]
    done = subprocess.run(cmd + extra, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"{' '.join(cmd + extra)} failed:\n{done.stderr}")
    return np.load(os.path.join(out, "X.npy")), np.load(os.path.join(out, "Y.npy"))


def export_options(extra):
    """`sim-server export`'s sample options among `--export-arg`s, as `mate.export_samples`
    takes them; any other argument is refused, since the package could not honour it."""
    p = argparse.ArgumentParser(prog="--export-arg", add_help=False)
    p.add_argument("--stride", type=int, default=1)
    p.add_argument("--max-per-episode", type=int)
    p.add_argument("--include-arrived", action="store_true")
    p.add_argument("--include-static", action="store_true")
    p.add_argument("--prior", action="store_true")
    known, unknown = p.parse_known_args(extra)
    if unknown:
        sys.exit(f"--export-arg {' '.join(unknown)}: not an option of mate.export_samples; use --data export")
    return vars(known)


def package_samples(scenario, episodes, seed, extra):
    import mate  # the Python package, python/README.md

    return mate.export_samples(mate.Scenario.load(scenario), episodes, seed, **export_options(extra))


def as_input(x, prior_channels):
    """X.npy's bytes as the model reads them: the History's 0/1 as they are, the prior's last
    `prior_channels` channels over mate-track's LEVELS (prior.rs), as the agent feeds them."""
    x = x.astype(np.float32)
    if prior_channels:
        x[:, -prior_channels:] /= PRIOR_LEVELS
    return torch.from_numpy(x)


def generate(args, seed, episodes, tmp, driven=0):
    """Each family's `episodes` episodes from seed + 100·family; the first `driven` of them
    driven closed-loop (`coordinator export --closed-loop`), the rest the ground truth's."""
    xs, ys = [], []
    extra = args.export_arg + (["--prior"] if args.prior else [])
    for k, family in enumerate(args.families):
        first = seed + k * 100
        parts = []
        if driven:
            out = os.path.join(tmp, f"{seed}-{k}-driven")
            cmd = [args.coordinator, "export", "--closed-loop", args.closed_loop, "--threads", str(args.threads)]
            parts.append(export(cmd, family, driven, first, out, extra))
            shutil.rmtree(out)
        if episodes > driven:
            if args.data == "package":
                parts.append(package_samples(family, episodes - driven, first + driven, extra))
            else:
                out = os.path.join(tmp, f"{seed}-{k}")
                parts.append(export([args.sim_server, "export"], family, episodes - driven, first + driven, out, extra))
                shutil.rmtree(out)
        xs.extend(x for x, _ in parts)
        ys.extend(y for _, y in parts)
    return np.concatenate(xs), np.concatenate(ys)


def evaluate(net, x, y, t_future, prior_channels, batch=64):
    conf = fc.Confusion(t_future)
    net.eval()
    with torch.no_grad():
        for i in range(0, len(x), batch):
            logits = net(as_input(x[i : i + batch], prior_channels))
            b, _, h, w = logits.shape
            pred = logits.view(b, t_future, fc.CLASSES, h, w).argmax(2).numpy()
            conf.add(pred, y[i : i + batch])
    return conf


def report_reproduction(row, old):
    """Prints this epoch's validation metrics beside the recorded run's, in percentage points."""
    if old is None:
        print(f"epoch {row['epoch']}: not in the record", file=sys.stderr)
        return
    d_acc = 100 * (row["val_accuracy_avg"] - old["val_accuracy_avg"])
    d_miou = 100 * (row["val_miou_avg"] - old["val_miou_avg"])
    print(f"reproduction epoch {row['epoch']}: accuracy {100 * row['val_accuracy_avg']:.2f} % "
          f"(recorded {100 * old['val_accuracy_avg']:.2f}, {d_acc:+.2f} pp), mIoU "
          f"{100 * row['val_miou_avg']:.2f} % (recorded {100 * old['val_miou_avg']:.2f}, {d_miou:+.2f} pp)",
          file=sys.stderr)


def frame_loss(logits, labels, class_weights, time_weights):
    """Cross-entropy over [batch, class, t, h, w] logits; with `time_weights`, frame t's cells
    count w_t times (normalised as PyTorch normalises class weights). Without, PyTorch's own
    weighted mean, so that the recorded runs reproduce."""
    if time_weights is None:
        return F.cross_entropy(logits, labels, weight=class_weights)
    per_cell = F.cross_entropy(logits, labels, weight=class_weights, reduction="none")
    w = class_weights[labels] * time_weights.view(1, -1, 1, 1)
    return (per_cell * time_weights.view(1, -1, 1, 1)).sum() / w.sum()


# Arguments that do not change what a run computes: a checkpoint resumes under other values.
NOT_THE_RUN = {"out", "threads", "check_against", "stop_after", "checkpoint", "data", "sim_server", "coordinator"}


def save_checkpoint(args, net, opt, sched, epochs_done, history, best, spent):
    """The whole training state after `epochs_done` epochs, written atomically."""
    state = {
        "args": {k: v for k, v in vars(args).items() if k not in NOT_THE_RUN},
        "epochs_done": epochs_done,
        "net": net.state_dict(),
        "opt": opt.state_dict(),
        "sched": sched.state_dict(),
        "numpy_rng": np.random.get_state(),
        "torch_rng": torch.get_rng_state(),
        "history": history,
        "best": best,
        "seconds": spent,
    }
    tmp = args.checkpoint + ".tmp"
    torch.save(state, tmp)
    os.replace(tmp, args.checkpoint)


def resume(args, net, opt, sched):
    """Loads `args.checkpoint` into the run; refuses one written with other arguments."""
    state = torch.load(args.checkpoint, weights_only=False)
    # An option left unset equals one a checkpoint's code did not have yet.
    ours = {k: v for k, v in vars(args).items() if k not in NOT_THE_RUN and v is not None}
    state["args"] = {k: v for k, v in state["args"].items() if v is not None}
    if state["args"] != ours:
        differ = sorted(k for k in set(ours) | set(state["args"]) if ours.get(k) != state["args"].get(k))
        sys.exit(f"--checkpoint {args.checkpoint}: written by a run with other arguments ({', '.join(differ)}); "
                 "give another file to start afresh")
    net.load_state_dict(state["net"])
    opt.load_state_dict(state["opt"])
    sched.load_state_dict(state["sched"])
    np.random.set_state(state["numpy_rng"])
    torch.set_rng_state(state["torch_rng"])
    return state["epochs_done"], state["history"], state["best"], state["seconds"]


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", choices=["package", "export"], default="package",
                   help="where the samples come from: the mate package (pip install ./python), or "
                        "`--sim-server`'s export subcommand and its .npy files; the same samples either way")
    p.add_argument("--sim-server", default="target/release/sim-server", help="with --data export")
    p.add_argument("--closed-loop", choices=["non-reactive", "reactive", "reserving"], metavar="OTHERS",
                   help="train also on closed-loop episodes: the first --closed-loop-episodes of each family's "
                        "episodes per epoch are driven by mate's drivers with the shipped model at the largest "
                        "n_com, the others OTHERS (`coordinator export --closed-loop`), so that a driver's history "
                        "is one its own plans made; validation stays on the ground truth's episodes")
    p.add_argument("--closed-loop-episodes", type=int, metavar="K",
                   help="with --closed-loop: episodes per family and epoch driven (default: all of them)")
    p.add_argument("--coordinator", default="target/release/coordinator", help="with --closed-loop")
    p.add_argument("--families", nargs="+", default=FAMILIES)
    p.add_argument("--epochs", type=int, default=40)
    p.add_argument("--episodes-per-epoch", type=int, default=10, help="per family")
    p.add_argument("--val-episodes", type=int, default=6, help="per family")
    p.add_argument("--train-seed", type=int, default=1_000_000)
    p.add_argument("--val-seed", type=int, default=900_000)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--class-weights", type=float, nargs=3, default=[1.0, 4.0, 8.0], metavar=("NULL", "EGO", "ALLO"),
                   help="cross-entropy weights; null covers ~97 %% of the cells, and the paper's accuracy "
                        "averages per-class recall (the earlier 1 2 3 left CrissCross allo recall at 14 %% at t = 1)")
    p.add_argument("--export-arg", action="append", default=[], help="extra argument for sim-server export")
    p.add_argument("--prior", action="store_true",
                   help="train on the kinematic prior too: `sim-server export --prior`'s T⁺ more input channels "
                        "(mate-track's prior.rs); the agent adds them for a model whose input has them")
    p.add_argument("--arch", choices=sorted(fc.ARCHITECTURES), default="patch",
                   help="network (forecaster.py): patch, shipped; residual, patch adding the --prior to its "
                        "logits; motion; unet, the earlier model")
    p.add_argument("--widths", type=int, nargs=2, metavar=("C1", "C2"),
                   help="channels of the patch networks at 24x24 and 12x12 (default 48 96, the shipped "
                        "model's); fewer make a lighter, faster network")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", default="models/forecaster.onnx")
    p.add_argument("--check-against", metavar="JSON",
                   help="reproducibility check: rerun with the same arguments, compare every epoch's "
                        "validation metrics with this record's history, export nothing")
    p.add_argument("--stop-after", type=int, metavar="K",
                   help="with --check-against: stop after K epochs (the schedule still spans --epochs)")
    p.add_argument("--time-weights", type=float, nargs="+", metavar="W",
                   help="weight of each future frame t = 1..T+ in the loss, e.g. 1 1.5 2 2.5 3 for the "
                        "late frames, where the errors are (default: none, every frame alike)")
    p.add_argument("--checkpoint", metavar="FILE",
                   help="after every epoch, save the whole training state here; a run given an existing "
                        "checkpoint of the same arguments resumes after its last epoch, with the same "
                        "result as a run that was never stopped")
    args = p.parse_args()
    if args.closed_loop_episodes is not None and not args.closed_loop:
        p.error("--closed-loop-episodes only with --closed-loop")
    driven = 0
    if args.closed_loop:
        driven = min(args.episodes_per_epoch, args.closed_loop_episodes or args.episodes_per_epoch)
    if args.widths is not None and args.arch == "unet":
        p.error("--widths: only for the patch networks (patch, motion, residual)")
    if args.arch == "residual" and not args.prior:
        p.error("--arch residual adds the kinematic prior to its logits: give --prior")
    if args.stop_after is not None and not args.check_against:
        p.error("--stop-after only with --check-against (a shortened run must not export a model)")
    recorded = None
    if args.check_against:
        with open(args.check_against) as f:
            recorded = {row["epoch"]: row for row in json.load(f)["history"]}
    last_epoch = min(args.epochs, args.stop_after or args.epochs)

    torch.manual_seed(0)
    np.random.seed(0)
    torch.set_num_threads(args.threads)
    weights = torch.tensor(args.class_weights)
    started = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        vx, vy = generate(args, args.val_seed, args.val_episodes, tmp)
        print(f"validation: {len(vx)} samples", file=sys.stderr)
        # The input's length follows the scenarios' timing.t_past, as the agent's History does
        # (2 channels per past frame): one source for training and inference.
        prior = PRIOR_CHANNELS if args.prior else 0
        channels = vx.shape[1]
        t_past = (channels - prior) // 2
        shape = {} if args.widths is None else {"widths": tuple(args.widths)}
        net = fc.ARCHITECTURES[args.arch](t_past=t_past, prior=prior, **shape)
        t_future = net.t_future
        opt = torch.optim.AdamW(net.parameters(), lr=args.lr, weight_decay=1e-4)
        sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=args.epochs, pct_start=0.15)
        if args.time_weights is not None and len(args.time_weights) != t_future:
            p.error(f"--time-weights: expected {t_future} values, one per future frame")
        time_weights = None if args.time_weights is None else torch.tensor(args.time_weights)
        history = []
        best = None
        first_epoch = 0
        resumed_after = None
        if args.checkpoint and os.path.exists(args.checkpoint):
            first_epoch, history, best, spent = resume(args, net, opt, sched)
            started -= spent
            resumed_after = first_epoch
            print(f"resumed from {args.checkpoint} after epoch {first_epoch}", file=sys.stderr)
        for epoch in range(first_epoch, last_epoch):
            x, y = generate(args, args.train_seed + epoch * 1000, args.episodes_per_epoch, tmp, driven)
            order = np.random.permutation(len(x))
            net.train()
            total, seen = 0.0, 0
            for i in range(0, len(order), args.batch):
                idx = np.sort(order[i : i + args.batch])
                xb = as_input(x[idx], prior)
                yb = torch.from_numpy(y[idx].astype(np.int64))
                logits = net(xb)
                b, _, h, w = logits.shape
                loss = frame_loss(logits.view(b, t_future, fc.CLASSES, h, w).transpose(1, 2), yb, weights, time_weights)
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += loss.item() * len(idx)
                seen += len(idx)
            sched.step()
            conf = evaluate(net, vx, vy, t_future, prior)
            acc, miou = conf.accuracy(), conf.miou()
            row = {"epoch": epoch + 1, "train_loss": total / seen, "samples": seen,
                   "val_accuracy_avg": float(acc.mean()), "val_miou_avg": float(miou.mean())}
            history.append(row)
            print(f"epoch {epoch + 1}/{args.epochs} loss {row['train_loss']:.4f} "
                  f"val acc {acc.mean():.3f} mIoU {miou.mean():.3f} ({time.time() - started:.0f} s)", file=sys.stderr)
            if recorded is not None:
                report_reproduction(row, recorded.get(epoch + 1))
            score = acc.mean() + miou.mean()
            if best is None or score > best[0]:
                best = (score, {k: v.clone() for k, v in net.state_dict().items()}, acc, miou, epoch + 1)
            if args.checkpoint:
                save_checkpoint(args, net, opt, sched, epoch + 1, history, best, time.time() - started)

    if recorded is not None:
        return
    _, state, acc, miou, best_epoch = best
    net.load_state_dict(state)
    net.eval()
    dummy = torch.zeros(1, channels, 96, 96)
    torch.onnx.export(net, (dummy,), args.out, input_names=["bev_history"],
                      output_names=["occupancy_logits"], opset_version=17, dynamo=False)
    record = {
        "command": "python " + " ".join(sys.argv),
        "torch": torch.__version__,
        "input": {"name": "bev_history", "shape": [1, channels, 96, 96],
                  "prior": {"kind": "kinematic", "first_channel": 2 * t_past, "channels": prior} if prior else None},
        "output": {"name": "occupancy_logits", "shape": [1, t_future * fc.CLASSES, 96, 96], "layout": "channel = t*3 + class", "classes": ["null", "ego", "allo"]},
        "arch": args.arch,
        "widths": args.widths,
        "parameters": sum(p.numel() for p in net.parameters()),
        "multiply_adds": fc.multiply_adds(net, channels=channels),
        "families": args.families,
        "epochs": args.epochs,
        "best_epoch": best_epoch,
        "episodes_per_epoch_per_family": args.episodes_per_epoch,
        "train_seeds": f"{args.train_seed} + epoch*1000 + family_index*100, {args.episodes_per_epoch} episodes each",
        "val_seeds": f"{args.val_seed} + family_index*100, {args.val_episodes} episodes each",
        "class_weights": args.class_weights,
        "time_weights": args.time_weights,
        "closed_loop": {"others": args.closed_loop, "episodes_per_epoch_per_family": driven,
                        "driver": "mate, models/forecaster.onnx, largest n_com"} if driven else None,
        "validation": {"accuracy": acc.tolist(), "miou": miou.tolist(),
                       "accuracy_avg": float(acc.mean()), "miou_avg": float(miou.mean())},
        "history": history,
        "train_seconds": round(time.time() - started),
        # Epochs up to this one ran in an earlier process (its --threads may differ: training
        # on CPU reproduces exactly only at the same thread count).
        "resumed_after_epoch": resumed_after,
    }
    with open(os.path.splitext(args.out)[0] + ".json", "w") as f:
        json.dump(record, f, indent=2)
    print(json.dumps(record["validation"], indent=2))


if __name__ == "__main__":
    main()
