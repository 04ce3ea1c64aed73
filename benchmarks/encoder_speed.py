"""Encoder speed: GRUODEModule (recurrent mode) against torch.nn.GRU, and acting latency.

Prints, from one run, the median forward+backward time over [64 sequences, 64
steps] (hidden 128, input 64, Euler 1 step) of ``GRUODEModule`` in recurrent
mode and of ``torch.nn.GRU`` on the same shape, their ratio (target <= 1.15),
and the per-step acting latency of ``GRUODEModule`` in sequential mode at batch
1 (target <= 100 microseconds). Timings are medians of interleaved repeats.

    python benchmarks/encoder_speed.py [--repeats 30] [--device cpu]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from tensordict import TensorDict
from torchrl.modules import set_recurrent_mode

from torchrl_gruode.modules import GRUODEModule


def sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize()


def timed(fn, device) -> float:
    sync(device)
    start = time.perf_counter()
    fn()
    sync(device)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--steps", type=int, default=64)
    parser.add_argument("--input", type=int, default=64)
    parser.add_argument("--hidden", type=int, default=128)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    device = torch.device(args.device)
    torch.manual_seed(0)
    B, T, I, H = args.batch, args.steps, args.input, args.hidden

    gruode = GRUODEModule(I, H, in_key="x", out_key="h", dt_key="dt").to(device)
    gru = torch.nn.GRU(I, H, batch_first=True).to(device)
    x = torch.randn(B, T, I, device=device, requires_grad=True)
    data = TensorDict(
        {
            "x": x,
            "dt": torch.full((B, T, 1), 0.1, device=device),
            "is_init": torch.zeros(B, T, 1, dtype=torch.bool, device=device),
        },
        batch_size=[B, T],
    )
    data["is_init"][:, 0] = True

    def run_gruode():
        with set_recurrent_mode(True):
            out = gruode(data.copy())["h"]
        out.sum().backward()

    def run_gru():
        out, _ = gru(x)
        out.sum().backward()

    for _ in range(args.warmup):
        run_gruode()
        run_gru()
    t_ode, t_gru = [], []
    for _ in range(args.repeats):  # interleaved, so drifts in machine load hit both
        t_ode.append(timed(run_gruode, device))
        t_gru.append(timed(run_gru, device))

    step = TensorDict(
        {
            "x": torch.randn(1, I, device=device),
            "dt": torch.full((1, 1), 0.1, device=device),
            "is_init": torch.zeros(1, 1, dtype=torch.bool, device=device),
            "recurrent_state": torch.zeros(1, H, device=device),
        },
        batch_size=[1],
    )
    lat = []
    with torch.no_grad():
        for _ in range(50):
            gruode(step)
        for _ in range(max(200, args.repeats * 10)):
            lat.append(timed(lambda: gruode(step), device))

    med_ode, med_gru = statistics.median(t_ode) * 1e3, statistics.median(t_gru) * 1e3
    print(f"device={device} shape=[{B} seq, {T} steps] input={I} hidden={H} euler x1")
    print(f"GRUODEModule recurrent fwd+bwd: median {med_ode:.2f} ms (min {min(t_ode) * 1e3:.2f}, max {max(t_ode) * 1e3:.2f})")
    print(f"torch.nn.GRU            fwd+bwd: median {med_gru:.2f} ms (min {min(t_gru) * 1e3:.2f}, max {max(t_gru) * 1e3:.2f})")
    print(f"ratio gruode/gru = {med_ode / med_gru:.3f}  (target <= 1.15)")
    print(f"acting latency (sequential, batch 1): median {statistics.median(lat) * 1e6:.1f} us  (target <= 100)")


if __name__ == "__main__":
    main()
