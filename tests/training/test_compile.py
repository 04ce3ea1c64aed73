"""Updater(compile=True): the encoders' scans under torch.compile give the eager update."""

from __future__ import annotations

import pytest
import torch

from torchrl_gruode.agents import make_agent
from torchrl_gruode.training.builders import Updater, make_optimizer


@pytest.mark.parametrize("encoder", ["gruode", "gru"])
def test_compiled_scans_match_the_eager_update(slice_batch, encoder):
    batch = slice_batch(0, 3, 6, 3, 1)
    results = {}
    for compile in (False, True):
        torch.manual_seed(0)
        agent = make_agent(3, 1, algo="sac", encoder=encoder, hidden_size=8, context_size=2,
                           num_cells=[16, 16])  # fmt: skip
        before = torch.cat([p.detach().flatten().clone() for p in agent.loss.parameters()])
        updater = Updater(agent, make_optimizer(agent, lr=1e-3), compile=compile)
        assert updater.compiled is compile
        torch.manual_seed(1)
        metrics = [updater.step(batch.clone()) for _ in range(2)]
        params = torch.cat([p.detach().flatten() for p in agent.loss.parameters()])
        assert not torch.equal(params, before)  # the updates moved the parameters
        results[compile] = (metrics, params)
    (eager, p_eager), (compiled, p_compiled) = results[False], results[True]
    for a, b in zip(eager, compiled):
        for key in ("loss_qvalue", "loss_actor", "loss_alpha"):
            torch.testing.assert_close(a[key], b[key], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(p_eager, p_compiled, rtol=1e-5, atol=1e-6)


def test_compile_warns_when_the_agent_has_no_scan_to_compile():
    agent = make_agent(3, 1, algo="pearl", hidden_size=8, num_cells=[16, 16])
    with pytest.warns(UserWarning, match=r"the 'pearl' agent's encoders have none, so nothing is compiled"):
        updater = Updater(agent, make_optimizer(agent, lr=1e-3), compile=True)
    assert not updater.compiled
