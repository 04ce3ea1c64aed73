"""The recurrent losses' keys: ``in_keys`` are exactly what a batch must hold, ``set_keys`` renames
them, ``out_keys`` are what ``losses`` returns; SAC's entropy-coefficient loss against TorchRL's."""

from __future__ import annotations

import re

import pytest
import torch
from tensordict import TensorDict

from torchrl_gruode import keys
from torchrl_gruode.agents import make_agent
from torchrl_gruode.objectives.recurrent import encode_window, next_step_mask, slice_mask
from torchrl_gruode.training.builders import stored_keys

B, T, OBS, ACT, H = 3, 6, 2, 1, 8
NEXT = [("next", keys.REWARD), ("next", keys.DONE), ("next", keys.TERMINATED)]


def batch(agent, seed=0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    is_init = torch.zeros(B, T, 1, dtype=torch.bool)
    is_init[:, 0] = True
    is_init[1, 3] = True
    terminated = torch.zeros(B, T, 1, dtype=torch.bool)
    terminated[1, 2] = True
    mask = torch.ones(B, T, dtype=torch.bool)
    mask[2, -2:] = False
    td = TensorDict(
        {
            keys.OBSERVATION: torch.randn(B, T, OBS, generator=g),
            keys.ACTION: torch.rand(B, T, ACT, generator=g) * 2 - 1,
            keys.PREV_ACTION: torch.rand(B, T, ACT, generator=g) * 2 - 1,
            keys.PREV_REWARD: torch.randn(B, T, 1, generator=g),
            keys.DT: 0.02 + 0.08 * torch.rand(B, T, 1, generator=g),
            keys.IS_INIT: is_init,
            "next": {keys.REWARD: torch.randn(B, T, 1, generator=g), keys.DONE: terminated.clone(),
                     keys.TERMINATED: terminated, keys.TRUNCATED: torch.zeros_like(terminated)},
            keys.MASK: mask,
            "unread": torch.randn(B, T, 4, generator=g),
        },
        batch_size=[B, T],
    )  # fmt: skip
    for enc in agent.encoders:  # stored states, read with initial_state="stored"
        for key in enc.state_keys:
            td.set(key, torch.randn(B, T, *enc.make_tensordict_primer().primers[key].shape, generator=g))
    return td


#: name -> (make_agent options, the encoder inputs the loss must read besides the shared ones)
CASES = {
    "gru": (dict(encoder="gru"), [keys.PREV_ACTION, keys.PREV_REWARD]),
    "gruode_env_dt": (dict(encoder="gruode", dt_key=keys.DT), [keys.PREV_ACTION, keys.PREV_REWARD, keys.DT]),
    "mlp_no_reward": (dict(encoder="mlp", reward_embedding=0), [keys.PREV_ACTION]),
    "lstm_stored": (dict(encoder="lstm", initial_state="stored"),
                    [keys.PREV_ACTION, keys.PREV_REWARD, "actor_state_h", "actor_state_c",
                     "critic_state_h", "critic_state_c"]),
    "gru_shared": (dict(encoder="gru", shared_encoder=True), [keys.PREV_ACTION, keys.PREV_REWARD]),
}  # fmt: skip


def agent_for(algo, case, **kwargs):
    torch.manual_seed(0)
    options, _ = CASES[case]
    return make_agent(OBS, ACT, algo=algo, hidden_size=H, context_size=2, num_cells=(8,),
                      **options, **kwargs)  # fmt: skip


def losses(agent, td):
    torch.manual_seed(1)  # the same SAC sample and TD3 target noise in every call
    return agent.loss.losses(td)


@pytest.mark.parametrize("algo", ["sac", "td3"])
@pytest.mark.parametrize("case", list(CASES))
def test_in_keys_are_exactly_what_the_loss_reads(algo, case):
    agent = agent_for(algo, case)
    in_keys = agent.loss.in_keys
    expected = {keys.OBSERVATION, keys.IS_INIT, keys.ACTION, keys.MASK, *NEXT, *CASES[case][1]}
    assert set(in_keys) == expected and len(in_keys) == len(expected)
    # TorchRL's head keys are not inputs of a batch: the contexts come from the encoders
    assert not {"actor_context", "critic_context", "loc", "scale"} & set(in_keys)
    data = batch(agent)
    full = losses(agent, data.clone())
    only = losses(agent, data.select(*in_keys).clone())  # nothing else is needed ...
    for key in full.keys():
        torch.testing.assert_close(only[key], full[key], msg=key)
    for key in in_keys:  # ... and every key is read (the mask changes the result)
        if key == keys.MASK:
            assert not torch.equal(losses(agent, data.exclude(key).clone())["loss_qvalue"], full["loss_qvalue"])
        else:
            with pytest.raises(KeyError, match=re.escape(f"reads [{key!r}], which the batch lacks")):
                losses(agent, data.exclude(key).clone())


@pytest.mark.parametrize("case", ["gru", "lstm_stored"])
def test_the_replay_buffer_keeps_what_the_loss_reads(case):
    agent = agent_for("sac", case)
    assert set(agent.loss.in_keys) - set(stored_keys(agent)) == {keys.MASK}  # the sampler's


@pytest.mark.parametrize("algo", ["sac", "td3"])
@pytest.mark.parametrize("case", ["gru", "gru_shared"])
def test_out_keys_are_what_losses_returns(algo, case):
    agent = agent_for(algo, case)
    out = losses(agent, batch(agent))
    assert sorted(agent.loss.out_keys) == sorted(out.keys())
    assert ("loss_kl_actor" in agent.loss.out_keys) == (case != "gru_shared")


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_set_keys_renames_what_the_loss_reads(algo):
    agent = agent_for(algo, "gru")
    data = batch(agent)
    reference = losses(agent, data.clone())
    renamed = data.clone()
    for old, new in ((("next", keys.REWARD), ("next", "r")), (("next", keys.DONE), ("next", "d")),
                     (("next", keys.TERMINATED), ("next", "term")), (keys.MASK, "valid")):  # fmt: skip
        renamed.rename_key_(old, new)
    # (the action key is also the one TorchRL's loss writes for the heads, as in SACLoss/TD3Loss)
    agent.loss.set_keys(reward="r", done="d", terminated="term", mask="valid")
    assert {("next", "r"), ("next", "d"), ("next", "term"), "valid"} <= set(agent.loss.in_keys)
    out = losses(agent, renamed)
    for key in reference.keys():
        torch.testing.assert_close(out[key], reference[key], msg=key)
    with pytest.raises(KeyError):  # the old names are no longer read
        losses(agent, data.clone())
    with pytest.raises(ValueError, match="rewrd is not an accepted tensordict key"):
        agent.loss.set_keys(rewrd="r")


def test_alpha_loss_is_torchrls_masked_mean():
    """loss_alpha = mean over real steps of TorchRL's -log_alpha (log_prob + target_entropy)."""
    agent = agent_for("sac", "gru", alpha_init=0.3)
    loss = agent.loss
    data = batch(agent)
    torch.manual_seed(2)
    out = loss.losses(data.clone())
    torch.manual_seed(2)  # the same draws again, to read the actor loss's log-probabilities
    td_value, td_actor, outputs = loss.prepare(data.clone())
    loss.qvalue_v2_loss(td_value)  # draws its next actions first, as in losses()
    log_prob = loss.actor_loss(td_actor)[1]["log_prob"]
    mask = outputs["mask"]
    assert log_prob.shape == mask.shape and not mask.all()
    torchrl_terms = loss.alpha_loss(log_prob)  # TorchRL's (public) per-step alpha loss
    by_hand = -loss.log_alpha * (log_prob + loss.target_entropy)
    torch.testing.assert_close(torchrl_terms, by_hand)
    torch.testing.assert_close(out["loss_alpha"], by_hand[mask].mean())
    torch.testing.assert_close(out["alpha"], torch.tensor(0.3))
    assert loss.target_entropy == -ACT
    # its gradient reaches log_alpha only
    (grad,) = torch.autograd.grad(out["loss_alpha"], [loss.log_alpha], retain_graph=True)
    torch.testing.assert_close(grad, -(log_prob[mask] + loss.target_entropy).mean().detach().reshape(grad.shape))


def test_the_plumbing_helpers_on_their_own():
    agent = agent_for("td3", "gru", burn_in=2)
    data = batch(agent)
    mask = slice_mask(data)
    out = encode_window(agent.critic_encoder, data, mask, burn_in=2)
    assert out.features.shape[:2] == (B, T - 2)
    # the loss's own pass is the helper's
    _, _, outputs = agent.loss.prepare(data.clone())
    torch.testing.assert_close(outputs["critic"].features, out.features)
    value_mask = next_step_mask(mask, data[keys.IS_INIT], data["next", keys.TERMINATED])
    assert bool(value_mask[1, 2]) and not bool(value_mask[2, -3]) and not value_mask[:, -1].any()
