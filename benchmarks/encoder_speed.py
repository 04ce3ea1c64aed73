"""Encoder speed: GRUODEModule (recurrent mode) against torch.nn.GRU, and acting latency.

Prints, from one run, the median forward+backward time over [64 sequences, 64
steps] (hidden 128, input 64) of ``GRUODEModule`` in recurrent mode and of
``torch.nn.GRU`` on the same shape, their ratio (target <= 1.15 at one Euler
step), for the constant ``dt`` (the paper's regular tasks) and, on a second
line, for an interval read per step (``dt_key``, irregular tasks), and the
per-step acting latency of ``GRUODEModule`` in sequential mode at batch 1
(target <= 100 microseconds), for each number of Euler sub-steps given by
``--ode-steps`` (``--steps`` is the sequence length). Timings are medians of
interleaved repeats, all in one run.

``--compile`` adds the constant-dt module under ``torch.compile`` (one graph,
compiled once before timing; the compile time is printed) next to eager.

    python benchmarks/encoder_speed.py [--ode-steps 1 3] [--compile] [--repeats 30] [--device cpu]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from tensordict import TensorDict
from torchrl.modules import set_recurrent_mode
from update_speed import timed  # benchmarks/: seconds of fn(), the device synchronised

from torchrl_gruode.modules import GRUODEModule


def main() -> None:
    """Time the encoders as the module docstring says and print the ratios and latencies."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--steps", type=int, default=64)
    parser.add_argument("--input", type=int, default=64)
    parser.add_argument("--hidden", type=int, default=128)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--ode-steps", type=int, nargs="+", default=[1, 3],
                        help="Euler sub-steps per interval to time (the paper's code: 3)")
    parser.add_argument("--compile", action="store_true", help="also time torch.compile")
    args = parser.parse_args()
    device = torch.device(args.device)
    torch.manual_seed(0)
    B, T, I, H = args.batch, args.steps, args.input, args.hidden

    # The paper's regular tasks: the constant dt = 0.1 (the module's default). Irregular
    # tasks: the interval read per step from "dt" (dt_key), here drawn from U(0, 0.1].
    modules = {}
    for k in args.ode_steps:
        const = GRUODEModule(I, H, in_key="x", out_key="h", steps=k, initial_state="zero")
        per_step = GRUODEModule(I, H, in_key="x", out_key="h", dt_key="dt", steps=k,
                                initial_state="zero")  # fmt: skip
        per_step.load_state_dict(const.state_dict())
        modules[k] = (const.to(device), per_step.to(device))
    gru = torch.nn.GRU(I, H, batch_first=True).to(device)
    x = torch.randn(B, T, I, device=device, requires_grad=True)
    data = TensorDict(
        {
            "x": x,
            "dt": 0.1 * (1 - torch.rand(B, T, 1, device=device)),
            "is_init": torch.zeros(B, T, 1, dtype=torch.bool, device=device),
        },
        batch_size=[B, T],
    )
    data["is_init"][:, 0] = True

    def run_module(module):
        with set_recurrent_mode(True):
            out = module(data.copy())["h"]
        out.sum().backward()

    def forward_h(module, x, dt, is_init):
        td = TensorDict({"x": x, "dt": dt, "is_init": is_init}, batch_size=[B, T])
        with set_recurrent_mode(True):
            return module(td)["h"]

    compiled, compile_s = {}, {}
    if args.compile:
        for k, (const, _) in modules.items():
            fn = torch.compile(lambda x, dt, i, m=const: forward_h(m, x, dt, i), fullgraph=True)
            start = time.perf_counter()
            fn(data["x"], data["dt"], data["is_init"]).sum().backward()
            compile_s[k] = time.perf_counter() - start
            compiled[k] = fn

    def run_gru():
        out, _ = gru(x)
        out.sum().backward()

    runs = {"gru": run_gru}
    for k, (const, per_step) in modules.items():
        runs[f"const{k}"] = lambda m=const: run_module(m)
        runs[f"dt{k}"] = lambda m=per_step: run_module(m)
        if k in compiled:
            runs[f"comp{k}"] = lambda f=compiled[k]: f(data["x"], data["dt"], data["is_init"]).sum().backward()
    for _ in range(args.warmup):
        for fn in runs.values():
            fn()
    times = {name: [] for name in runs}
    for _ in range(args.repeats):  # interleaved, so drifts in machine load hit all alike
        for name, fn in runs.items():
            times[name].append(timed(fn, device))

    step = TensorDict(  # the constant-dt module acts: it reads no "dt"
        {
            "x": torch.randn(1, I, device=device),
            "is_init": torch.zeros(1, 1, dtype=torch.bool, device=device),
            "recurrent_state": torch.zeros(1, 1, H, device=device),
        },
        batch_size=[1],
    )
    lat = {k: [] for k in modules}
    with torch.no_grad():
        for const, _ in modules.values():
            for _ in range(50):
                const(step)
        for _ in range(max(200, args.repeats * 10)):
            for k, (const, _) in modules.items():
                lat[k].append(timed(lambda m=const: m(step), device))

    med = {name: statistics.median(ts) * 1e3 for name, ts in times.items()}
    print(f"device={device} shape=[{B} seq, {T} steps] input={I} hidden={H} "
          f"threads={torch.get_num_threads()}")  # fmt: skip

    def line(name, label):
        ts = times[name]
        print(f"{label:27s} fwd+bwd: median {med[name]:.2f} ms "
              f"(min {min(ts) * 1e3:.2f}, max {max(ts) * 1e3:.2f})")  # fmt: skip

    line("gru", "torch.nn.GRU")
    for k in modules:
        print(f"-- euler x{k} (dt / {k} per sub-step)")
        line(f"const{k}", "GRUODEModule, constant dt")
        line(f"dt{k}", "GRUODEModule, per-step dt")
        target = "  (target <= 1.15)" if k == 1 else ""
        print(f"ratio gruode/gru = {med[f'const{k}'] / med['gru']:.3f}{target}")
        if k in compiled:
            line(f"comp{k}", "compiled, constant dt")
            print(f"ratio compiled/eager = {med[f'comp{k}'] / med[f'const{k}']:.3f}  "
                  f"(first compile {compile_s[k]:.1f} s)")  # fmt: skip
        print(f"ratio gruode(per-step dt)/gru = {med[f'dt{k}'] / med['gru']:.3f}")
        print(f"acting latency (sequential, batch 1): median "
              f"{statistics.median(lat[k]) * 1e6:.1f} us  (target <= 100)")  # fmt: skip


if __name__ == "__main__":
    main()
