"""A lean collection policy: the same math as encoder + actor head, without module overhead.

Collection runs the policy once per frame at batch size 1. There, TorchRL's module
stack (the encoder's TensorDict modules, ``ProbabilisticActor`` building a
``TanhNormal``) and even ``nn.Linear`` itself (a transposed-weight GEMV, about 4x
slower than a product with a pre-transposed weight at this size) cost several
times the arithmetic: about 600 microseconds per step against about 100 here.
:class:`ActingPolicy` therefore evaluates the same functions on tensors, with
weights transposed once and refreshed whenever a parameter changes (optimiser
steps and ``load_state_dict`` bump their version counters), and writes only what
the env and the replay buffer need: the action and the encoders' next states.
Written by hand because neither TorchRL nor torch offers a fused batch-1 path.
It shares every parameter with the full policy (tests check that both act
identically); the full policy stays the one for evaluation and analysis, since
it also writes the contexts.
"""

from __future__ import annotations

from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModuleBase
from tensordict.nn.utils import biased_softplus
from torch import Tensor, nn
from torch.distributions.normal import _standard_normal
from torchrl.envs.utils import ExplorationType, exploration_type

from torchrl_gruode.modules._threads import single_thread
from torchrl_gruode.modules.encoders import ContextEncoder, _require
from torchrl_gruode.modules.gruode import ODEFunc
from torchrl_gruode.ode import check_dt, odesolve

__all__ = ["ActingPolicy"]

_ACTIVATIONS = {nn.Tanh: torch.tanh, nn.ReLU: torch.relu, nn.ELU: nn.functional.elu}


def _normal_params(extractor: NormalParamExtractor, out: Tensor) -> tuple[Tensor, Tensor]:
    """``NormalParamExtractor(out)``, inlined for its default biased softplus (module calls
    cost more than the arithmetic at batch 1)."""
    mapping = extractor.scale_mapping
    if type(mapping) is not biased_softplus:
        return extractor(out)
    loc, scale = out.chunk(2, -1)
    scale = nn.functional.softplus(scale + mapping.bias).add_(mapping.min_val)
    return loc, scale.clamp_min_(extractor.scale_lb)


class _Weights:
    """Transposed, contiguous copies of some parameters, rebuilt when any of them changes.

    ``build(dry=True)`` lists the source parameters (read once), ``build(dry=False)``
    derives the copies; a source's data pointer and version counter tell a change.
    """

    def __init__(self, build):
        self._build = build
        self._sources: list[Tensor] | None = None
        self._key = None
        self.values: dict[str, Tensor] = {}

    def get(self) -> dict[str, Tensor]:
        if self._sources is None:
            self._sources = self._build(dry=True)[0]
        key = tuple((t.data_ptr(), t._version) for t in self._sources)
        if key != self._key:
            with torch.no_grad():
                self.values = self._build(dry=False)[1]
            self._key = key
        return self.values


def _linear_t(lin: nn.Linear) -> tuple[Tensor, Tensor]:
    return lin.weight.t().contiguous(), lin.bias.detach().clone()


class _EncoderStep:
    """``ContextEncoder.step`` on 2-D tensors with cached transposed weights."""

    def __init__(self, encoder: ContextEncoder):
        self.enc = encoder
        core = encoder.core_name
        if core == "gruode" and type(encoder.core.cell.ode_func) is not ODEFunc:
            core = "gruode_custom_ode"
        self.core = core
        self.weights = _Weights(self._build)

    def _build(self, dry: bool):
        enc = self.enc
        embed = enc.embed
        parts = [embed.observation[0]] + [m[0] for m in (embed.action, embed.reward) if m is not None]
        sources = [p for lin in parts for p in (lin.weight, lin.bias)]
        if enc.core_name == "gruode":
            cell = enc.core.cell.gru_cell
            rnn = [cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh]
            if self.core == "gruode":
                f = enc.core.cell.ode_func
                rnn += [f.lin1.weight, f.lin1.bias, f.lin2.weight, f.lin2.bias]
        elif enc.core_name in ("gru", "lstm"):
            m = enc.core.gru if enc.core_name == "gru" else enc.core.lstm
            rnn = [m.weight_ih_l0, m.weight_hh_l0, m.bias_ih_l0, m.bias_hh_l0]
        else:
            rnn = [enc.core[0].weight, enc.core[0].bias]
        head = enc.context.head.linear
        sources += rnn + [head.weight, head.bias]
        if dry:
            return sources, None
        # one block-diagonal product embeds (o, a, r) at once: the same sums, zeros elsewhere
        ins = [lin.in_features for lin in parts]
        outs = [lin.out_features for lin in parts]
        w = torch.zeros(sum(ins), sum(outs), dtype=head.weight.dtype, device=head.weight.device)
        b, i, o = [], 0, 0
        for lin, n_in, n_out in zip(parts, ins, outs):
            w[i : i + n_in, o : o + n_out] = lin.weight.t()
            b.append(lin.bias)
            i, o = i + n_in, o + n_out
        values = {"embed_w": w, "embed_b": torch.cat(b)}
        if enc.core_name == "mlp":
            values["core_w"], values["core_b"] = _linear_t(enc.core[0])
        else:
            values["w_ih"], values["w_hh"] = rnn[0].t().contiguous(), rnn[1].t().contiguous()
            values["b_ih"], values["b_hh"] = rnn[2].detach().clone(), rnn[3].detach().clone()
            if self.core == "gruode":
                values["w1"], values["b1"] = _linear_t(enc.core.cell.ode_func.lin1)
                values["w2"], values["b2"] = _linear_t(enc.core.cell.ode_func.lin2)
        values["head_w"], values["head_b"] = _linear_t(head)
        return sources, values

    def __call__(self, td: TensorDictBase, n: int) -> tuple[Tensor, list[Tensor]]:
        enc, w = self.enc, self.weights.get()
        inputs = [td.get(enc.observation_key).reshape(n, -1)]
        if enc.embed.action is not None:
            inputs.append(td.get(enc.prev_action_key).reshape(n, -1))
        if enc.embed.reward is not None:
            inputs.append(td.get(enc.prev_reward_key).reshape(n, -1))
        raw = torch.cat(inputs, -1) if len(inputs) > 1 else inputs[0]
        x = torch.addmm(w["embed_b"], raw, w["embed_w"]).relu_()
        if "d" in enc.embed.inputs:
            x = torch.cat([x, td.get(enc.dt_key).reshape(n, 1)], -1)
        states = []
        if self.core == "mlp":
            h = torch.addmm(w["core_b"], x, w["core_w"]).relu_()
        else:
            fix = "Append agent.primers (the encoders' make_tensordict_primer()) to the env."
            prev = [_require(td, k, fix) for k in enc.state_keys]
            reset = td.get("is_init").reshape(n, 1)
            hx = [torch.where(reset, 0.0, p.reshape(n, -1)) for p in prev]
            gi = torch.addmm(w["b_ih"], x, w["w_ih"])
            gh = torch.addmm(w["b_hh"], hx[0], w["w_hh"])
            if self.core == "lstm":
                i, f, g, o = (gi + gh).chunk(4, -1)
                c = torch.sigmoid(f) * hx[1] + torch.sigmoid(i) * torch.tanh(g)
                h = torch.sigmoid(o) * torch.tanh(c)
                states = [h, c]
            else:
                H = hx[0].shape[-1]
                rz = torch.sigmoid(gi[:, : 2 * H] + gh[:, : 2 * H])
                nn_ = torch.tanh(torch.addcmul(gi[:, 2 * H :], rz[:, :H], gh[:, 2 * H :]))
                h = torch.addcmul(nn_, rz[:, H:], hx[0] - nn_)  # GRUCell: n + z (h - n)
                if enc.core_name == "gruode":
                    h = self._ode(td, h, n, w)
                states = [h]
            states = [s.reshape(p.shape) for s, p in zip(states, prev)]
        out = torch.addmm(w["head_b"], h, w["head_w"])
        loc, scale = _normal_params(enc.context.head.extract, out)
        feats = enc.context.features
        if feats == "params":
            features = torch.cat([loc, 2.0 * scale.log()], -1)
        elif feats == "mean":
            features = loc
        else:
            features = loc + scale * torch.randn_like(scale)
        return features, states

    def _ode(self, td, h, n, w):
        module = self.enc.core
        dt = module._dt(td)
        check_dt(dt)
        if isinstance(dt, Tensor):
            dt = dt.reshape(n, 1)
        cell = module.cell
        if self.core != "gruode" or cell.method != "euler":
            return odesolve(cell.ode_func, h, dt, method=cell.method, steps=cell.steps)
        hs = dt / cell.steps if cell.steps > 1 else dt
        for _ in range(cell.steps):
            f = torch.addmm(w["b2"], torch.addmm(w["b1"], h, w["w1"]).tanh_(), w["w2"])
            h = torch.addcmul(h, hs, f) if isinstance(hs, Tensor) else torch.add(h, f, alpha=hs)
        return h


class _HeadStep:
    """The actor network (TorchRL ``MLP`` + output map) with cached transposed weights."""

    def __init__(self, head: nn.Module):
        self.head = head
        self.layers = list(head.mlp)
        self.weights = _Weights(self._build)

    def _build(self, dry: bool):
        lins = [m for m in self.layers if isinstance(m, nn.Linear)]
        sources = [p for lin in lins for p in (lin.weight, lin.bias)]
        if dry:
            return sources, None
        return sources, {str(i): _linear_t(lin) for i, lin in enumerate(lins)}

    def __call__(self, obs: Tensor, features: Tensor):
        w = self.weights.get()
        y, k = torch.cat([obs, features], -1), 0
        for layer in self.layers:
            if isinstance(layer, nn.Linear):
                wt, b = w[str(k)]
                y, k = torch.addmm(b, y, wt), k + 1
            else:
                y = _ACTIVATIONS[type(layer)](y)
        if isinstance(self.head.out_map, NormalParamExtractor):
            return _normal_params(self.head.out_map, y)
        return self.head.out_map(y)


class ActingPolicy(TensorDictModuleBase):
    """Encoders, then the actor network, then a tanh-Gaussian sample or a noisy deterministic action.

    Args:
        encoders: the encoders to step; the first one's features feed the actor
            (the others only record their state, for ``initial_state="stored"``).
        net: the actor network (the head's ``_Head``: a TorchRL ``MLP`` and an output
            map), giving ``(loc, scale)`` for ``kind="tanh_normal"`` or the action for
            ``kind="deterministic"``.
        full_policy: the TensorDict policy it mirrors (used for the interaction
            types it does not implement, e.g. ``MEAN``).

    Keyword Args:
        kind: ``"tanh_normal"`` (SAC: ``tanh(loc + scale * eps)`` when exploring,
            ``tanh(loc)`` otherwise, as TorchRL's ``TanhNormal``) or
            ``"deterministic"`` (TD3).
        noise: TD3's exploration module (``AdditiveGaussianModule``), applied as it
            applies itself (when exploring).
        observation_key, action_key: keys.

    Examples:
        >>> import torch
        >>> from torchrl_gruode.agents import make_agent
        >>> from torchrl_gruode.training import make_task_env
        >>> agent = make_agent(1, 1, hidden_size=8)
        >>> env = make_task_env("Pendulum-V", seed=0, agent=agent)
        >>> td = agent.exploration_policy(env.reset())
        >>> td["action"].shape, td["next", "actor_state"].shape
        (torch.Size([1]), torch.Size([8]))
    """

    def __init__(
        self,
        encoders: list[ContextEncoder],
        net: nn.Module,
        full_policy: TensorDictModuleBase,
        *,
        kind: Literal["tanh_normal", "deterministic"],
        noise: TensorDictModuleBase | None = None,
        observation_key: str = "observation",
        action_key: str = "action",
    ):
        super().__init__()
        if kind not in ("tanh_normal", "deterministic"):
            raise ValueError(f"kind must be 'tanh_normal' or 'deterministic', got kind={kind!r}")
        self.encoders = nn.ModuleList(encoders)
        self.net = net
        self.__dict__["full_policy"] = full_policy  # shares the parameters: no second registration
        self.kind = kind
        self.noise = noise
        self.observation_key = observation_key
        self.action_key = action_key
        self._steps = [_EncoderStep(enc) for enc in encoders]
        self._head = _HeadStep(net)
        in_keys = []
        for enc in encoders:
            in_keys += [k for k in enc.in_keys if k not in in_keys]
        self.in_keys = in_keys
        self.out_keys = [action_key] + [("next", k) for enc in encoders for k in enc.state_keys]

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        mode = exploration_type()
        if mode not in (None, ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
            return self.full_policy(tensordict)
        obs = tensordict.get(self.observation_key)
        batch = obs.shape[:-1]
        n = batch.numel()
        with single_thread(n == 1):  # one env: intra-op threads only add synchronisation
            return self._act(tensordict, obs, batch, n, mode)

    def _act(self, tensordict, obs, batch, n, mode):
        features = None
        for step in self._steps:
            feats, states = step(tensordict, n)
            for key, value in zip(step.enc.state_keys, states):
                tensordict.set(("next", key), value)
            if features is None:
                features = feats
        out = self._head(obs.reshape(n, -1), features)
        if self.kind == "tanh_normal":
            loc, scale = out
            if mode is ExplorationType.RANDOM:  # TanhNormal.rsample; the default is deterministic
                loc = loc + _standard_normal(loc.shape, dtype=loc.dtype, device=loc.device) * scale
            lim = 1.0 - torch.finfo(loc.dtype).resolution  # TorchRL's safe tanh
            action = loc.tanh().clamp_(-lim, lim)
        else:
            action = out
        tensordict.set(self.action_key, action.reshape(*batch, -1))
        if self.noise is not None:
            self.noise(tensordict)
        return tensordict
