"""onnxruntime's side of the tract checks (needs only numpy and onnxruntime:
requirements-ort.txt).

  parity:  python models/ort_reference.py parity --model models/forecaster.onnx --out DIR
           Writes DIR/input.f32 (the inputs, raw little-endian f32 [K,10,96,96]) and
           DIR/ort_output.f32 (onnxruntime's logits [K,15,96,96]); the Rust parity test runs
           the same inputs through tract and compares. Inputs are a realistic sample
           (--inputs X.npy from `sim-server export`) or, without it, seeded random 0/1 grids.
  bench:   python models/ort_reference.py bench --model models/forecaster.onnx [--runs N] [--input F]
           [--batch B]
           Prints one JSON line {"median_ms": ..., "median_ms_extended": ..., "runs": N} for one
           thread and one run of B samples: all graph optimisations (the default), and all but
           the NCHWc layout transform. A model exported for another batch size is given a free
           batch axis first (needs the onnx package).
"""

import argparse
import json
import os
import time

import numpy as np
import onnxruntime as ort


def with_batch(model, batch):
    """The model's path, or its bytes with a free batch axis when it was exported for another
    batch size (onnxruntime, unlike tract, keeps the file's input shape)."""
    import onnx

    m = onnx.load(model)
    dims = [v.type.tensor_type.shape.dim[0] for v in list(m.graph.input) + list(m.graph.output)]
    if all(d.dim_value in (0, batch) for d in dims):
        return model
    for d in dims:
        d.dim_param = "batch"
    del m.graph.value_info[:]
    return m.SerializeToString()


def session(model, level="ORT_ENABLE_ALL"):
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.graph_optimization_level = getattr(ort.GraphOptimizationLevel, level)
    return ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])


def input_channels(model):
    """Channels of the model's input: 2 per past frame (timing.t_past of its scenarios)."""
    return session(model).get_inputs()[0].shape[1]


def parity(args):
    if args.inputs:
        x = np.load(args.inputs, mmap_mode="r")
        pick = np.linspace(0, len(x) - 1, args.count).astype(int)
        inputs = np.asarray(x[pick], dtype=np.float32)
    else:
        rng = np.random.default_rng(args.seed)
        inputs = (rng.random((args.count, input_channels(args.model), 96, 96)) < 0.05).astype(np.float32)
    s = session(args.model)
    name = s.get_inputs()[0].name
    outputs = np.concatenate([s.run(None, {name: inputs[i : i + 1]})[0] for i in range(len(inputs))])
    os.makedirs(args.out, exist_ok=True)
    inputs.astype("<f4").tofile(os.path.join(args.out, "input.f32"))
    outputs.astype("<f4").tofile(os.path.join(args.out, "ort_output.f32"))
    with open(os.path.join(args.out, "shapes.json"), "w") as f:
        json.dump({"input": list(inputs.shape), "output": list(outputs.shape), "onnxruntime": ort.__version__}, f)


def median_ms(s, x, runs):
    name = s.get_inputs()[0].name
    for _ in range(10):
        s.run(None, {name: x})
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        s.run(None, {name: x})
        times.append((time.perf_counter() - t) * 1e3)
    return float(np.median(times))


def bench(args):
    channels = input_channels(args.model)
    if args.input:
        x = np.fromfile(args.input, dtype="<f4").reshape(args.batch, channels, 96, 96)
    else:
        rng = np.random.default_rng(0)
        x = (rng.random((args.batch, channels, 96, 96)) < 0.05).astype(np.float32)
    model = args.model if args.batch == 1 else with_batch(args.model, args.batch)
    # The default level (all) includes the NCHWc layout transform: direct convolution kernels
    # on channel-blocked tensors. "Extended" stops before it and runs im2col + GEMM, as tract does.
    print(json.dumps({
        "median_ms": median_ms(session(model), x, args.runs),
        "median_ms_extended": median_ms(session(model, "ORT_ENABLE_EXTENDED"), x, args.runs),
        "runs": args.runs,
        "onnxruntime": ort.__version__,
    }))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("parity")
    a.add_argument("--model", required=True)
    a.add_argument("--out", required=True)
    a.add_argument("--inputs")
    a.add_argument("--count", type=int, default=2)
    a.add_argument("--seed", type=int, default=7)
    b = sub.add_parser("bench")
    b.add_argument("--model", required=True)
    b.add_argument("--runs", type=int, default=200)
    b.add_argument("--input", help="raw little-endian f32 [B,10,96,96]; default: seeded random")
    b.add_argument("--batch", type=int, default=1)
    args = p.parse_args()
    parity(args) if args.cmd == "parity" else bench(args)


if __name__ == "__main__":
    main()
