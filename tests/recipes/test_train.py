"""The training and evaluation recipes, run for real with tiny budgets through Hydra's compose API."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException, MissingConfigException
from omegaconf import OmegaConf

from torchrl_gruode.analysis.runs import load_run

ROOT = Path(__file__).resolve().parents[2]
CONF = str(ROOT / "conf")

TINY = [
    "frames.total=300", "frames.init_random=100", "frames.per_batch=100", "updates_per_frame=0.03",
    "buffer.num_slices=4", "buffer.slice_len=8", "buffer.size=10000", "eval.every_frames=1000",
    "eval.episodes=1", "checkpoint.every_frames=300", "progress=false", "log_every_updates=1",
    "encoder.hidden_size=16", "encoder.context_size=4", "optim.num_cells=[32,32]",
]  # fmt: skip


def load_recipe(name: str):
    spec = importlib.util.spec_from_file_location(f"recipe_{name}", ROOT / "recipes" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


train_recipe = load_recipe("train")
evaluate_recipe = load_recipe("evaluate")


def config(overrides, name="train"):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(name, overrides=list(overrides))


def run(tmp_path, *overrides):
    cfg = config([*TINY, *overrides])
    return train_recipe.train(cfg, tmp_path), cfg


ENCODERS = ["gruode", "gru", "lstm", "mlp", "framestack", "oracle"]


#: Every encoder with both algorithms, each pair on one of the two tasks so that every encoder
#: and every algorithm also meets both tasks (a pairwise cover: 12 runs, not 24).
PAIRS = [(encoder, algo, ("Pendulum-V", "CartPole-V")[(i + j) % 2])
         for i, encoder in enumerate(ENCODERS) for j, algo in enumerate(("sac", "td3"))]  # fmt: skip


@pytest.mark.parametrize("env", ["SemiCircle", "Wind"])
def test_the_oracle_of_a_meta_task_trains_on_its_full_observation_twin(tmp_path, env):
    """The meta-RL issue's Oracle: encoder=oracle on a meta task trains on the -F task, whose
    observation holds the task's parameters (the goal, the wind), and evaluates on it."""
    summary, _ = run(tmp_path, f"env={env}", "encoder=oracle")
    assert summary["frames"] == 300 and summary["updates"] > 0
    info = json.loads((tmp_path / "run_info.json").read_text())
    assert info["env_ids"] == {"train": f"{env}-F", "eval": f"{env}-F"}


@pytest.mark.parametrize("encoder,algo,env", PAIRS)
def test_every_algo_and_encoder_trains(tmp_path, env, algo, encoder):
    summary, _ = run(tmp_path, f"env={env}", f"algo={algo}", f"encoder={encoder}")
    assert summary["frames"] == 300 and summary["updates"] == 9  # 3 batches x 3 updates
    losses = summary["history"]["losses"]
    assert len(losses) == 9 and all(torch.isfinite(torch.tensor(v["loss_qvalue"])) for v in losses)
    assert summary["final_eval"]["frames"] == 300
    info = json.loads((tmp_path / "run_info.json").read_text())
    expected_env = env[:-2] + "-F" if encoder == "oracle" else env
    assert info["env_ids"]["train"] == expected_env
    assert info["versions"]["torchrl"].startswith("0.15")
    assert (tmp_path / "logs" / "scalars" / "eval" / "return.csv").read_text().strip()


@pytest.mark.parametrize("env,algo", [("HopperBLT-P", "sac"), ("SemiCircle", "td3")])
def test_pybullet_and_meta_tasks_train(tmp_path, env, algo):
    summary, _ = run(
        tmp_path, f"env={env}", f"algo={algo}", "frames.total=250", "checkpoint.every_frames=250"
    )
    assert summary["updates"] > 0
    info = json.loads((tmp_path / "run_info.json").read_text())
    if env == "SemiCircle":
        assert info["env_ids"]["eval"] == "SemiCircle"
        assert info["config"]["env"]["name"] == "SemiCircle"


def test_irregular_task_with_the_env_interval(tmp_path):
    summary, cfg = run(tmp_path, "env=Pendulum-V-irregular", "experiment=irregular", *TINY[:1])
    assert cfg.encoder.use_env_dt and summary["updates"] > 0


def test_resumed_run_reproduces_the_uninterrupted_one(tmp_path):
    """Kill after the first checkpoint, resume: the later losses match the uninterrupted run."""
    common = ["frames.total=600", "checkpoint.every_frames=200", "frames.per_batch=100", "algo=sac"]
    full, _ = run(tmp_path / "full", *common)
    first, _ = run(tmp_path / "resumed", *common[1:], "frames.total=200")
    assert first["frames"] == 200
    first_info = json.loads((tmp_path / "resumed" / "run_info.json").read_text())
    assert first_info["started_at"] == 0 and "earlier_starts" not in first_info
    resumed, _ = run(tmp_path / "resumed", *common, "resume=true")
    assert resumed["frames"] == 600 and resumed["updates"] == full["updates"]
    # the resume is on record: this start's frames, and the first start's commit and command
    info = json.loads((tmp_path / "resumed" / "run_info.json").read_text())
    assert info["started_at"] == 200
    assert info["earlier_starts"] == [
        {"frames": 0, "git": first_info["git"], "command": first_info["command"]}
    ]
    assert load_run(tmp_path / "resumed")["resumed"] and not load_run(tmp_path / "full")["resumed"]
    assert len(resumed["history"]["losses"]) == len(full["history"]["losses"]) == 18
    for a, b in zip(full["history"]["losses"], resumed["history"]["losses"]):
        for key in ("loss_qvalue", "loss_actor", "loss_kl_critic", "alpha"):
            assert a[key] == pytest.approx(b[key], rel=1e-4, abs=1e-6), key
    assert [e["mean"] for e in resumed["history"]["eval"]] == pytest.approx(
        [e["mean"] for e in full["history"]["eval"]], rel=1e-4
    )
    # the updates' wall clock adds up over the two starts (the checkpoint carries it)
    assert 0 < first["update_seconds"] < resumed["update_seconds"]
    assert resumed["ms_per_update"] == pytest.approx(1e3 * resumed["update_seconds"] / resumed["updates"])
    assert resumed["model_seconds"] == 0.0  # SAC: no model steps


def test_checkpoint_is_complete_and_atomic(tmp_path):
    run(tmp_path, "algo=td3")
    ckpt = tmp_path / "checkpoints"
    name = (ckpt / "latest").read_text()
    assert not [p for p in ckpt.iterdir() if p.name.startswith(".") and p.name != ".latest.tmp"]
    state = torch.load(ckpt / name / "state.pt", weights_only=True)  # plain tensors and containers
    assert {"loss", "optimizer", "frames", "updates", "rng", "config"} <= set(state)
    assert any(k.startswith("target_critic_encoder_params") for k in state["loss"])
    assert any(k.startswith("target_actor_encoder_params") for k in state["loss"])
    buffer = ckpt / name / "buffer"
    assert sorted(p.name for p in buffer.iterdir()) == ["buffer.pt", "meta.json"]  # no pickle
    saved = torch.load(buffer / "buffer.pt", weights_only=True)
    assert all(v.shape[0] == 300 for v in saved["storage"].values())  # the filled part only
    data_bytes = sum(v.numel() * v.element_size() for v in saved["storage"].values())
    assert (buffer / "buffer.pt").stat().st_size < data_bytes + 20_000  # not the 10k capacity


def test_evaluate_recipe_on_an_untrained_agent(tmp_path):
    """The evaluation path works before any update (init_random covers the whole run)."""
    run(tmp_path, "frames.init_random=300")
    overrides = [f"ckpt_path={tmp_path}", "episodes=2", f"out={tmp_path / 'eval.json'}", "video=true"]
    result = evaluate_recipe.run(config(overrides, "evaluate"))
    assert result["episodes"] == 2 and result["env_id"] == "Pendulum-V"
    assert json.loads((tmp_path / "eval.json").read_text())["mean"] == pytest.approx(result["mean"])
    from PIL import Image

    gif = Image.open(result["video"])
    # the reset frame and one per step, 50 ms each: Pillow merges identical consecutive
    # frames (an untrained actor can hold the pendulum still) and adds up their durations
    total_ms = 0
    for i in range(gif.n_frames):
        gif.seek(i)
        total_ms += gif.info["duration"]
    assert total_ms == 200 * 50 and gif.size[0] > 100
    # options that cannot apply fail before any episode (a folder for out, meta-only options)
    for bad, message in ((f"out={tmp_path}", "is a folder; expected the path of the json file"),
                         ("all_tasks=true", "all_tasks=true applies to meta-RL tasks only"),
                         ("task_set=train", "task_set='train' applies to meta-RL tasks only")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            evaluate_recipe.run(config([f"ckpt_path={tmp_path}", bad], "evaluate"))


def test_evaluate_recipe_sweeps_held_out_meta_tasks(tmp_path):
    run(tmp_path, "env=Wind", "frames.init_random=300", "encoder=mlp")  # the sweep, not the encoder, is tested
    cfg = config(
        [f"ckpt_path={tmp_path}", "all_tasks=true", f"out={tmp_path / 'e.json'}"], "evaluate"
    )
    assert evaluate_recipe.run(cfg)["episodes"] == 20  # Wind holds out 20 tasks
    with pytest.raises(ValueError, match="video=true needs a task that renders"):
        evaluate_recipe.run(config([f"ckpt_path={tmp_path}", "video=true"], "evaluate"))


def test_bad_configs_fail_before_training(tmp_path):
    with pytest.raises(MissingConfigException, match="env"):
        config(["env=Pendulum-X"])
    with pytest.raises(ConfigCompositionException, match="not_a_key"):
        config(["not_a_key=1"])
    with pytest.raises(ValueError, match=r"encoder.method='rk5' is out of range: expected a registered solver \(euler, "):
        run(tmp_path, "encoder.method=rk5")
    with pytest.raises(ValueError, match="Unknown env name 'Pendulum-Q'"):
        run(tmp_path, "env.name=Pendulum-Q")
    with pytest.raises(ValueError, match="unknown encoder.core='rnn'"):
        run(tmp_path, "encoder.core=rnn")
    assert not (tmp_path / "checkpoints").exists()
    with pytest.raises(FileNotFoundError, match="no checkpoint at ckpt_path"):
        evaluate_recipe.run(config([f"ckpt_path={tmp_path / 'nowhere'}"], "evaluate"))


def test_hydra_multirun_with_the_joblib_launcher_writes_one_folder_per_run(tmp_path):
    cmd = [
        sys.executable, str(ROOT / "recipes" / "train.py"), "-m", "seed=0,1",
        "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
        f"hydra.sweep.dir={tmp_path}", *TINY, "frames.total=200", "checkpoint.every_frames=200",
    ]  # fmt: skip
    subprocess.run(cmd, check=True, cwd=tmp_path, capture_output=True, timeout=300)
    runs = sorted(p.parent for p in tmp_path.rglob("summary.json"))
    assert len(runs) == 2
    seeds = {json.loads((r / "run_info.json").read_text())["config"]["seed"] for r in runs}
    assert seeds == {0, 1}
    assert OmegaConf.load(runs[0] / ".hydra" / "config.yaml").encoder.name == "gruode"


def test_experiment_presets_override_the_defaults_and_the_command_line_wins():
    cfg = config(["experiment=cpu_classic"])
    assert cfg.frames.total == 20000 and cfg.buffer.num_slices == 16 and cfg.encoder.hidden_size == 64
    cfg = config(["experiment=pybullet", "env=WalkerBLT-P", "frames.total=123"])
    assert cfg.frames.total == 123 and cfg.frames.per_batch == 1000 and cfg.env.name == "WalkerBLT-P"


@pytest.mark.parametrize("overrides", [["encoder.initial_state=stored"], ["encoder.burn_in=4"],
                                       ["encoder.shared=true", "algo=td3"], ["optim.grad_clip=1.0", "optim.encoder_lr=1e-4"]])  # fmt: skip
def test_slice_start_and_stability_options_train(tmp_path, overrides):
    summary, _ = run(tmp_path, *overrides)
    assert summary["updates"] == 9
    last = summary["history"]["losses"][-1]
    assert all(torch.isfinite(torch.tensor(v)) for v in last.values())
    if "encoder.initial_state=stored" in overrides:  # both encoders' states were recorded
        meta = next((tmp_path / "checkpoints").glob("step_*")) / "buffer" / "meta.json"
        assert {"actor_state", "critic_state"} <= set(json.loads(meta.read_text())["keys"])
    if "optim.grad_clip=1.0" in overrides:
        state = torch.load(next((tmp_path / "checkpoints").glob("step_*")) / "state.pt", weights_only=True)
        assert [g["lr"] for g in state["optimizer"]["param_groups"] if g["name"] == "encoders"] == [1e-4]


@pytest.mark.parametrize("allocator", ["retain", "system"])
def test_the_recipe_sets_the_configs_allocator_before_training(tmp_path, monkeypatch, allocator):
    calls = []
    monkeypatch.setattr(train_recipe, "configure_allocator", lambda value: calls.append(value))
    summary, _ = run(tmp_path, f"allocator={allocator}", "frames.total=200")
    assert calls == [allocator] and summary["frames"] == 200
