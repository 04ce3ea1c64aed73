"""VRM: the ELBO's terms against torch.distributions and closed forms, the model's filtering (resets,
dt, acting = training pass, separate scale nets), the ELBO learning a fixed batch, the first-impression
model frozen after pre-training, the pre-training block before SAC's first update, true window-start
inputs, where gradients go, the heads' inputs (the states and, with heads_read_reward, r_t: acting and
training), bad options, and tiny runs through recipes/train.py."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from torch.distributions import Normal, kl_divergence
from torchrl.envs import ExplorationType, set_exploration_type

from torchrl_gruode.agents import make_agent
from torchrl_gruode.algorithms import VRM
from torchrl_gruode.algorithms.heads import bounded_spec
from torchrl_gruode.modules.vrm_model import VariationalRNN, VRMEncoder
from torchrl_gruode.objectives.vrm import MODEL_TERMS, VRMLoss, vrnn_elbo
from torchrl_gruode.training import loop
from torchrl_gruode.training.builders import (
    TRAJ_KEY,
    Updater,
    make_optimizer,
    make_replay_buffer,
    make_task_env,
)
from torchrl_gruode.training.config import agent_kwargs
from torchrl_gruode.training.window_start import ZeroWindowStart

ROOT = Path(__file__).resolve().parents[2]
OBS, ACT = 2, 1
MODEL_LOSSES = tuple(k for k in MODEL_TERMS if k.startswith("loss_"))
RL_LOSSES = ("loss_qvalue", "loss_actor", "loss_alpha")
TINY = dict(latent_size=2, rnn_size=5, model_layers=(8,), decoder_layers=(8,), num_cells=(8,))


def tiny_agent(**kwargs):
    return make_agent(OBS, ACT, algo="vrm", **{**TINY, **kwargs})


def window(b=2, t=6, *, seed=0, dt=False):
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
        td["dt"] = torch.rand(b, t, 1, generator=g) * 0.1
    return td


def tiny_model(**kwargs):
    return VariationalRNN(OBS + 1, ACT, latent_size=3, rnn_size=4, layers=(8,), decoder_layers=(8,), **kwargs)


def model_batch(seed=0):
    td = window(seed=seed)
    x = torch.cat([td["observation"], td["prev_reward"]], -1)
    return x, td["prev_action"], td["is_init"], td["collector", "mask"]


# ------------------------------------------------------------------ the ELBO's terms
def test_kl_term_matches_torch_distributions():
    torch.manual_seed(0)
    model = tiny_model()
    x, a, is_init, mask = model_batch()
    out = model.scan(x, a, is_init)
    q = Normal(out.posterior_loc, out.posterior_scale)
    p = Normal(out.prior_loc, out.prior_scale)
    per_step = kl_divergence(q, p).sum(-1)  # [B, T]
    expected = (per_step * mask).sum() / mask.shape[0]
    terms = vrnn_elbo(out, x, mask, observation_size=OBS)
    torch.testing.assert_close(terms["kl"], expected, rtol=1e-5, atol=1e-6)
    assert terms["kl"] > 0  # learned prior and posterior differ at initialisation


def test_reconstruction_log_likelihoods_match_the_closed_form():
    torch.manual_seed(1)
    model = tiny_model()
    x, a, is_init, mask = model_batch(seed=1)
    out = model.scan(x, a, is_init)
    terms = vrnn_elbo(out, x, mask, observation_size=OBS)
    # -log N(x; mu, s^2) = (x - mu)^2 / (2 s^2) + log s + log(2 pi) / 2, in float64 numpy
    xs, mu, s = (v.detach().double().numpy() for v in (x, out.decoder_loc, out.decoder_scale))
    nll = (xs - mu) ** 2 / (2 * s**2) + np.log(s) + 0.5 * math.log(2 * math.pi)
    m = mask.numpy()[..., None]
    obs = (nll[..., :OBS] * m).sum() / 2
    rew = (nll[..., OBS:] * m).sum() / 2
    assert terms["observation_nll"].item() == pytest.approx(obs, rel=1e-5)
    assert terms["reward_nll"].item() == pytest.approx(rew, rel=1e-5)
    # the padded steps do not count: changing them changes nothing
    x2 = x.clone()
    x2[1, -2:] = 100.0
    out2 = model.scan(x2, a, is_init, sample=False)
    out1 = model.scan(x, a, is_init, sample=False)
    t1, t2 = (vrnn_elbo(o, v, mask, observation_size=OBS) for o, v in ((out1, x), (out2, x2)))
    for key in t1:
        torch.testing.assert_close(t1[key], t2[key])


# ------------------------------------------------------------------ the model's filtering
def test_resets_cut_the_history_and_dt_enters_the_recurrence():
    torch.manual_seed(2)
    model = tiny_model()
    x, a, is_init, _ = model_batch(seed=2)
    out = model.scan(x, a, is_init, sample=False)
    assert out.prev_state[:, 0].abs().sum() == 0 and out.prev_state[0, 3].abs().sum() == 0  # resets
    x2 = x.clone()
    x2[0, :3] += 5.0  # the first episode of sequence 0 changes: its second one does not
    out2 = model.scan(x2, a, is_init, sample=False)
    torch.testing.assert_close(out.state[0, 3:], out2.state[0, 3:])
    assert not torch.allclose(out.state[0, :3], out2.state[0, :3])
    # dt: an input of the prior, the posterior and the cell when use_dt
    torch.manual_seed(2)
    timed = tiny_model(use_dt=True)
    dt = torch.rand(*x.shape[:2], 1) * 0.1
    o1 = timed.scan(x, a, is_init, dt, sample=False)
    o2 = timed.scan(x, a, is_init, dt * 2, sample=False)
    for field in ("state", "prior_loc", "posterior_loc"):
        assert not torch.allclose(getattr(o1, field), getattr(o2, field)), field
    with pytest.raises(ValueError, match="use_dt=True: pass the steps' dt"):
        timed.scan(x, a, is_init)


@pytest.mark.parametrize("cell, separate", [("lstm", False), ("gru", False), ("lstm", True)])
def test_the_scan_matches_pytorch_cells_and_the_posterior_module(cell, separate):
    """The scan's step (precomputed input projections, written-out cell equations) against the
    modules called plainly: posterior(d, a, dt, phi), then nn.LSTMCell / nn.GRUCell; also with
    separate mean and scale MLPs (VRM's code)."""
    torch.manual_seed(8)
    model = tiny_model(cell=cell, use_dt=True, separate_scale_nets=separate)
    x, a, is_init, _ = model_batch(seed=8)
    dt = torch.rand(*x.shape[:2], 1) * 0.1
    out = model.scan(x, a, is_init, dt, sample=False)
    trans, phi = torch.cat([a, dt], -1), model.features(x)
    state = (torch.zeros(2, 4), torch.zeros(2, 4))
    states, q_locs, q_scales = [], [], []
    for t in range(x.shape[1]):
        keep = (~is_init[:, t]).float()
        state = (state[0] * keep, state[1] * keep)
        q_loc, q_scale = model.posterior(state[0], trans[:, t], phi[:, t])
        inp = torch.cat([phi[:, t], q_loc, trans[:, t]], -1)
        state = model.cell(inp, state) if cell == "lstm" else (model.cell(inp, state[0]), state[1])
        states.append(state[0]), q_locs.append(q_loc), q_scales.append(q_scale)
    torch.testing.assert_close(out.state, torch.stack(states, 1), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out.posterior_loc, torch.stack(q_locs, 1), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out.posterior_scale, torch.stack(q_scales, 1), rtol=1e-5, atol=1e-6)


def test_separate_scale_nets_are_vrm_codes_mean_and_scale_mlps():
    """separate_scale_nets=True: each Gaussian is a mean MLP and a scale MLP of the same sizes
    (vrdm.py's f_da2mu_p / f_da2sig_p, ...), scale = softplus(scale MLP) + min_scale; the ELBO
    trains both; the option reaches the agent's models and the recipes' config."""
    torch.manual_seed(12)
    model = tiny_model(separate_scale_nets=True)
    shared = tiny_model()
    for name in ("prior", "posterior", "decoder"):
        net, one = getattr(model, name), getattr(shared, name)
        assert net.mlp[-1].out_features == net.scale_mlp[-1].out_features == one.mlp[-1].out_features // 2
        widths = [[m.out_features for m in mlp if isinstance(m, torch.nn.Linear)] for mlp in (net.mlp, net.scale_mlp)]
        assert widths[0] == widths[1]
        assert not hasattr(one, "scale_mlp")
        inputs = torch.randn(3, net.mlp[0].in_features)
        loc, scale = net(inputs)
        torch.testing.assert_close(loc, net.mlp(inputs))
        torch.testing.assert_close(scale, torch.nn.functional.softplus(net.scale_mlp(inputs)) + net.min_scale)
    x, a, is_init, mask = model_batch(seed=12)
    terms = vrnn_elbo(model.scan(x, a, is_init), x, mask, observation_size=OBS)
    params = [p for name in ("prior", "posterior", "decoder") for p in getattr(model, name).scale_mlp.parameters()]
    grads = torch.autograd.grad(sum(terms.values()), params)
    assert all(g.abs().sum() > 0 for g in grads)
    agent = tiny_agent(separate_scale_nets=True)
    assert all(m.separate_scale_nets for m in agent.actor_encoder.models)
    assert not any(m.separate_scale_nets for m in tiny_agent().actor_encoder.models)
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=["algo=vrm", "algo.separate_scale_nets=true"])
    assert cfg.algo.separate_scale_nets is True and agent_kwargs(cfg)["separate_scale_nets"] is True


def test_vrm_codes_options_decode_the_prior_and_keep_the_action_out_of_the_cell():
    """decode_from="prior": x_t decoded from p(z_t | d_{t-1}, a_{t-1}) (its mean without sampling,
    a reparameterised sample with); cell_reads_action=False: the cell reads [phi(x_t), z_t], as
    VRM's vrdm.py, checked against nn.LSTMCell called plainly."""
    torch.manual_seed(9)
    model = tiny_model(decode_from="prior", cell_reads_action=False)
    assert model.cell.input_size == 8 + 3  # phi's features and z: no action
    x, a, is_init, _ = model_batch(seed=9)
    out = model.scan(x, a, is_init, sample=False)
    phi, state, states = model.features(x), (torch.zeros(2, 4), torch.zeros(2, 4)), []
    for t in range(x.shape[1]):
        keep = (~is_init[:, t]).float()
        state = (state[0] * keep, state[1] * keep)
        q_loc, _ = model.posterior(state[0], a[:, t], phi[:, t])  # the posterior still reads a_{t-1}
        state = model.cell(torch.cat([phi[:, t], q_loc], -1), state)
        states.append(state[0])
    torch.testing.assert_close(out.state, torch.stack(states, 1), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out.decoder_loc, model.decoder(out.prev_state, out.prior_loc)[0])
    sampled = model.scan(x, a, is_init)
    nll = vrnn_elbo(sampled, x, torch.ones(2, 6, dtype=torch.bool), observation_size=OBS)["observation_nll"]
    prior_params = list(model.prior.parameters())
    grads = torch.autograd.grad(nll, prior_params, allow_unused=True)
    assert all(g is not None and g.abs().sum() > 0 for g in grads)  # the reconstruction trains the prior
    default = tiny_model()
    grads = torch.autograd.grad(vrnn_elbo(default.scan(x, a, is_init), x, torch.ones(2, 6, dtype=torch.bool),
                                          observation_size=OBS)["observation_nll"], list(default.prior.parameters()),
                                allow_unused=True)  # fmt: skip
    assert all(g is None for g in grads)  # from the posterior (the paper's ELBO) it does not
    with pytest.raises(ValueError, match=r"decode_from='both' is not supported; expected one of \('posterior', 'prior'\)"):
        tiny_model(decode_from="both")
    with pytest.raises(ValueError, match=r"decode_from='next' is not supported"):
        VRM(decode_from="next")
    agent = tiny_agent(decode_from="prior", cell_reads_action=False)
    assert all(m.decode_from == "prior" and not m.cell_reads_action for m in agent.actor_encoder.models)


@pytest.mark.parametrize("heads_read_reward", [False, True])
def test_acting_steps_reproduce_the_training_pass(heads_read_reward):
    """The encoder's TensorDict step, carried through ("next", state), gives the states of the window
    pass (with no exploration type set both feed the posterior's mean), and with heads_read_reward
    the step's prev_reward after them."""
    torch.manual_seed(3)
    enc = VRMEncoder(OBS, ACT, latent_size=2, rnn_size=4, layers=(8,), decoder_layers=(8,), dt_key="dt",
                     heads_read_reward=heads_read_reward)  # fmt: skip
    batch = window(b=2, t=6, seed=3, dt=True)  # with a reset at step 3 of sequence 0
    states = {k: torch.zeros(2, 4) for k in enc.state_keys}
    contexts = []
    for t in range(6):
        td = batch[:, t].select("observation", "prev_action", "prev_reward", "is_init", "dt").clone()
        td.update(states)
        out = enc(td)
        contexts.append(out["actor_context"])
        states = {k: out["next", k] for k in enc.state_keys}
    acting = torch.stack(contexts, 1)
    passes = [enc.models[i].scan(*enc.model_inputs(batch), sample=False).state for i in range(2)]
    expected = torch.cat(passes + ([batch["prev_reward"]] if heads_read_reward else []), -1)
    assert enc.out_features == acting.shape[-1] == 8 + heads_read_reward
    torch.testing.assert_close(acting, expected, rtol=1e-5, atol=1e-6)


# ------------------------------------------------------------------ learning and freezing
def test_the_elbo_decreases_on_a_fixed_batch():
    torch.manual_seed(4)
    model = tiny_model()
    x, a, is_init, mask = model_batch(seed=4)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    values = []
    for _ in range(40):
        terms = vrnn_elbo(model.scan(x, a, is_init), x, mask, observation_size=OBS)
        loss = terms["observation_nll"] + terms["reward_nll"] + terms["kl"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        values.append(loss.item())
    first, last = np.mean(values[:5]), np.mean(values[-5:])
    assert last < first - 0.25 * abs(first), (first, last)


def _snapshot(params):
    return [p.detach().clone() for p in params]


def _changed(before, params):
    return not all(torch.equal(b, p) for b, p in zip(before, params))


def test_the_first_impression_model_is_frozen_after_pretraining():
    torch.manual_seed(5)
    agent = tiny_agent(pretrain_updates=2, model_lr=1e-2)
    enc, groups = agent.actor_encoder, agent.parameter_groups()
    ids = [id(p) for params in groups.values() for p in params]
    assert len(ids) == len(set(ids)) and {id(p) for p in agent.loss.parameters()} <= set(ids)
    opt = make_optimizer(agent, lr=3e-4)
    assert {g["name"]: g["lr"] for g in opt.param_groups}["model"] == 1e-2
    updater = Updater(agent, opt)
    fim, klm = (list(m.parameters()) for m in enc.models)
    fim0, klm0, actor0 = _snapshot(fim), _snapshot(klm), _snapshot(groups["actor"])
    for step in range(2):  # pre-training: the first-impression model only
        metrics = updater.step(window(seed=step))
        assert "loss_qvalue" not in metrics.keys() and set(MODEL_LOSSES) <= set(metrics.keys())
    assert _changed(fim0, fim) and not _changed(klm0, klm) and not _changed(actor0, groups["actor"])
    fim1, klm1 = _snapshot(fim), _snapshot(klm)
    for step in range(2, 4):  # then the keep-learning model and SAC; the first one stays
        metrics = updater.step(window(seed=step))
        assert {*RL_LOSSES, *MODEL_LOSSES} <= set(metrics.keys())
    assert not _changed(fim1, fim)
    assert _changed(klm1, klm) and _changed(actor0, groups["actor"])
    assert metrics["model_updates"].item() == 4
    assert agent.loss.state_dict()["model_updates"].item() == 4  # the count travels with checkpoints


def test_a_sequential_update_counts_once_and_keeps_the_phases():
    """Updater(sequential=True): the critic-side pass then the actor pass on the same batch; the
    actor pass reuses the states, adds no model terms and is not a model update."""
    torch.manual_seed(11)
    agent = tiny_agent(pretrain_updates=2, model_lr=1e-2)
    updater = Updater(agent, make_optimizer(agent, lr=3e-4), sequential=True)
    groups, (fim, klm) = agent.parameter_groups(), (list(m.parameters()) for m in agent.actor_encoder.models)
    actor0, klm0 = _snapshot(groups["actor"]), _snapshot(klm)
    for step in range(2):
        metrics = updater.step(window(seed=step))
        assert "loss_qvalue" not in metrics.keys() and "loss_actor" not in metrics.keys()
        assert metrics["model_updates"].item() == step + 1
    assert not _changed(actor0, groups["actor"]) and not _changed(klm0, klm)
    fim1 = _snapshot(fim)
    calls = []
    encode = agent.actor_encoder.encode_model
    agent.actor_encoder.encode_model = lambda *a, **k: calls.append(a[0]) or encode(*a, **k)
    metrics = updater.step(window(seed=2))
    assert calls == ["first_impression", "keep_learning"]  # one pass of each: the actor pass reuses them
    assert {*RL_LOSSES, *MODEL_LOSSES} <= set(metrics.keys()) and metrics["model_updates"].item() == 3
    assert not _changed(fim1, fim) and _changed(klm0, klm) and _changed(actor0, groups["actor"])


def test_the_pretraining_block_is_made_before_sacs_first_update(update_run):
    """loop.update (the off-policy loop's update phase): with 6 pre-training updates and 4 RL updates
    a phase, the first phase makes its 4 updates and then 2 model steps (VRM.model_updates), all
    pre-training ones; the next phase's updates are SAC's and add no model step."""
    torch.manual_seed(13)
    agent = tiny_agent(pretrain_updates=6, model_lr=1e-2)
    run = update_run(agent, lambda k: window(seed=k))
    fim, klm = (list(m.parameters()) for m in agent.actor_encoder.models)
    actor0, klm0 = _snapshot(agent.parameter_groups()["actor"]), _snapshot(klm)
    loop.update(run, 4)
    rows = run.history["losses"]
    assert run.updater.num_updates == 4 and int(agent.loss.model_updates) == 6  # the whole block
    assert ["loss_qvalue" in row for row in rows] == [False] * 4
    assert [row["model_updates"] for row in rows] == [1, 2, 3, 4]
    model_rows = run.history["model"]  # the block's last step, logged under train/model/
    assert len(model_rows) == 1 and model_rows[0]["model_updates"] == 6
    assert "loss_qvalue" not in model_rows[0] and "grad_norm_model" in model_rows[0]
    assert not _changed(actor0, agent.parameter_groups()["actor"]) and not _changed(klm0, klm)
    assert agent.algorithm.model_updates(4, agent.loss) == 0
    fim1 = _snapshot(fim)
    loop.update(run, 3)  # SAC from the next phase on, with the keep-learning model
    assert ["loss_qvalue" in row for row in rows] == [False] * 4 + [True] * 3
    assert [row["model_updates"] for row in rows[4:]] == [7, 8, 9] and len(run.history["model"]) == 1
    assert not _changed(fim1, fim) and _changed(klm0, klm)
    # a first phase with more updates than the block: its later updates are SAC's, no model step
    other = tiny_agent(pretrain_updates=2)
    assert other.algorithm.model_updates(4, other.loss) == 2  # before any update: the block is still due
    other.loss.model_updates.fill_(4)
    assert other.algorithm.model_updates(4, other.loss) == 0
    with pytest.raises(RuntimeError, match="made its 2 pre-training updates"):
        other.loss.model_losses(window())


def test_the_models_read_the_true_inputs_at_a_window_start():
    """buffer.zero_first_inputs=true zeroes a window's first previous action and reward
    (pomdp-baselines); VRM's code reads the stored ones: bind_replay_buffer takes the transform off."""
    n = 30
    step = torch.arange(n)
    data = TensorDict(
        {TRAJ_KEY: torch.zeros(n, dtype=torch.long), "step": step, "is_init": (step == 0).unsqueeze(-1),
         "prev_action": (step + 1).float().unsqueeze(-1), "prev_reward": (step + 1).float().unsqueeze(-1)},
        [n],
    )  # fmt: skip
    rb = make_replay_buffer(size=100, num_slices=50, slice_len=4, zero_first_inputs=True, inside_episodes=True)
    rb.extend(data)
    assert (rb.sample()["prev_reward"][:, 0] == 0).all()
    agent = tiny_agent()
    agent.algorithm.bind_replay_buffer(agent.loss, rb)
    assert not any(isinstance(t, ZeroWindowStart) for t in rb.transform)
    batch = rb.sample()
    assert (batch["step"][:, 0] > 0).any()  # windows inside the episode
    for key in ("prev_action", "prev_reward"):
        torch.testing.assert_close(batch[key], (batch["step"] + 1).float().unsqueeze(-1))
    agent.algorithm.bind_replay_buffer(agent.loss, make_replay_buffer(size=10, num_slices=1, slice_len=2))  # none


def _grads(loss, batch, terms):
    out = loss.losses(batch)
    total = sum(out[k] for k in terms)
    params = list(loss.parameters())
    grads = torch.autograd.grad(total, params, allow_unused=True)
    return {id(p): g for p, g in zip(params, grads)}


def _some(grads, params):
    return any(grads.get(id(p)) is not None and grads[id(p)].abs().sum() > 0 for p in params)


@pytest.mark.parametrize("heads_read_reward", [False, True])
def test_no_rl_gradient_reaches_the_models_and_no_elbo_gradient_the_heads(heads_read_reward):
    torch.manual_seed(6)
    agent = tiny_agent(pretrain_updates=0, heads_read_reward=heads_read_reward)
    loss, groups, enc = agent.loss, agent.parameter_groups(), agent.actor_encoder
    fim, klm = (list(m.parameters()) for m in enc.models)
    heads = groups["actor"] + groups["critic"] + groups["alpha"]
    rl = _grads(loss, window(seed=6), RL_LOSSES)
    assert not _some(rl, fim + klm) and _some(rl, groups["actor"]) and _some(rl, groups["critic"])
    elbo = _grads(loss, window(seed=6), MODEL_LOSSES)
    assert not _some(elbo, heads) and not _some(elbo, fim) and _some(elbo, klm)
    # during pre-training the ELBO is the first-impression model's
    pre = tiny_agent(pretrain_updates=5)
    fim_p, klm_p = (list(m.parameters()) for m in pre.actor_encoder.models)
    grads = _grads(pre.loss, window(seed=6), MODEL_LOSSES)
    assert _some(grads, fim_p) and not _some(grads, klm_p)


def test_the_heads_read_both_models_states_at_t_and_the_targets_at_t_plus_1():
    """heads_read_reward=False: the heads' context is the two states, the target's the states at t + 1
    (the previous behaviour; the reward variant: the test after this one)."""
    torch.manual_seed(9)
    agent = tiny_agent(pretrain_updates=0, heads_read_reward=False)
    loss, enc = agent.loss, agent.actor_encoder
    batch = window(seed=9)
    torch.manual_seed(10)
    td_value, td_actor, _ = loss.prepare(batch)
    torch.manual_seed(10)  # the same posterior draws: first-impression pass, then keep-learning
    states = torch.cat([enc.encode_model(m, batch).state for m in ("first_impression", "keep_learning")], -1)
    for td in (td_value, td_actor):
        torch.testing.assert_close(td["critic_context"], states)
        torch.testing.assert_close(td["next", "critic_context"][:, :-1], states[:, 1:])
        torch.testing.assert_close(td["next", "observation"][:, :-1], batch["observation"][:, 1:])
        assert not td["critic_context"].requires_grad
    torch.testing.assert_close(td_actor["actor_context"], states)
    # the value loss leaves out the steps whose next step is another episode's or padding
    assert td_value["collector", "mask"][0].tolist() == [True, True, False, True, True, False]
    assert td_value["collector", "mask"][1].tolist() == [True, True, True, False, False, False]


def _first_linear(module):
    return next(m for m in module.modules() if isinstance(m, torch.nn.Linear))


def _recorded_inputs(module, inputs):
    """Record the inputs of ``module``'s first linear layer (what the head's MLP reads) in ``inputs``."""
    return _first_linear(module).register_forward_pre_hook(lambda _, args: inputs.append(args[0].detach().clone()))


def test_with_heads_read_reward_the_heads_read_r_t_and_the_target_the_steps_reward():
    """heads_read_reward=True (VRM's code's include_obs): the heads' input is one wider, its last
    feature prev_reward[t] (the reward received on arriving at o_t) beside both states at t; the
    target's is the states and the prev_reward of step t + 1 (the reward as the policy reads it:
    with prev_reward="unscaled" not the TD target's surrogate, which this random window tells
    apart). Checked on the contexts and on what the actor's MLP reads."""
    torch.manual_seed(9)
    agent = tiny_agent(pretrain_updates=0, heads_read_reward=True)
    loss, enc, n = agent.loss, agent.actor_encoder, 2 * TINY["rnn_size"]
    assert enc.out_features == n + 1 and agent.algorithm.heads_read_reward
    assert _first_linear(agent.actor_head).in_features == OBS + n + 1
    assert _first_linear(agent.critic_head).in_features == OBS + ACT + n + 1
    assert _first_linear(tiny_agent(heads_read_reward=False).actor_head).in_features == OBS + n
    batch = window(seed=9)
    torch.manual_seed(10)
    td_value, td_actor, _ = loss.prepare(batch)
    torch.manual_seed(10)
    states = torch.cat([enc.encode_model(m, batch).state for m in ("first_impression", "keep_learning")], -1)
    prev_reward, next_reward = batch["prev_reward"], batch["next", "reward"]
    assert not torch.allclose(prev_reward[:, 1:], next_reward[:, :-1])  # random: the two are told apart
    next_input = torch.cat([prev_reward[:, 1:], torch.zeros_like(prev_reward[:, :1])], 1)
    for td in (td_value, td_actor):
        torch.testing.assert_close(td["critic_context"], torch.cat([states, prev_reward], -1))
        torch.testing.assert_close(td["next", "critic_context"][:, :-1, :n], states[:, 1:])
        torch.testing.assert_close(td["next", "critic_context"][..., n:], next_input)
        torch.testing.assert_close(td["next", "actor_context"], td["next", "critic_context"])
        assert not td["critic_context"].requires_grad
    torch.testing.assert_close(td_actor["actor_context"], td_actor["critic_context"])
    # what the actor's MLP reads in the losses: (o_t, states, prev_reward[t]) and, for the
    # target's next action, (o_{t+1}, states at t + 1, prev_reward[t + 1])
    seen = []
    hook = _recorded_inputs(agent.actor_head, seen)
    try:
        loss.losses(batch)
    finally:
        hook.remove()
    last = [x[..., -1:] for x in seen if x.shape[:2] == batch.shape]
    assert any(torch.equal(x, prev_reward) for x in last) and any(torch.equal(x, next_input) for x in last)
    current = next(x for x in seen if x.shape[:2] == batch.shape and torch.equal(x[..., -1:], prev_reward))
    torch.testing.assert_close(current[..., :OBS], batch["observation"])


def test_with_heads_read_reward_acting_reads_the_reward_received_as_training_does():
    """A Pendulum-V rollout of make_agent's exploration policy: at each step the actor's MLP reads
    (o_t, both states, r_t), r_t the reward received on arriving at o_t (0 after the reset, then the
    previous step's ("next", "reward")), and training reads the same context from the rollout."""
    torch.manual_seed(14)
    agent = make_agent(1, 1, algo="vrm", pretrain_updates=0, **TINY)
    assert agent.exploration_policy is agent.policy and agent.actor_encoder.heads_read_reward
    env = make_task_env("Pendulum-V", seed=0, agent=agent)
    seen = []
    hook = _recorded_inputs(agent.actor_head, seen)
    try:
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            traj = env.rollout(6, agent.exploration_policy)
    finally:
        hook.remove()
    assert len(seen) == traj.shape[0] == 6
    inputs = torch.stack([x.reshape(-1) for x in seen])  # [T, 1 + 2 * rnn_size + 1]
    received = torch.cat([torch.zeros(1, 1), traj["next", "reward"][:-1]])
    assert (received[1:] != 0).all()  # Pendulum's rewards: the check is not on zeros
    torch.testing.assert_close(inputs[:, -1:], received)
    torch.testing.assert_close(inputs[:, -1:], traj["prev_reward"])
    torch.testing.assert_close(inputs[:, :1], traj["observation"])
    torch.testing.assert_close(inputs[:, 1:], traj["actor_context"])
    # the loss's training pass reads the rollout's own r_t beside the states
    td_value, _, _ = agent.loss.prepare(traj.unsqueeze(0))
    torch.testing.assert_close(td_value["critic_context"][0, :, -1:], traj["actor_context"][:, -1:])
    torch.testing.assert_close(td_value["next", "critic_context"][0, :-1, -1:], traj["actor_context"][1:, -1:])


def test_heads_read_reward_reaches_the_agent_from_the_config():
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        default = compose("train", overrides=["algo=vrm"])
        off = compose("train", overrides=["algo=vrm", "algo.heads_read_reward=false"])
    assert default.algo.heads_read_reward is True and agent_kwargs(default)["heads_read_reward"] is True
    assert off.algo.heads_read_reward is False and agent_kwargs(off)["heads_read_reward"] is False
    assert tiny_agent(heads_read_reward=False).actor_encoder.out_features == 2 * TINY["rnn_size"]


def test_burn_in_warms_the_models_without_gradient():
    torch.manual_seed(7)
    agent = tiny_agent(pretrain_updates=0, burn_in=2)
    out = agent.loss.losses(window(b=2, t=8, seed=7))
    assert {*RL_LOSSES, *MODEL_LOSSES} <= set(out.keys())
    enc = agent.actor_encoder
    warm = enc.encode_model("keep_learning", window(b=2, t=8, seed=7), burn_in=2)
    assert warm.state.shape[1] == 6 and warm.prev_state[:, 0].abs().sum() > 0  # carried over


def test_options_are_checked():
    for kwargs, message in (
        ({"latent_size": 0}, "latent_size must be an int >= 1, got latent_size=0"),
        ({"rnn_size": 2.5}, "rnn_size must be an int >= 1, got rnn_size=2.5"),
        ({"cell": "rnn"}, r"cell='rnn' is not a recurrent cell of VRM's model; choose one of \('lstm', 'gru'\)"),
        ({"model_layers": ()}, r"model_layers must be a non-empty sequence of layer sizes >= 1, got model_layers=\[\]"),
        ({"decoder_layers": (8, 0)}, r"decoder_layers must be a sequence of layer sizes >= 1, got decoder_layers=\[8, 0\]"),
        ({"model_lr": 0.0}, "model_lr must be a finite number > 0, got model_lr=0.0"),
        ({"model_kl_weight": float("nan")}, "model_kl_weight must be a finite number >= 0, got model_kl_weight=nan"),
        ({"pretrain_updates": -1}, "pretrain_updates must be an int >= 0, got pretrain_updates=-1"),
    ):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            VRM(**kwargs)
    agent = tiny_agent(cell="gru")
    assert isinstance(agent.loss, VRMLoss) and len(agent.encoders) == 1
    assert agent.actor_encoder.state_keys == ["actor_vrm_first_impression_d", "actor_vrm_keep_learning_d"]
    with pytest.raises(ValueError, match="algo='vrm' keeps one pair of models"):
        VRM().make_loss(agent.actor_head, agent.critic_head, agent.actor_encoder,
                        make_agent(OBS, ACT, encoder="gru", hidden_size=6).critic_encoder,
                        action_spec=bounded_spec(None, ACT))  # fmt: skip
    with pytest.raises(TypeError, match="VRMLoss needs a VRMEncoder, got ContextEncoder"):
        VRMLoss(agent.actor_head, agent.critic_head, make_agent(OBS, ACT, hidden_size=6).actor_encoder,
                action_spec=bounded_spec(None, ACT))  # fmt: skip
    with pytest.raises(ValueError, match="model='world' is not one of VRM's models"):
        agent.actor_encoder.encode_model("world", window())


# ------------------------------------------------------------------ the recipe
def _load(recipe: str):
    spec = importlib.util.spec_from_file_location(f"recipe_{recipe}_vrm", ROOT / "recipes" / f"{recipe}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.train if recipe == "train" else module


TINY_RUN = [
    "algo=vrm", "frames.total=400", "frames.init_random=200", "frames.per_batch=200",
    "updates_per_frame=0.02", "buffer.num_slices=3", "buffer.slice_len=8", "buffer.size=10000",
    "eval.every_frames=400", "eval.episodes=1", "checkpoint.every_frames=400", "progress=false",
    "log_every_updates=1", "optim.num_cells=[16,16]", "algo.latent_size=3", "algo.rnn_size=8",
    "algo.model_layers=[16]", "algo.decoder_layers=[16]", "algo.pretrain_updates=6",
]  # fmt: skip


@pytest.mark.parametrize("env", ["Pendulum-V", "Pendulum-V-irregular"])
def test_a_tiny_run_through_the_recipe(tmp_path, env):
    irregular = "irregular" in env
    overrides = [*TINY_RUN, f"env={env}"] + (["experiment=irregular"] if irregular else [])
    train = _load("train")
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=overrides)
    assert cfg.algo.name == "vrm" and cfg.algo.model_lr == 8e-4 and cfg.algo.cell == "lstm"
    assert cfg.buffer.zero_first_inputs  # the preset's; VRM's bind_replay_buffer takes it off
    kwargs = agent_kwargs(cfg)  # the models read dt exactly on the irregular task
    assert kwargs["dt_key"] == ("dt" if irregular else None)
    enc = make_agent(1, 1, **kwargs).actor_encoder
    assert all(m.use_dt is irregular for m in enc.models) and ("dt" in enc.in_keys) is irregular
    summary = train(cfg, tmp_path)
    losses = summary["history"]["losses"]  # one row per update (log_every_updates=1)
    assert summary["frames"] == 400 and summary["updates"] == len(losses) == 8  # 2 phases of 4
    # the 6 pre-training updates in the first phase: its 4 updates, then 2 model steps; SAC after
    assert ["loss_qvalue" in row for row in losses] == [False] * 4 + [True] * 4
    for row in losses:
        for key in MODEL_LOSSES:
            assert math.isfinite(row[key]), (key, row)
    assert [row["model_updates"] for row in losses] == [1, 2, 3, 4, 7, 8, 9, 10]
    assert [row["model_updates"] for row in summary["history"]["model"]] == [6]
    assert json.loads((tmp_path / "summary.json").read_text())["final_eval"]["frames"] == 400
    if not irregular:  # recipes/evaluate.py reads the checkpoint (the models' states as primers)
        evaluate = _load("evaluate")
        with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
            eval_cfg = compose("evaluate", overrides=[f"ckpt_path={tmp_path}", "episodes=1"])
        result = evaluate.run(eval_cfg)
        assert math.isfinite(result["mean"]) and (tmp_path / "evaluation.json").exists()


def test_a_resumed_run_replays_the_uninterrupted_one(tmp_path):
    """Cut after the first update phase (the 6 pre-training updates: 4, then 2 model steps): the
    resumed run's losses are the uninterrupted run's, with no more model steps (the pre-training
    count travels with the checkpoint)."""
    train = _load("train")
    overrides = [*TINY_RUN, "env=Pendulum-V", "eval.every_frames=200", "checkpoint.every_frames=200"]
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        whole = train(compose("train", overrides=overrides), tmp_path / "whole")
        train(compose("train", overrides=[*overrides, "frames.total=200"]), tmp_path / "cut")
        resumed = train(compose("train", overrides=[*overrides, "resume=true"]), tmp_path / "cut")
    keys = ("observation_nll", "reward_nll", "kl_latent", "loss_qvalue")
    rows = [[tuple(row.get(k) for k in keys) for row in run["history"]["losses"]] for run in (whole, resumed)]
    assert len(rows[0]) == 8 and rows[0] == rows[1]
    assert whole["history"]["model"] == resumed["history"]["model"] and len(whole["history"]["model"]) == 1


def test_bad_config_values_fail_clearly(tmp_path):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        with pytest.raises(Exception, match="rnn_size"):
            compose("train", overrides=["algo=vrm", "algo.rnn_size=abc"])
        with pytest.raises(Exception, match="model_lrr"):
            compose("train", overrides=["algo=vrm", "algo.model_lrr=1"])
        cfg = compose("train", overrides=[*TINY_RUN, "env=Pendulum-V", "algo.model_lr=-1"])
    with pytest.raises(ValueError, match="model_lr must be a finite number > 0, got model_lr=-1.0"):
        _load("train")(cfg, tmp_path)

