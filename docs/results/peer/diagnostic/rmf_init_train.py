"""Diagnostic: recipes/train.py with pomdp-baselines' initialisation of heads and LSTMs.

Heads: hidden Linear weights U(+-1/sqrt(size(0))) (their fanin_init), biases 0.1; the
last layer U(+-1e-3) for the actor, U(+-3e-3) for the critics. LSTM: orthogonal weights,
zero biases. Applied to the loss's parameters, then copied to the target copies.
"""
import math
import sys

import torch

import torchrl_gruode.agents as agents

_orig = agents.make_agent


def _reinit(params, last_bound):
    keys = [k for k in params.keys(True, True)]
    lin = sorted({k[:-1] for k in keys if k[-1] == "weight" and "lstm" not in k and "mlp" in k or (k[-1] == "weight" and k[0] == "module" and len(k) == 3)})
    last = lin[-1]
    with torch.no_grad():
        for prefix in lin:
            w, b = params.get(prefix + ("weight",)), params.get(prefix + ("bias",))
            if prefix == last:
                w.uniform_(-last_bound, last_bound)
                b.uniform_(-last_bound, last_bound)
            else:
                bound = 1.0 / math.sqrt(w.shape[-2])
                w.uniform_(-bound, bound)
                b.fill_(0.1)
    return lin


def _reinit_lstm(params):
    with torch.no_grad():
        for k, v in params.items(True, True):
            if "lstm" in k:
                if k[-1].startswith("weight"):
                    torch.nn.init.orthogonal_(v)
                else:
                    v.zero_()


def make_agent(*args, **kwargs):
    ag = _orig(*args, **kwargs)
    L = ag.loss
    print("actor layers", _reinit(L.actor_network_params, 1e-3))
    print("critic layers", _reinit(L.qvalue_network_params, 3e-3))
    for name in ("actor_encoder_params", "critic_encoder_params"):
        if hasattr(L, name):
            _reinit_lstm(getattr(L, name))
    with torch.no_grad():
        for name in ("actor_network", "qvalue_network", "actor_encoder", "critic_encoder"):
            tgt = getattr(L, f"target_{name}_params", None)
            if tgt is not None:
                src = getattr(L, f"{name}_params")
                for k, v in tgt.items(True, True):
                    v.copy_(src.get(k))
    return ag


agents.make_agent = make_agent
sys.argv[0] = "recipes/train.py"
import runpy  # noqa: E402

runpy.run_path("recipes/train.py", run_name="__main__")
