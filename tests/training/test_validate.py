"""Config range checks: every bad value is a clear error, through Hydra compose, before any env is built."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_gruode.training.validate import EVALUATE_RULES, TRAIN_RULES, validate_config

ROOT = Path(__file__).resolve().parents[2]
CONF = str(ROOT / "conf")


@pytest.fixture(autouse=True, scope="module")
def hydra_context():
    """One Hydra initialisation for the module (composing is then fast)."""
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        yield


def config(overrides, name="train"):
    return compose(name, overrides=list(overrides))


def load_recipe(name: str):
    spec = importlib.util.spec_from_file_location(f"recipe_{name}_v", ROOT / "recipes" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# (overrides, the key the message must name, the bad value as printed: float keys hold floats;
# a value of the wrong type, frames.per_batch=1.5, fails earlier: tests/training/test_schema.py)
BAD = [
    (["optim.gamma=0"], "optim.gamma", "0.0"),
    (["init=xavier"], "init", "'xavier'"),
    (["precision=fp16"], "precision", "'fp16'"),
    (["allocator=jemalloc"], "allocator", "'jemalloc'"),
    (["frames.random_actions=uniform"], "frames.random_actions", "'uniform'"),
    (["optim.gamma=1.5"], "optim.gamma", "1.5"),
    (["optim.gamma=-0.9"], "optim.gamma", "-0.9"),
    (["encoder.hidden_size=0"], "encoder.hidden_size", "0"),
    (["encoder.context_size=-4"], "encoder.context_size", "-4"),
    (["optim.num_cells=[32,0]"], "optim.num_cells[1]", "0"),
    (["optim.num_cells=[]"], "optim.num_cells", "[]"),
    (["encoder.observation_embedding=-1"], "encoder.observation_embedding", "-1"),
    (["encoder.action_embedding=-8"], "encoder.action_embedding", "-8"),
    (["encoder.reward_embedding=-1"], "encoder.reward_embedding", "-1"),
    (["buffer.slice_len=0"], "buffer.slice_len", "0"),
    (["buffer.slice_len=-2"], "buffer.slice_len", "-2"),
    (["buffer.num_slices=0"], "buffer.num_slices", "0"),
    (["buffer.size=0"], "buffer.size", "0"),
    (["frames.total=0"], "frames.total", "0"),
    (["frames.total=-100"], "frames.total", "-100"),
    (["frames.per_batch=0"], "frames.per_batch", "0"),
    (["frames.init_random=-1"], "frames.init_random", "-1"),
    (["updates_per_frame=-1"], "updates_per_frame", "-1.0"),
    (["optim.lr=-1"], "optim.lr", "-1.0"),
    (["optim.lr=0"], "optim.lr", "0.0"),
    (["optim.alpha_lr=0"], "optim.alpha_lr", "0.0"),
    (["optim.decoder_lr=-1e-3"], "optim.decoder_lr", "-0.001"),
    (["optim.encoder_lr=-1e-4"], "optim.encoder_lr", "-0.0001"),
    (["optim.tau=0"], "optim.tau", "0.0"),
    (["optim.tau=1.5"], "optim.tau", "1.5"),
    (["optim.grad_clip=0"], "optim.grad_clip", "0.0"),
    (["loss.kl_weight=-1"], "loss.kl_weight", "-1.0"),
    (["algo.alpha_init=0"], "algo.alpha_init", "0.0"),
    (["algo=td3", "algo.policy_delay=0"], "algo.policy_delay", "0"),
    (["algo=td3", "algo.policy_noise=-0.2"], "algo.policy_noise", "-0.2"),
    (["seed=-1"], "seed", "-1"),
    (["encoder.steps=0"], "encoder.steps", "0"),
    (["encoder.dt=-0.1"], "encoder.dt", "-0.1"),
    (["encoder.burn_in=-1"], "encoder.burn_in", "-1"),
    (["eval.episodes=0"], "eval.episodes", "0"),
    (["eval.every_frames=0"], "eval.every_frames", "0"),
    (["checkpoint.every_frames=0"], "checkpoint.every_frames", "0"),
    (["checkpoint.keep=0"], "checkpoint.keep", "0"),
    (["log_every_updates=0"], "log_every_updates", "0"),
    (["guard.skip_nonfinite=-1"], "guard.skip_nonfinite", "-1"),
    (["resume=maybe"], "resume", "'maybe'"),
]  # fmt: skip


@pytest.mark.parametrize("overrides,key,value", BAD, ids=[" ".join(b[0]) for b in BAD])
def test_every_bad_value_names_the_key_the_value_and_the_range(overrides, key, value):
    cfg = config(overrides)
    with pytest.raises(ValueError) as err:
        validate_config(cfg)
    message = str(err.value)
    assert message.startswith(f"{key}={value} is out of range: expected "), message


@pytest.mark.parametrize(
    "overrides",
    [["encoder.observation_embedding=0"], ["encoder.reward_embedding=0", "encoder.action_embedding=0"],
     ["buffer.slice_len=-1"], ["optim.gamma=1"], ["optim.tau=1"], ["updates_per_frame=0"],
     ["frames.init_random=0"], ["loss.kl_weight=0"], ["seed=0"], ["resume=auto"], ["resume=true"],
     ["optim.encoder_lr=null"], ["guard.skip_nonfinite=3"]],
)  # fmt: skip
def test_allowed_edge_values_pass(overrides):
    validate_config(config(overrides))


@pytest.mark.parametrize("group", ["encoder", "experiment"])
def test_every_shipped_config_passes(group):
    for path in sorted((ROOT / "conf" / group).glob("*.yaml")):
        validate_config(config([f"{group}={path.stem}"]))
    for env in ("Pendulum-V", "CartPole-P", "WalkerBLT-P", "SemiCircle", "Pendulum-V-irregular"):
        validate_config(config([f"env={env}", "algo=td3"]))


def test_keys_absent_from_a_config_are_skipped():
    validate_config(OmegaConf.create({"optim": {"lr": 1e-3}}))  # no other key: nothing to check
    validate_config(OmegaConf.create({}))
    assert all(rule.key.count(".") <= 1 for rule in TRAIN_RULES)


def test_bad_values_stop_train_before_any_env_is_built(tmp_path):
    train = load_recipe("train").train
    for override in ("frames.per_batch=0", "algo.alpha_init=0", "encoder.hidden_size=0", "seed=-1"):
        with pytest.raises(ValueError, match=override.split("=")[0].replace(".", r"\.")):
            train(config([override, "progress=false"]), tmp_path)
    assert not list(tmp_path.iterdir())  # not even run_info.json


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["frames.total=200", "frames.per_batch=1000"], r"frames.per_batch=1000 is larger than frames.total=200"),
        (["frames.total=200", "frames.per_batch=100", "frames.init_random=1000"],
         r"frames.init_random=1000 is larger than frames.total=200: the run would end before its first update"),
        (["buffer.size=10", "buffer.slice_len=16"], r"buffer.size=10 cannot hold one slice of buffer.slice_len=16"),
        (["env=SemiCircle", "frames.init_updates=true"],
         r"frames.init_updates=true makes the random frames' updates after the random phase and "
         r"frames.random_batch_updates=false makes none: set one of them"),
        (["device=cuda:7"], r"device='cuda:7' is not available"),
        (["device=foo"], r"device='foo' is not a device torch knows"),
        (["loss.kl_prior=foo"], r"loss.kl_prior='foo' is out of range: expected one of \['previous', 'standard'\]"),
        (["loss.kl_reduction=foo"], r"loss.kl_reduction='foo' is out of range"),
        (["algo=pearl", "env=SemiCircle", "algo.meta_batch=0"], r"algo.meta_batch=0 is out of range"),
        (["algo=varibad", "algo.vae_updates_per_batch=0"], r"algo.vae_updates_per_batch=0 is out of range"),
    ],
)  # fmt: skip
def test_relations_between_keys_and_late_checks_now_fail_at_validation(overrides, message):
    with pytest.raises(ValueError, match=message):
        validate_config(config(overrides))


def test_relations_allow_what_runs_need():
    validate_config(config(["frames.total=300", "frames.init_random=300", "frames.per_batch=100"]))  # an update block
    validate_config(config(["algo=rl2", "env=SemiCircle", "frames.total=240", "frames.per_batch=240"]))
    validate_config(config(["buffer.slice_len=-1", "buffer.size=10"]))  # whole episodes: no slice length


def test_evaluate_rules_and_unknown_keys(tmp_path):
    evaluate = load_recipe("evaluate")
    with pytest.raises(ValueError, match=r"episodes=0 is out of range"):
        validate_config(config(["ckpt_path=x", "episodes=0"], "evaluate"), EVALUATE_RULES)
    with pytest.raises(ValueError, match=r"task_set='test' is out of range"):
        evaluate.run(config(["ckpt_path=x", "task_set=test"], "evaluate"))
    with pytest.raises(ValueError, match=r"evaluate.py takes no \['env'\] key"):
        evaluate.run(config([f"ckpt_path={tmp_path}", "+env.name=CartPole-V"], "evaluate"))


def test_a_logger_that_is_not_installed_fails_at_validation(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "wandb" else real(name, *a))
    with pytest.raises(ValueError, match=r"logger='wandb' needs wandb, which is not installed"):
        validate_config(config(["logger=wandb"]))
    with pytest.raises(ValueError, match=r"logger.backend='mlflow' is out of range"):
        validate_config(OmegaConf.create({"logger": {"backend": "mlflow"}}))
