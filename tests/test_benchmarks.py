"""The benchmarks still run and print their figures (tiny sizes; speed is not checked here).

The benchmarks are scripts, not tests, so nothing else would notice when an API
change breaks one; each runs here in a subprocess at a size that takes seconds, and
the lines the closing notes quote are parsed.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

from torchrl_gruode.training.builders import bf16_supported

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def run_benchmark(name: str, *args: str, timeout: float = 300) -> str:
    result = subprocess.run(
        [sys.executable, str(BENCHMARKS / name), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout


def number_after(pattern: str, text: str) -> float:
    match = re.search(pattern + r"\s*([0-9.]+(?:e[-+]?[0-9]+)?)", text)
    assert match, f"{pattern!r} not found in:\n{text}"
    value = float(match.group(1))
    assert math.isfinite(value) and value > 0, (pattern, value)
    return value


def test_env_speed_prints_ratio_and_split():
    out = run_benchmark("env_speed.py", "--steps", "50", "--repeats", "1", "--tasks", "Pendulum-V")
    assert 0 < number_after(r"uniform policy [0-9]+ fps \(ratio", out) < 10
    for label in ("per step: raw", "TaskEnv alone", "with the transforms"):
        number_after(label, out)


def test_encoder_speed_prints_ratio_and_latency():
    out = run_benchmark(
        "encoder_speed.py", "--batch", "4", "--steps", "5", "--input", "8", "--hidden", "16",
        "--repeats", "2", "--warmup", "1",
    )  # fmt: skip
    number_after(r"ratio gruode/gru =", out)
    number_after(r"ratio gruode\(per-step dt\)/gru =", out)
    number_after(r"acting latency \(sequential, batch 1\): median", out)


def test_update_speed_quick_prints_final_ratio():
    out = run_benchmark("update_speed.py", "--tiny", "--quick", "--encoders", "gruode,mlp", "--algos", "sac")
    assert "target encoders true" in out
    last = out.strip().splitlines()[-1]
    assert last.startswith("gruode_over_mlp="), last
    assert float(last.split("=")[1]) > 0
    number_after(r"acting latency \(gruode SAC, Pendulum-V, batch 1, sequential\):", out)
    number_after(r"collection \(gruode SAC, Pendulum-V, compact_obs\):", out)


def test_update_speed_prints_both_precisions_and_the_bf16_ratios_last():
    args = ["--tiny", "--quick", "--encoders", "gruode,mlp", "--algos", "sac", "--precision", "fp32", "bf16"]
    if not bf16_supported("cpu"):  # a CPU without AVX512-BF16 or AMX: it says so and stops
        result = subprocess.run([sys.executable, str(BENCHMARKS / "update_speed.py"), *args],
                                capture_output=True, text=True, timeout=300)  # fmt: skip
        assert result.returncode != 0
        assert "precision bf16 is not available on cpu: nothing to compare" in result.stderr
        return
    out = run_benchmark("update_speed.py", *args)
    for prec in ("fp32", "bf16"):
        number_after(rf"matmul peak {prec} \(\[36, 32\] @ \[32, 32\]\):", out)
        for enc in ("gruode", "mlp"):
            number_after(rf"  {enc} +{prec} +", out)  # the median update time
    *_, before, last = out.strip().splitlines()
    assert before.startswith("gruode_bf16_over_fp32="), before
    assert last.startswith("gruode_bf16_over_mlp_fp32="), last
    ratios = {line.split("=")[0]: float(line.split("=")[1]) for line in (before, last)}
    assert all(math.isfinite(r) and r > 0 for r in ratios.values()), ratios
    # the printed ratios are those of the printed medians
    med = {(enc, prec): number_after(rf"  {enc} +{prec} +", out)
           for enc in ("gruode", "mlp") for prec in ("fp32", "bf16")}  # fmt: skip
    expected = med["gruode", "bf16"] / med["gruode", "fp32"]
    # (medians printed to 0.1 ms: tiny updates take >= 5 ms, so <= 1% each)
    assert abs(ratios["gruode_bf16_over_fp32"] - expected) <= 0.02 * expected


def test_baseline_speed_times_every_arm_and_prints_the_ratios_to_gruode_last():
    out = run_benchmark("baseline_speed.py", "--tiny", "--repeats", "1", "--warmup", "1",
                        "--threads", "1", "--device", "cpu")  # fmt: skip
    assert "device=cpu " in out
    med = {arm: number_after(rf"  {arm} +", out) for arm in ("gruode", "gru", "vrm", "slac")}
    med["vrm_pretrain"] = number_after(r"  vrm-pretrain +", out)
    last = dict(item.split("=") for item in out.strip().splitlines()[-1].split())
    assert set(last) == {f"{a}_over_gruode" for a in ("gru", "vrm", "vrm_pretrain", "slac")}
    for arm, ratio in last.items():  # the printed ratios are those of the printed medians
        expected = med[arm.removesuffix("_over_gruode")] / med["gruode"]
        assert abs(float(ratio) - expected) <= 0.01 * expected + 1e-3, (arm, ratio, expected)


def test_allocator_retain_leaves_the_recipes_gruode_update_on_pendulum_almost_without_page_faults():
    # the task family's settings (32 whole episodes of 200 steps, fresh [200, 32, 128] buffers)
    out = run_benchmark("allocator_speed.py", "--arms", "gruode", "--rounds", "1", "--updates", "3",
                        "--warmup", "1")  # fmt: skip
    # glibc's own defaults are not deterministic here: 18,736-46,334 faults per update in 9 of
    # the 10 processes whose counts were printed, 0 in one. With retain, 0 to about 5,000 per
    # update after the first (the heap still grows now and then). The printed count is the
    # median of the 3 timed updates.
    faults = {a: float(re.search(rf"  gruode +{a} +[0-9.]+ +([0-9.]+)", out).group(1)) for a in ("system", "retain")}
    assert faults["retain"] < 5000, out
    # the last line is the ratio of the printed medians
    med = {a: number_after(rf"  gruode +{a} +", out) for a in ("system", "retain")}
    last = dict(item.split("=") for item in out.strip().splitlines()[-1].split())
    assert set(last) == {"gruode_retain_over_system"}
    expected = med["retain"] / med["system"]
    assert abs(float(last["gruode_retain_over_system"]) - expected) <= 0.01 * expected + 1e-3
