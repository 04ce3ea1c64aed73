"""SLAC: the ELBO's terms against torch.distributions, resets and dt in the model, where gradients go,
the ELBO learning a fixed batch, pre-training, bad options, and tiny runs through recipes/train.py;
Han et al.'s port's choices (Tanh, a predicted observation scale, decoding from the prior, 5000
pre-training updates) as the defaults, SLAC's one option away, and burn-in warming the filter."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from torch.distributions import Normal, kl_divergence

from torchrl_gruode.agents import make_agent
from torchrl_gruode.algorithms import SLAC
from torchrl_gruode.algorithms.heads import bounded_spec
from torchrl_gruode.modules.slac_model import GaussianMLP, SLACModel, shift_right
from torchrl_gruode.objectives.slac import (
    MODEL_TERMS,
    SLACLoss,
    gaussian_log_likelihood,
    latent_elbo,
)
from torchrl_gruode.training import loop
from torchrl_gruode.training.builders import Updater, make_optimizer
from torchrl_gruode.training.config import agent_kwargs

ROOT = Path(__file__).resolve().parents[2]
OBS, ACT = 2, 1
MODEL_LOSSES = tuple(k for k in MODEL_TERMS if k.startswith("loss_"))
RL_TERMS = ("loss_qvalue", "loss_actor", "loss_alpha")
TINY = dict(encoder="gru", hidden_size=6, context_size=2, num_cells=(8,), z1_size=2, z2_size=3,
            model_layers=(8,), observation_embedding=4, action_embedding=3, reward_embedding=3)  # fmt: skip


def tiny_agent(**kwargs):
    return make_agent(OBS, ACT, algo="slac", **{**TINY, **kwargs})


def window(b=2, t=5, *, seed=0, dt=False):
    """A [b, t] batch: sequence 0 holds two episodes (a reset at step 3), sequence 1 ends in padding."""
    g = torch.Generator().manual_seed(seed)
    is_init = torch.zeros(b, t, 1, dtype=torch.bool)
    is_init[:, 0] = True
    is_init[0, 3] = True
    mask = torch.ones(b, t, dtype=torch.bool)
    mask[1, -2:] = False
    td = TensorDict(
        {
            "observation": torch.randn(b, t, OBS, generator=g),
            "prev_action": torch.rand(b, t, ACT, generator=g) * 2 - 1,
            "prev_reward": torch.randn(b, t, 1, generator=g),
            "is_init": is_init,
            "action": torch.rand(b, t, ACT, generator=g) * 2 - 1,
            ("next", "reward"): torch.randn(b, t, 1, generator=g),
            ("next", "done"): torch.zeros(b, t, 1, dtype=torch.bool),
            ("next", "terminated"): torch.zeros(b, t, 1, dtype=torch.bool),
            ("collector", "mask"): mask,
        },
        [b, t],
    )
    if dt:
        td.set("dt", torch.rand(b, t, 1, generator=g) * 0.1 + 1e-3)
    return td


def test_kl_term_matches_torch_distributions():
    torch.manual_seed(0)
    model = SLACModel(OBS, ACT, z1_size=3, z2_size=4, layers=(8,))
    batch = window()
    obs, act = batch["observation"], shift_right(batch["action"])
    mask = batch["collector", "mask"]
    seq = model.infer(obs, act, batch["is_init"])
    terms = latent_elbo(model, seq, obs, act, shift_right(batch["next", "reward"]), mask)
    kl = kl_divergence(Normal(seq.posterior_loc, seq.posterior_scale), Normal(seq.prior_loc, seq.prior_scale))
    expected = kl.sum(-1)[mask].sum() / mask.shape[0]
    torch.testing.assert_close(terms["kl"], expected)
    # the first steps' prior is N(0, I): at the reset (0, 3) and every window start
    assert seq.first.tolist() == [[True, False, False, True, False], [True, False, False, False, False]]
    assert (seq.prior_loc[seq.first] == 0).all() and (seq.prior_scale[seq.first] == 1).all()
    assert (seq.prior_loc[~seq.first] != 0).any()  # later steps: the learned prior


def test_reconstruction_likelihoods_match_closed_forms():
    x, loc, scale = torch.tensor([[0.3, -1.0]]), torch.tensor([[0.1, 0.5]]), torch.tensor([[0.5, 2.0]])
    by_hand = sum(-((xi - mi) ** 2) / (2 * si**2) - math.log(si) - 0.5 * math.log(2 * math.pi)
                  for xi, mi, si in zip(x[0].tolist(), loc[0].tolist(), scale[0].tolist()))  # fmt: skip
    assert gaussian_log_likelihood(x, loc, scale).item() == pytest.approx(by_hand, rel=1e-6)
    torch.manual_seed(1)
    model = SLACModel(OBS, ACT, z1_size=2, z2_size=3, layers=(8,), observation_std=0.3)
    batch = window()
    obs, act = batch["observation"], shift_right(batch["action"])
    reward = shift_right(batch["next", "reward"])
    mask = batch["collector", "mask"]
    seq = model.infer(obs, act, batch["is_init"])
    terms = latent_elbo(model, seq, obs, act, reward, mask)
    # observations: every real step, the decoder's fixed scale
    dec_loc, dec_scale = model.decode_observation(seq)
    assert (dec_scale == 0.3).all()
    obs_ll = Normal(dec_loc, dec_scale).log_prob(obs).sum(-1)
    torch.testing.assert_close(terms["observation_nll"], -obs_ll[mask].sum() / 2)
    # rewards: the real steps with a previous step in the window, the reward received on arriving
    r_loc, r_scale = model.decode_reward(seq, act)
    with_prev = mask & ~seq.first
    assert with_prev.sum() == 10 - 2 - 3  # 2 padded, 3 first steps
    rew_ll = Normal(r_loc, r_scale).log_prob(reward).sum(-1)
    torch.testing.assert_close(terms["reward_nll"], -rew_ll[with_prev].sum() / 2)
    # and the loss's own terms are these, read off the batch's keys
    loss = tiny_agent().loss
    out = loss.model_terms(batch)
    assert set(out) == set(MODEL_TERMS)


def test_gaussian_mlp_scale_is_positive_and_model_checks_sizes():
    net = GaussianMLP(2, 3, (4,))
    _, scale = net(torch.full((5, 2), -100.0))
    assert (scale > 0).all()
    with pytest.raises(ValueError, match=r"layers must be a sequence of layer sizes >= 1, got layers=\[0\]"):
        SLACModel(OBS, ACT, layers=(0,))
    with pytest.raises(ValueError, match="observation_std must be > 0 or None, got observation_std=0"):
        SLACModel(OBS, ACT, observation_std=0)
    with pytest.raises(ValueError, match=r"activation='elu' is not supported; expected one of \('tanh', 'relu'\)"):
        SLACModel(OBS, ACT, activation="elu")


def test_a_reset_cuts_the_history_and_dt_enters_the_transitions():
    torch.manual_seed(0)
    model = SLACModel(OBS, ACT, z1_size=2, z2_size=3, layers=(8,), use_dt=True)
    batch = window(dt=True)
    obs, act, is_init, dt = batch["observation"], shift_right(batch["action"]), batch["is_init"], batch["dt"]

    def latents(o, d):
        torch.manual_seed(5)
        return model.infer(o, act, is_init, d).latent

    base = latents(obs, dt)
    other = obs.clone()
    other[0, :3] += 1.0  # before the reset of sequence 0
    changed = latents(other, dt)
    torch.testing.assert_close(changed[0, 3:], base[0, 3:])  # after the reset: unchanged
    assert not torch.allclose(changed[0, :3], base[0, :3])
    other_dt = dt.clone()
    other_dt[:, 1] *= 3.0
    moved = latents(obs, other_dt)
    assert not torch.allclose(moved[:, 1], base[:, 1])  # the transition read dt
    torch.testing.assert_close(moved[:, 0], base[:, 0])  # a first step has no interval
    with pytest.raises(ValueError, match="use_dt=True: pass the steps' dt"):
        model.infer(obs, act, is_init)
    # through make_agent: the model reads dt when the encoder does
    agent = tiny_agent(dt_key="dt", pretrain_updates=0)
    assert agent.loss.model.use_dt and "dt" in agent.loss.in_keys
    assert not tiny_agent().loss.model.use_dt and "dt" not in tiny_agent().loss.in_keys
    out = agent.loss.losses(batch)
    assert all(torch.isfinite(out[k]) for k in MODEL_LOSSES + RL_TERMS)


def _grads(loss, batch, terms):
    loss.zero_grad(set_to_none=True)
    out = loss.losses(batch)
    sum(out[k] for k in terms).backward()
    return {n: p.grad for n, p in loss.named_parameters()}


def _nonzero(grads, prefix):
    return [n for n, g in grads.items() if n.startswith(prefix) and g is not None and g.abs().sum() > 0]


def test_no_rl_gradient_reaches_the_model_and_no_elbo_gradient_the_agent():
    torch.manual_seed(0)
    loss = tiny_agent(pretrain_updates=0).loss
    names = [n for n, _ in loss.named_parameters()]
    assert any(n.startswith("model.") for n in names)
    rl = _grads(loss, window(), (*RL_TERMS, "loss_kl_actor"))  # the actor encoder's KL too
    assert _nonzero(rl, "model.") == []
    assert _nonzero(rl, "actor_network") and _nonzero(rl, "qvalue_network") and _nonzero(rl, "critic_encoder")
    elbo = _grads(loss, window(), MODEL_LOSSES)
    moved = _nonzero(elbo, "model.")
    assert [n for n in elbo if not n.startswith("model.") and elbo[n] is not None and elbo[n].abs().sum() > 0] == []
    # every part of the model learns from the ELBO (both z1 networks, z2, both decoders)
    for part in ("z1_first_posterior", "z2_first", "z1_prior", "z1_posterior", "z2_transition",
                 "observation_decoder", "reward_decoder"):  # fmt: skip
        assert any(n.startswith(f"model.{part}.") for n in moved), part


def test_the_elbo_decreases_on_a_fixed_batch():
    torch.manual_seed(0)
    loss = tiny_agent(pretrain_updates=10**6).loss  # model terms only
    batch = window(4, 6, seed=3)
    opt = torch.optim.Adam(loss.model_parameters(), lr=1e-2)

    def neg_elbo(seed):
        torch.manual_seed(seed)
        with torch.no_grad():
            out = loss.model_terms(batch)
        return sum(out[k] for k in MODEL_LOSSES).item()

    before = sum(neg_elbo(s) for s in range(5))
    for _ in range(40):
        out = loss.losses(batch)
        assert set(out.keys()) == set(MODEL_TERMS) | {"model_updates"}  # pre-training: no RL terms
        opt.zero_grad()
        sum(out[k] for k in MODEL_LOSSES).backward()
        opt.step()
    after = sum(neg_elbo(s) for s in range(5))
    assert after < before - 0.2 * abs(before), (before, after)


def test_pretraining_then_sac_through_the_updater():
    torch.manual_seed(0)
    agent = tiny_agent(pretrain_updates=2, model_lr=1e-3)
    opt = make_optimizer(agent, lr=3e-4)
    assert {g["name"]: g["lr"] for g in opt.param_groups}["model"] == 1e-3
    groups = agent.parameter_groups()
    ids = [id(p) for params in groups.values() for p in params]
    assert len(ids) == len(set(ids)) and {id(p) for p in agent.loss.parameters()} <= set(ids)
    updater = Updater(agent, opt)
    actor_before = [p.detach().clone() for p in groups["actor"]]
    for step in range(2):
        metrics = updater.step(window(seed=step))
        assert "loss_qvalue" not in metrics.keys() and "loss_observation_reconstruction" in metrics.keys()
    assert all(torch.equal(a, p) for a, p in zip(actor_before, groups["actor"]))  # the actor waited
    metrics = updater.step(window(seed=2))
    assert {"loss_qvalue", "loss_actor", *MODEL_LOSSES} <= set(metrics.keys())
    assert metrics["model_updates"].item() == 3
    assert not all(torch.equal(a, p) for a, p in zip(actor_before, groups["actor"]))
    # the count travels with the loss's state (checkpoints)
    assert agent.loss.state_dict()["model_updates"].item() == 3


def test_sequential_updates_step_the_model_once_and_reuse_its_latents():
    """Updater(sequential=True): the critic-side terms (and the model's) stepped first, then the
    actor pass on the same batch, which neither recomputes nor re-counts the model."""
    torch.manual_seed(0)
    agent = tiny_agent(pretrain_updates=2)
    updater = Updater(agent, make_optimizer(agent, lr=1e-3), sequential=True)
    calls = []
    infer = agent.loss.infer
    agent.loss.infer = lambda batch: calls.append(1) or infer(batch)
    for step in range(4):
        metrics = updater.step(window(seed=step))
        assert metrics["model_updates"].item() == step + 1  # one model update per update
        assert ("loss_actor" in metrics.keys()) == (step >= 2) and "loss_kl_latent" in metrics.keys()
        assert all(torch.isfinite(v).all() for v in metrics.values())
    assert len(calls) == 4  # the model ran once per update (2 pre-training, 2 sequential)


def test_options_are_checked():
    for kwargs, message in (
        ({"z1_size": 0}, "z1_size must be an int >= 1, got z1_size=0"),
        ({"model_layers": (8, -1)}, r"model_layers must be a sequence of layer sizes >= 1, got model_layers=\[8, -1\]"),
        ({"model_lr": 0.0}, "model_lr must be a finite number > 0, got model_lr=0.0"),
        ({"model_kl_weight": -1.0}, "model_kl_weight must be a finite number >= 0, got model_kl_weight=-1.0"),
        ({"observation_std": float("nan")}, "observation_std must be a finite number > 0, got observation_std=nan"),
        ({"pretrain_updates": -1}, "pretrain_updates must be an int >= 0, got pretrain_updates=-1"),
        ({"activation": "gelu"}, r"activation='gelu' is not supported; expected one of \('tanh', 'relu'\)"),
        ({"decode_from": "mean"}, r"decode_from='mean' is not supported; expected one of \('prior', 'posterior'\)"),
    ):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            SLAC(**kwargs)
    agent = tiny_agent()
    with pytest.raises(ValueError, match="algo='slac' has one encoder, the actor's"):
        SLAC().make_loss(agent.actor_head, agent.critic_head, agent.actor_encoder,
                         make_agent(OBS, ACT, encoder="gru", hidden_size=6).critic_encoder,
                         action_spec=bounded_spec(None, ACT))  # fmt: skip
    assert isinstance(agent.loss, SLACLoss) and len(agent.encoders) == 1


def _activations(model):
    return {type(m).__name__ for m in model.modules() if isinstance(m, (torch.nn.Tanh, torch.nn.ReLU))}


def test_the_defaults_are_han_et_al_s_port_and_slac_s_choices_one_option_away():
    """alternatives/run_experiment_slac.py: model_act_fn = nn.Tanh, sigx = 'auto', 5000
    pre-training updates; alternatives/slac.py decodes x from (z_p, d), the prior's z1."""
    algo = SLAC()
    assert (algo.activation, algo.observation_std, algo.decode_from, algo.pretrain_updates) == (
        "tanh", None, "prior", 5000)  # fmt: skip
    loss = tiny_agent().loss
    model = loss.model
    assert loss.pretrain_updates == 5000 and _activations(model) == {"Tanh"}
    assert model.decode_from == "prior" and model.observation_decoder.fixed_scale is None
    assert _activations(loss.qvalue_network) == {"ReLU"}  # the port's critic stays ReLU
    slac = tiny_agent(activation="relu", observation_std=math.sqrt(0.1), decode_from="posterior",
                      pretrain_updates=1000).loss  # fmt: skip
    assert _activations(slac.model) == {"ReLU"} and slac.model.decode_from == "posterior"
    assert slac.model.observation_decoder.fixed_scale == pytest.approx(math.sqrt(0.1))
    assert slac.pretrain_updates == 1000
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=["algo=slac"])
        kw = agent_kwargs(cfg)
        assert (kw["activation"], kw["observation_std"], kw["decode_from"], kw["pretrain_updates"]) == (
            "tanh", None, "prior", 5000)  # fmt: skip
        cfg = compose("train", overrides=["algo=slac", "algo.activation=relu", "algo.observation_std=0.316",
                                          "algo.decode_from=posterior"])  # fmt: skip
        kw = agent_kwargs(cfg)
        assert (kw["activation"], kw["observation_std"], kw["decode_from"]) == ("relu", 0.316, "posterior")


def test_the_predicted_observation_scale_varies_and_learns():
    torch.manual_seed(0)
    model = SLACModel(OBS, ACT, z1_size=2, z2_size=3, layers=(8,))
    batch = window()
    obs, act = batch["observation"], shift_right(batch["action"])
    mask = batch["collector", "mask"]
    seq = model.infer(obs, act, batch["is_init"])
    loc, scale = model.decode_observation(seq)
    assert scale.shape == obs.shape and (scale >= 0.01).all() and scale.std() > 0  # per step, per dim
    terms = latent_elbo(model, seq, obs, act, shift_right(batch["next", "reward"]), mask)
    torch.testing.assert_close(terms["observation_nll"],
                               -Normal(loc, scale).log_prob(obs).sum(-1)[mask].sum() / 2)  # fmt: skip
    terms["observation_nll"].backward()
    last = model.observation_decoder.mlp[-1]
    assert last.out_features == 2 * OBS  # the mean and the scale
    assert last.weight.grad[OBS:].abs().sum() > 0  # the scale's rows learn from the likelihood
    fixed = SLACModel(OBS, ACT, z1_size=2, z2_size=3, layers=(8,), observation_std=0.3)
    assert fixed.observation_decoder.mlp[-1].out_features == OBS


@pytest.mark.parametrize("decode_from", ["prior", "posterior"])
def test_the_decoders_read_the_chosen_z1_sample(decode_from):
    torch.manual_seed(0)
    model = SLACModel(OBS, ACT, z1_size=2, z2_size=3, layers=(8,), decode_from=decode_from)
    batch = window()
    obs, act = batch["observation"], shift_right(batch["action"])
    seq = model.infer(obs, act, batch["is_init"])
    z1 = seq.z1_prior if decode_from == "prior" else seq.z1
    torch.testing.assert_close(model.decode_observation(seq), model.observation_decoder(torch.cat([z1, seq.z2], -1)))
    # the reward: the previous step's posterior latent, the current step's chosen z1 (the port's
    # f_zda2mur(cat[z_p, prev_z_q, d, prev_d, a]))
    expected = model.reward_decoder(shift_right(seq.latent), act, torch.cat([z1, seq.z2], -1))
    torch.testing.assert_close(model.decode_reward(seq, act), expected)
    assert not torch.allclose(seq.z1_prior, seq.z1)
    # the prior sample is the prior's (N(0, I) at first steps): a reparameterised draw
    eps = (seq.z1_prior - seq.prior_loc) / seq.prior_scale
    assert eps.abs().max() < 6 and eps.std() > 0.3
    # the same seed gives the same posterior samples whatever the decoders read
    torch.manual_seed(0)
    other = SLACModel(OBS, ACT, z1_size=2, z2_size=3, layers=(8,), decode_from="posterior")
    other.load_state_dict(model.state_dict())
    torch.manual_seed(1)
    a = model.infer(obs, act, batch["is_init"]).latent
    torch.manual_seed(1)
    torch.testing.assert_close(other.infer(obs, act, batch["is_init"]).latent, a)
    # the observation likelihood trains the prior only when the decoder reads the prior's sample
    model.zero_grad()
    latent_elbo(model, seq, obs, act, shift_right(batch["next", "reward"]), batch["collector", "mask"])[
        "observation_nll"
    ].backward()
    prior_grad = sum(p.grad.abs().sum() for p in model.z1_prior.parameters() if p.grad is not None)
    assert (prior_grad > 0) == (decode_from == "prior")


def test_burn_in_warms_the_filter_outside_the_elbo():
    torch.manual_seed(0)
    burn = 2
    loss = tiny_agent(pretrain_updates=0, burn_in=burn).loss
    cold = tiny_agent(pretrain_updates=0).loss
    cold.model.load_state_dict(loss.model.state_dict())
    batch = window(2, 7, seed=4)  # a reset at (0, 3): loss step 1 of sequence 0
    rest = batch[:, burn:]

    def seq_of(module, b, seed=3):
        torch.manual_seed(seed)
        return module.infer(b)

    warm, restart = seq_of(loss, batch), seq_of(cold, rest)
    assert warm.latent.shape == restart.latent.shape == (2, 7 - burn, 5)
    # the first loss step carries on from the burn-in: not a first step, a learned prior
    assert warm.first.tolist() == [[False, True, False, False, False], [False] * 5]
    assert restart.first[:, 0].all() and (restart.prior_scale[:, 0] == 1).all()
    assert (warm.prior_scale[:, 0] != 1).any() and warm.initial is not None and not warm.initial.requires_grad
    assert not torch.allclose(warm.posterior_loc[:, 0], restart.posterior_loc[:, 0])
    # the burn-in's observations move the first loss step's posterior; after the reset nothing of them
    other = batch.clone()
    other["observation"][:, :burn] += 1.0
    moved = seq_of(loss, other)
    assert not torch.allclose(moved.posterior_loc[:, 0], warm.posterior_loc[:, 0])
    torch.testing.assert_close(moved.posterior_loc[0, 1:], warm.posterior_loc[0, 1:])
    # the ELBO covers the loss steps only: observation and KL terms on T - burn_in steps, the
    # reward term also at the first loss step (it now has a previous step)
    torch.manual_seed(3)
    seq = loss.infer(batch)
    out = loss.model_terms(batch, seq)
    mask = batch["collector", "mask"][:, burn:]
    model = loss.model
    obs = batch["observation"][:, burn:]
    obs_ll = gaussian_log_likelihood(obs, *model.decode_observation(seq))
    torch.testing.assert_close(out["observation_nll"], -obs_ll[mask].sum() / 2)
    kl = kl_divergence(Normal(seq.posterior_loc, seq.posterior_scale), Normal(seq.prior_loc, seq.prior_scale))
    torch.testing.assert_close(out["kl_latent"], kl.sum(-1)[mask].sum() / 2)
    reward = shift_right(batch["next", "reward"])[:, burn:]
    act = shift_right(batch["action"])[:, burn:]  # the first loss step's a_{t-1}: the burn-in's last
    rew_ll = gaussian_log_likelihood(reward, *model.decode_reward(seq, act))
    with_prev = mask & ~seq.first
    assert with_prev.sum() == 10 - 2 - 1  # 2 padded, the reset
    torch.testing.assert_close(out["reward_nll"], -rew_ll[with_prev].sum() / 2)
    # the whole update runs, its critic on the loss steps' latents
    result = loss.losses(batch)
    assert all(torch.isfinite(result[k]) for k in MODEL_LOSSES + RL_TERMS)


def _load_train():
    spec = importlib.util.spec_from_file_location("recipe_train_slac", ROOT / "recipes" / "train.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.train


TINY_RUN = [
    "algo=slac", "frames.total=400", "frames.init_random=200", "frames.per_batch=200",
    "updates_per_frame=0.02", "buffer.num_slices=3", "buffer.slice_len=8", "buffer.size=10000",
    "eval.every_frames=400", "eval.episodes=1", "checkpoint.every_frames=400", "progress=false",
    "log_every_updates=1", "encoder=gru", "encoder.hidden_size=8", "encoder.context_size=3",
    "optim.num_cells=[16,16]", "algo.z1_size=4", "algo.z2_size=8", "algo.model_layers=[16]",
    "algo.pretrain_updates=2",
]  # fmt: skip


@pytest.mark.parametrize("env", ["Pendulum-V", "Pendulum-V-irregular"])
def test_a_tiny_run_through_the_recipe(tmp_path, env):
    overrides = [*TINY_RUN, f"env={env}"] + (["experiment=irregular"] if "irregular" in env else [])
    train = _load_train()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=overrides)
    assert cfg.algo.name == "slac" and cfg.algo.model_lr == 1e-4
    irregular = "irregular" in env
    kwargs = agent_kwargs(cfg)  # the model's transitions read dt exactly when the encoder does
    assert kwargs["dt_key"] == ("dt" if irregular else None)
    assert make_agent(1, 1, **kwargs).loss.model.use_dt is irregular
    summary = train(cfg, tmp_path)
    losses = summary["history"]["losses"]  # one row per update (log_every_updates=1)
    assert summary["frames"] == 400 and summary["updates"] == len(losses) == 8  # 2 phases of 4
    assert ["loss_qvalue" in row for row in losses] == [False] * 2 + [True] * 6  # 2 pre-training
    for row in losses:
        for key in MODEL_LOSSES:
            assert math.isfinite(row[key]), (key, row)
    assert json.loads((tmp_path / "summary.json").read_text())["final_eval"]["frames"] == 400
    info = json.loads((tmp_path / "run_info.json").read_text())
    assert json.dumps(info).count("slac") >= 1


def test_bad_config_values_fail_clearly(tmp_path):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        with pytest.raises(Exception, match="z1_size"):
            compose("train", overrides=["algo=slac", "algo.z1_size=abc"])
        with pytest.raises(Exception, match="model_lrr"):
            compose("train", overrides=["algo=slac", "algo.model_lrr=1"])
        cfg = compose("train", overrides=[*TINY_RUN, "algo.model_lr=-1"])
    with pytest.raises(ValueError, match="model_lr must be a finite number > 0, got model_lr=-1.0"):
        _load_train()(cfg, tmp_path)



def test_the_pretraining_block_is_made_before_sacs_first_update(update_run):
    """loop.update (the off-policy loop's update phase): 5 pre-training updates, 2 RL updates a
    phase: the first phase makes its 2 updates and 3 model steps (SLAC.model_updates), all
    pre-training ones, as the port's one block; the next phase's updates are SAC's."""
    torch.manual_seed(3)
    agent = tiny_agent(pretrain_updates=5)
    run = update_run(agent, lambda k: window(seed=k))
    loop.update(run, 2)
    assert run.updater.num_updates == 2 and int(agent.loss.model_updates) == 5
    assert ["loss_qvalue" in row for row in run.history["losses"]] == [False, False]
    assert [row["model_updates"] for row in run.history["model"]] == [5]  # the block's last step
    seconds = run.history["seconds"]  # the model steps' wall clock apart from the RL updates'
    assert seconds["model"] > 0 and seconds["update"] > 0
    assert agent.algorithm.model_updates(2, agent.loss) == 0
    loop.update(run, 2)
    assert ["loss_qvalue" in row for row in run.history["losses"]] == [False, False, True, True]
    assert len(run.history["model"]) == 1
    with pytest.raises(RuntimeError, match="SLACLoss has made its 5 pre-training updates"):
        agent.loss.model_losses(window())
