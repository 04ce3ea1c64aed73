"""VRM's variational recurrent model (Han, Doya & Tani 2019), and the encoder of its two copies.

A variational RNN over the sequence of ``x_t = concat(o_t, r_t)`` (the observation and
the reward received on arriving at it, as VRM's ``x``) and the previous action
``a_{t-1}``; per step:

* a learned prior ``p(z_t | d_{t-1}, a_{t-1})`` and a posterior
  ``q(z_t | d_{t-1}, a_{t-1}, phi(x_t))``, diagonal Gaussians, ``phi`` a feature net of ``x``;
* a deterministic recurrent state ``d_t = cell([phi(x_t), z_t, a_{t-1}], d_{t-1})``, an
  LSTM cell (VRM's ``mtlstm`` with one level and time scale 1) or a GRU cell, with
  ``z_t`` drawn from the posterior (reparameterised);
* a Gaussian decoder ``p(x_t | d_{t-1}, z_t)`` of the observation and the reward (one
  Gaussian over ``x``, its scale predicted, as VRM's ``sig_scale="auto"``).

Two options follow VRM's public code (``vrdm.py``) where it differs from the paper's ELBO:
``decode_from="prior"`` decodes ``x_t`` from a sample of the prior ``p(z_t | d_{t-1},
a_{t-1})`` (its ``forward_generative``: a one-step prediction) instead of the posterior's
(``"posterior"``, the default, the paper's ELBO), and ``cell_reads_action=False`` feeds the
cell ``[phi(x_t), z_t]`` only (its ``rnn``: the action reaches ``d`` through ``z``). A third
follows its networks: each Gaussian (prior, posterior, decoder) is by default one MLP whose
outputs' two halves are the mean and the scale's pre-activation; VRM's code has a separate
MLP of the same sizes for each (``f_da2mu_p`` / ``f_da2sig_p``, ``f_daphi2mu_q`` /
``f_daphi2sig_q``, ``f_dz2mux`` / ``f_dz2sigx``): ``separate_scale_nets=True``.

Hidden layers use ``tanh`` (VRM's ``feedforward_actfun_rnn``); predicted scales are
``softplus(.) + min_scale``. The state is zero at an episode start (``is_init``; there
``a_{-1} = 0`` and the prior is the learned one at ``d = 0``, as in VRM) and at a window start
(no state crosses a window; the loss's ``burn_in`` warms it up), whose step reads the previous
action and reward the batch holds: :class:`~torchrl_gruode.algorithms.VRM` keeps them the true
ones, as VRM's code does (see its ``bind_replay_buffer``).

**Irregular observation times** (``use_dt=True``): the interval ``dt_t`` between
observations ``t - 1`` and ``t`` is an extra input of the recurrence: of the prior and
the posterior of ``z_t`` (the transition from ``d_{t-1}``) and of the cell's step to
``d_t``. On the regular tasks (``use_dt=False``) nothing reads it.

:class:`VRMEncoder` holds VRM's two models, the *first-impression* model and the
*keep-learning* model (same architecture, separate parameters), and is the agent's one
encoder: acting, it steps both on each transition and writes ``concat(d^fim_t, d^klm_t, r_t)``
(``heads_read_reward=True``, VRM's code's ``include_obs``, ``r_t`` the step's
``prev_reward``) or ``concat(d^fim_t, d^klm_t)``, what SAC's actor and critic read next to the
observation (:meth:`VRMEncoder.head_context`, which the loss's training pass uses too). Which model trains when is the
loss's business (:class:`~torchrl_gruode.objectives.vrm.VRMLoss`).

Tensors in, tensors out (:class:`VariationalRNN`); the TensorDict plumbing is the
encoder's (:class:`VRMEncoder`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.data import Composite, Unbounded
from torchrl.envs.utils import exploration_type
from torchrl.modules import MLP

from torchrl_gruode import keys
from torchrl_gruode.argcheck import positive_int
from torchrl_gruode.modules.encoders import require_key

__all__ = ["CELLS", "DECODE_FROM", "MODEL_NAMES", "VRMEncoder", "VRNNOutput", "VariationalRNN"]

#: The recurrent cells a :class:`VariationalRNN` can use (VRM: ``"lstm"``).
CELLS = ("lstm", "gru")
#: Which sample of ``z_t`` the decoder reads: the posterior's (the paper's ELBO) or the prior's
#: (VRM's code).
DECODE_FROM = ("posterior", "prior")
#: VRM's two models, in the order their states are concatenated.
MODEL_NAMES = ("first_impression", "keep_learning")


def _check_size(value, name: str) -> int:
    return positive_int(value, name)


def _check_layers(layers, name: str, *, allow_empty: bool = True) -> tuple[int, ...]:
    layers = tuple(layers)
    if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in layers) or (
        not layers and not allow_empty
    ):
        what = "a non-empty sequence" if not allow_empty else "a sequence"
        raise ValueError(f"{name} must be {what} of layer sizes >= 1, got {name}={list(layers)}")
    return layers


def _flat(v: Tensor | None) -> Tensor | None:
    """``v`` as ``[N, features]`` (None stays None)."""
    return None if v is None else v.reshape(-1, v.shape[-1])


class _GaussianNet(nn.Module):
    """A diagonal Gaussian of the concatenated inputs: ``(loc, softplus(.) + min_scale)``.

    One tanh MLP with ``2 * out_features`` outputs (the mean, then the scale's), or with
    ``separate=True`` two tanh MLPs of the same sizes, one for the mean (``mlp``) and one for
    the scale (``scale_mlp``), as VRM's code. Either way the first layers read the same inputs,
    so :meth:`first_layer` gives them as one linear map (the two stacked), which the scan
    splits to precompute the parts that do not depend on the recurrence.

    Examples:
        >>> net = _GaussianNet(3, 2, (8,), 1e-3, separate=True)
        >>> loc, scale = net(torch.zeros(4, 1), torch.zeros(4, 2))
        >>> loc.shape, bool((scale > 0).all()), net.first_layer()[0].shape
        (torch.Size([4, 2]), True, torch.Size([16, 3]))
    """

    def __init__(self, in_features: int, out_features: int, layers: Sequence[int], min_scale: float,
                 *, separate: bool = False):  # fmt: skip
        super().__init__()
        self.min_scale = float(min_scale)
        self.separate = bool(separate)
        width = out_features if self.separate else 2 * out_features
        self.mlp = MLP(in_features=in_features, out_features=width, num_cells=list(layers), activation_class=nn.Tanh)
        if self.separate:
            self.scale_mlp = MLP(
                in_features=in_features, out_features=out_features, num_cells=list(layers), activation_class=nn.Tanh
            )

    def first_layer(self) -> tuple[Tensor, Tensor]:
        """``(weight, bias)`` of the first layer(s): the mean's rows, then the scale's (separate)."""
        first = self.mlp[0]
        if not self.separate:
            return first.weight, first.bias
        other = self.scale_mlp[0]
        return torch.cat([first.weight, other.weight], 0), torch.cat([first.bias, other.bias], 0)

    def later_layers(self) -> tuple[tuple[nn.Module, ...], ...]:
        """The layers after the first: one tuple, or the mean's and the scale's (separate)."""
        if not self.separate:
            return (tuple(self.mlp)[1:],)
        return tuple(self.mlp)[1:], tuple(self.scale_mlp)[1:]

    def finish(self, first: Tensor, later: tuple | None = None) -> tuple[Tensor, Tensor]:
        """``(loc, scale)`` from the first layer's output ``first`` (``later``: :meth:`later_layers`,
        if already taken)."""
        later = self.later_layers() if later is None else later
        if self.separate:
            loc, raw = first.chunk(2, -1)
            for layer in later[0]:
                loc = layer(loc)
            for layer in later[1]:
                raw = layer(raw)
        else:
            for layer in later[0]:
                first = layer(first)
            loc, raw = first.chunk(2, -1)
        return loc, nn.functional.softplus(raw) + self.min_scale

    def forward(self, *inputs: Tensor) -> tuple[Tensor, Tensor]:
        return self.finish(nn.functional.linear(torch.cat(inputs, -1), *self.first_layer()))


@dataclass
class VRNNOutput:
    """What :meth:`VariationalRNN.scan` gives for a ``[B, T]`` window (every tensor ``[B, T, .]``).

    Attributes:
        state: ``d_t``, the recurrent state after reading step ``t`` (what SAC reads).
        prev_state: ``d_{t-1}`` as the step saw it (zero at resets and at the window start).
        z: the posterior samples.
        posterior_loc, posterior_scale: ``q(z_t | d_{t-1}, a_{t-1}, x_t)``.
        prior_loc, prior_scale: ``p(z_t | d_{t-1}, a_{t-1})``.
        decoder_loc, decoder_scale: ``p(x_t | d_{t-1}, z_t)``, over ``x = concat(o, r)``.
        final_state: the cell's state after the last step (a tuple), to continue from.

    Examples:
        >>> model = VariationalRNN(3, 1, latent_size=2, rnn_size=4, layers=(8,), decoder_layers=(8,))
        >>> out = model.scan(torch.randn(2, 5, 3), torch.randn(2, 5, 1), torch.zeros(2, 5, 1, dtype=torch.bool))
        >>> out.z.shape, out.prior_loc.shape, [s.shape for s in out.final_state]  # an LSTM cell: (h, c)
        (torch.Size([2, 5, 2]), torch.Size([2, 5, 2]), [torch.Size([2, 4]), torch.Size([2, 4])])
        >>> torch.equal(out.prev_state[:, 1:], out.state[:, :-1])  # no reset inside the window
        True
    """

    state: Tensor
    prev_state: Tensor
    z: Tensor
    posterior_loc: Tensor
    posterior_scale: Tensor
    prior_loc: Tensor
    prior_scale: Tensor
    decoder_loc: Tensor
    decoder_scale: Tensor
    final_state: tuple[Tensor, ...]


class VariationalRNN(nn.Module):
    """One of VRM's variational recurrent models (see the module's docstring).

    Args:
        input_size: features of ``x`` (VRM: the observation's and 1 for the reward).
        action_size: features of the action.

    Keyword Args:
        latent_size: dimensions of ``z`` (VRM: 64).
        rnn_size: units of the recurrent cell, the size of ``d`` (VRM: 256).
        cell: ``"lstm"`` (VRM) or ``"gru"``.
        layers: hidden sizes of the feature net ``phi`` (its output has ``layers[-1]``
            features), the prior and the posterior (VRM: ``[128]``); not empty.
        decoder_layers: hidden sizes of the decoder (VRM: ``[128, 128]``).
        use_dt: the recurrence also reads the step's interval ``dt`` (irregular tasks).
        min_scale: the floor of every predicted scale (VRM's ``SIG_MIN``: 1e-3).
        decode_from: ``"posterior"`` (the paper's ELBO) or ``"prior"`` (VRM's code): the
            sample of ``z_t`` the decoder reads.
        cell_reads_action: the cell reads ``a_{t-1}`` next to ``[phi(x_t), z_t]``
            (False: VRM's code; ``dt`` is still read with ``use_dt``).
        separate_scale_nets: the prior, the posterior and the decoder each predict their scale
            by an MLP of its own, of the mean's sizes (VRM's code); False (default): one MLP
            gives the mean and the scale (its outputs' two halves).

    Examples:
        >>> model = VariationalRNN(3, 1, latent_size=2, rnn_size=4, layers=(8,), decoder_layers=(8,))
        >>> x, a = torch.randn(2, 5, 3), torch.randn(2, 5, 1)
        >>> out = model.scan(x, a, torch.zeros(2, 5, 1, dtype=torch.bool))
        >>> out.state.shape, out.decoder_loc.shape, out.prev_state[:, 0].abs().sum().item()
        (torch.Size([2, 5, 4]), torch.Size([2, 5, 3]), 0.0)
        >>> VariationalRNN(3, 1, cell="rnn")
        Traceback (most recent call last):
        ...
        ValueError: cell='rnn' is not a recurrent cell of VRM's model; choose one of ('lstm', 'gru')
    """

    def __init__(
        self,
        input_size: int,
        action_size: int,
        *,
        latent_size: int = 64,
        rnn_size: int = 256,
        cell: str = "lstm",
        layers: Sequence[int] = (128,),
        decoder_layers: Sequence[int] = (128, 128),
        use_dt: bool = False,
        min_scale: float = 1e-3,
        decode_from: str = "posterior",
        cell_reads_action: bool = True,
        separate_scale_nets: bool = False,
    ):
        super().__init__()
        if decode_from not in DECODE_FROM:
            raise ValueError(f"decode_from={decode_from!r} is not supported; expected one of {DECODE_FROM}")
        self.decode_from = decode_from
        self.cell_reads_action = bool(cell_reads_action)
        self.separate_scale_nets = separate = bool(separate_scale_nets)
        self.input_size = _check_size(input_size, "input_size")
        self.action_size = _check_size(action_size, "action_size")
        self.latent_size = _check_size(latent_size, "latent_size")
        self.rnn_size = _check_size(rnn_size, "rnn_size")
        if cell not in CELLS:
            raise ValueError(f"cell={cell!r} is not a recurrent cell of VRM's model; choose one of {CELLS}")
        self.cell_type = cell
        layers = _check_layers(layers, "layers", allow_empty=False)
        decoder_layers = _check_layers(decoder_layers, "decoder_layers")
        if not min_scale > 0:
            raise ValueError(f"min_scale must be > 0, got min_scale={min_scale}")
        self.use_dt = bool(use_dt)
        step = action_size + int(self.use_dt)  # what the transition reads besides d: a_{t-1}, [dt_t]
        feature_size = self.feature_size = layers[-1]
        self.features = MLP(
            in_features=input_size, out_features=feature_size, num_cells=list(layers), activation_class=nn.Tanh
        )
        self.prior = _GaussianNet(rnn_size + step, latent_size, layers, min_scale, separate=separate)
        self.posterior = _GaussianNet(rnn_size + step + feature_size, latent_size, layers, min_scale,
                                      separate=separate)  # fmt: skip
        cell_cls = nn.LSTMCell if cell == "lstm" else nn.GRUCell
        cell_step = step - (0 if self.cell_reads_action else action_size)  # [a_{t-1}], [dt_t]
        self.cell = cell_cls(feature_size + latent_size + cell_step, rnn_size)
        self.decoder = _GaussianNet(rnn_size + latent_size, input_size, decoder_layers, min_scale, separate=separate)

    @property
    def num_states(self) -> int:
        """Tensors in the cell's state: 2 for the LSTM (``d``, the cell memory), 1 for the GRU."""
        return 2 if self.cell_type == "lstm" else 1

    def zero_state(self, batch: int, *, like: Tensor) -> tuple[Tensor, ...]:
        """The zero state of ``batch`` sequences (``like`` gives the dtype and device)."""
        return tuple(like.new_zeros(batch, self.rnn_size) for _ in range(self.num_states))

    def transition_inputs(self, prev_action: Tensor, dt: Tensor | None) -> Tensor:
        """``concat(a_{t-1}, [dt_t])``: what the prior, the posterior and the cell read besides ``d``.

        Raises:
            ValueError: ``dt`` missing for a model built with ``use_dt=True``.
        """
        if not self.use_dt:
            return prev_action
        if dt is None:
            raise ValueError("this VariationalRNN was built with use_dt=True: pass the steps' dt")
        return torch.cat([prev_action, dt.reshape(*prev_action.shape[:-1], 1).to(prev_action.dtype)], -1)

    def _precompute(self, phi: Tensor, trans: Tensor) -> tuple[Tensor, Tensor]:
        """What does not depend on the recurrence, for all steps at once: the ``(a, [dt], phi)``
        part of the posterior's first layer and the ``(phi, a, [dt])`` part of the cell's input
        projection (with its input bias)."""
        r, f, z = self.rnn_size, phi.shape[-1], self.latent_size
        weight, bias = self.posterior.first_layer()
        post = nn.functional.linear(torch.cat([trans, phi], -1), weight[:, r:], bias)
        w = self.cell.weight_ih  # columns: phi, z, trans (the order of the cell's input)
        w_in = torch.cat([w[:, :f], w[:, f + z :]], 1)
        cell_trans = trans if self.cell_reads_action else trans[..., self.action_size :]
        return post, nn.functional.linear(torch.cat([phi, cell_trans], -1), w_in, self.cell.bias_ih)

    def _step_weights(self) -> tuple:
        """The recurrence's own weights: the ``d`` columns of the posterior's first layer(s), the
        ``z`` columns of the cell's input projection (contiguous, once per pass) and the
        posterior's later layers."""
        f = self.feature_size
        w_d = self.posterior.first_layer()[0][:, : self.rnn_size].contiguous()
        w_z = self.cell.weight_ih[:, f : f + self.latent_size].contiguous()
        return w_d, w_z, self.posterior.later_layers()

    def _step(self, post_x, cell_x, state, eps, weights):
        """One step from the precomputed inputs: ``(q_loc, q_scale, z, next state)``.

        The same math as ``posterior(d, a, [dt], phi)`` followed by ``cell([phi, z, [a], [dt]], state)``
        (PyTorch's ``LSTMCell`` / ``GRUCell`` equations), with the parts that do not depend on the
        recurrence computed once per window.
        """
        w_d, w_z, rest = weights
        h = state[0]
        linear = nn.functional.linear
        loc, q_scale = self.posterior.finish(post_x + linear(h, w_d), rest)
        z = loc if eps is None else loc + q_scale * eps
        gx = cell_x + linear(z, w_z)
        gh = linear(h, self.cell.weight_hh, self.cell.bias_hh)
        if self.cell_type == "lstm":
            i, f, g, o = (gx + gh).chunk(4, -1)
            c = torch.sigmoid(f) * state[1] + torch.sigmoid(i) * torch.tanh(g)
            new = (torch.sigmoid(o) * torch.tanh(c), c)
        else:
            xr, xu, xn = gx.chunk(3, -1)
            hr, hu, hn = gh.chunk(3, -1)
            r, u = torch.sigmoid(xr + hr), torch.sigmoid(xu + hu)
            n = torch.tanh(xn + r * hn)
            new = ((1 - u) * n + u * h,)
        return loc, q_scale, z, new

    def scan(
        self,
        x: Tensor,
        prev_action: Tensor,
        is_init: Tensor,
        dt: Tensor | None = None,
        state: tuple[Tensor, ...] | None = None,
        *,
        sample: bool = True,
    ) -> VRNNOutput:
        """Filter a ``[B, T]`` window: posterior samples, states, priors and decoder outputs.

        Args:
            x: ``[B, T, input_size]``, ``concat(o_t, r_t)``.
            prev_action: ``[B, T, action_size]``, ``a_{t-1}`` (zeros at episode starts).
            is_init: ``[B, T]`` or ``[B, T, 1]`` episode starts (the state resets there).
            dt: ``[B, T, 1]`` intervals since the previous observation (with ``use_dt``).
            state: the state before the first step (zeros by default: a window starts afresh).
            sample: feed posterior samples to the cell (False: the posterior's means).

        Padded steps (at the end of a window) are filtered as any other; their outputs are
        masked by the loss and no real step follows them.
        """
        b, t = x.shape[:2]
        reset = is_init.reshape(b, t, 1).to(x.dtype)
        trans = self.transition_inputs(prev_action, dt)
        phi = self.features(x)  # no recurrence: all steps at once
        post_x, cell_x = self._precompute(phi, trans)
        weights = self._step_weights()
        eps = torch.randn(b, t, self.latent_size, dtype=x.dtype, device=x.device) if sample else None
        state = self.zero_state(b, like=x) if state is None else tuple(state)
        prev, new_states, zs, q_locs, q_scales = [], [], [], [], []
        # unbind: one backward op for all steps (indexing each step would add a full-size zero
        # gradient per step)
        keeps = (1.0 - reset).unbind(1)
        posts, cells = post_x.unbind(1), cell_x.unbind(1)
        noises = eps.unbind(1) if eps is not None else (None,) * t
        for i in range(t):
            state = tuple(s * keeps[i] for s in state)
            prev.append(state[0])  # d_{t-1} as this step sees it
            q_loc, q_scale, z, state = self._step(posts[i], cells[i], state, noises[i], weights)
            new_states.append(state[0])
            zs.append(z), q_locs.append(q_loc), q_scales.append(q_scale)
        prev_state = torch.stack(prev, 1)
        z = torch.stack(zs, 1)
        p_loc, p_scale = self.prior(prev_state, trans)  # no feedback: all steps at once
        decoded = z
        if self.decode_from == "prior":  # VRM's code: a reparameterised sample of the prior
            decoded = p_loc + p_scale * torch.randn_like(p_loc) if sample else p_loc
        x_loc, x_scale = self.decoder(prev_state, decoded)
        return VRNNOutput(
            state=torch.stack(new_states, 1), prev_state=prev_state, z=z,
            posterior_loc=torch.stack(q_locs, 1), posterior_scale=torch.stack(q_scales, 1),
            prior_loc=p_loc, prior_scale=p_scale, decoder_loc=x_loc, decoder_scale=x_scale,
            final_state=state,
        )  # fmt: skip

    def step(
        self,
        x: Tensor,
        prev_action: Tensor,
        state: tuple[Tensor, ...],
        *,
        is_init: Tensor | None = None,
        dt: Tensor | None = None,
        sample: bool = True,
    ) -> tuple[Tensor, ...]:
        """One acting step on ``[N, .]`` tensors: the next state (its first tensor is ``d_t``).

        ``sample=False`` feeds the posterior's mean instead of a sample (no random draw).
        """
        if is_init is not None:
            keep = 1.0 - is_init.reshape(x.shape[0], 1).to(x.dtype)
            state = tuple(s * keep for s in state)
        eps = torch.randn(x.shape[0], self.latent_size, dtype=x.dtype, device=x.device) if sample else None
        post_x, cell_x = self._precompute(self.features(x), self.transition_inputs(prev_action, dt))
        return self._step(post_x, cell_x, tuple(state), eps, self._step_weights())[-1]


class VRMEncoder(TensorDictModuleBase):
    """VRM's two variational recurrent models as the agent's one encoder.

    The *first-impression* and the *keep-learning* models (:data:`MODEL_NAMES`) are two
    :class:`VariationalRNN` of the same sizes over ``x_t = concat(o_t, r_t)`` and
    ``a_{t-1}``. The TensorDict ``forward`` is the acting step: both models read the
    transition (resetting at ``is_init``), their states go to ``("next", ...)`` and
    :meth:`head_context` of ``concat(d^fim_t, d^klm_t)`` to :attr:`context_key`, what the
    actor reads (no gradient: acting never trains). Training passes are :meth:`encode_model`'s.

    ``z`` is sampled from the posterior while acting (as VRM), in evaluation too; with no
    exploration type set (a collector's probe of the policy) the posterior's mean is fed
    and no random number is drawn, so such a call does not move the random stream.

    Args:
        observation_size: features of the observation.
        action_size: features of the action.

    Keyword Args:
        latent_size, rnn_size, cell, layers, decoder_layers, decode_from, cell_reads_action,
            separate_scale_nets: each model's sizes and options (:class:`VariationalRNN`).
        heads_read_reward: the heads' context also holds ``r_t`` (the step's ``prev_reward``,
            the reward received on arriving at ``o_t``), as VRM's code's heads read
            ``concat(d^fim_t, d^klm_t, o_t, r_t)``; False: the two states only.
        dt_key: where the interval is read (irregular tasks), or None: the models ignore it.
        name: prefix of the keys it writes (``"<name>_context"``, ``"<name>_vrm_*"``).
        observation_key, prev_action_key, prev_reward_key: what it reads.

    Examples:
        >>> from tensordict import TensorDict
        >>> enc = VRMEncoder(2, 1, latent_size=2, rnn_size=3, layers=(4,), decoder_layers=(4,))
        >>> step = TensorDict({"observation": torch.zeros(2), "prev_action": torch.zeros(1),
        ...                    "prev_reward": torch.zeros(1), "is_init": torch.ones(1, dtype=torch.bool)}, [])
        >>> for key, spec in enc.make_tensordict_primer().primers.items(True, True):
        ...     _ = step.set(key, spec.zero())
        >>> out = enc(step)
        >>> out["actor_context"].shape, enc.out_features, len(enc.state_keys)
        (torch.Size([7]), 7, 4)
        >>> VRMEncoder(2, 1, rnn_size=3, heads_read_reward=False).out_features  # the states only
        6
    """

    def __init__(
        self,
        observation_size: int,
        action_size: int,
        *,
        latent_size: int = 64,
        rnn_size: int = 256,
        cell: str = "lstm",
        layers: Sequence[int] = (128,),
        decoder_layers: Sequence[int] = (128, 128),
        decode_from: str = "posterior",
        cell_reads_action: bool = True,
        separate_scale_nets: bool = False,
        heads_read_reward: bool = True,
        dt_key: NestedKey | None = None,
        name: str = "actor",
        observation_key: NestedKey = keys.OBSERVATION,
        prev_action_key: NestedKey = keys.PREV_ACTION,
        prev_reward_key: NestedKey = keys.PREV_REWARD,
    ):
        super().__init__()
        self.observation_size = _check_size(observation_size, "observation_size")
        self.action_size = _check_size(action_size, "action_size")
        sizes = dict(latent_size=latent_size, rnn_size=rnn_size, cell=cell, layers=layers,
                     decoder_layers=decoder_layers, use_dt=dt_key is not None, decode_from=decode_from,
                     cell_reads_action=cell_reads_action, separate_scale_nets=separate_scale_nets)  # fmt: skip
        self.first_impression = VariationalRNN(observation_size + 1, action_size, **sizes)
        self.keep_learning = VariationalRNN(observation_size + 1, action_size, **sizes)
        self.rnn_size = rnn_size
        self.heads_read_reward = bool(heads_read_reward)
        self.dt_key = dt_key
        self.name = name
        self.initial_state = "zero"  # what the replay buffer and the losses ask of an encoder
        self.observation_key = observation_key
        self.prev_action_key = prev_action_key
        self.prev_reward_key = prev_reward_key
        reads = [observation_key, prev_action_key, prev_reward_key, keys.IS_INIT]
        self.in_keys = reads + ([dt_key] if dt_key is not None else []) + self.state_keys
        self.out_keys = [self.context_key] + [("next", k) for k in self.state_keys]

    # ------------------------------------------------------------------ keys
    @property
    def models(self) -> tuple[VariationalRNN, VariationalRNN]:
        """``(first_impression, keep_learning)``."""
        return self.first_impression, self.keep_learning

    def _model_state_keys(self, model: str) -> list[str]:
        n = getattr(self, model).num_states
        return [f"{self.name}_vrm_{model}_{part}" for part in ("d", "c")[:n]]

    @property
    def state_keys(self) -> list[str]:
        """The acting state: each model's cell state (``d``, and the LSTM's memory ``c``)."""
        return [k for model in MODEL_NAMES for k in self._model_state_keys(model)]

    @property
    def context_key(self) -> str:
        """Where :meth:`head_context` (what the heads read besides the observation) is written:
        ``"<name>_context"``."""
        return f"{self.name}_{keys.CONTEXT}"

    @property
    def out_features(self) -> int:
        """Width of what the heads read besides the observation: ``2 * rnn_size``, ``+ 1`` for
        ``r_t`` with :attr:`heads_read_reward`."""
        return 2 * self.rnn_size + int(self.heads_read_reward)

    def head_context(self, states: Tensor, reward: Tensor) -> Tensor:
        """What the heads read besides the observation: ``concat(states, reward)`` with
        :attr:`heads_read_reward` (VRM's code: ``r_t``, the reward received on arriving at
        ``o_t``), else ``states``. ``states``: ``concat(d^fim_t, d^klm_t)``; ``reward``: the
        same leading shape, one feature. Acting (:meth:`forward`, ``prev_reward``) and the
        loss's training pass (``prev_reward`` at ``t``, and at ``t + 1`` for the target's step)
        both build the heads' input here.

        Examples:
            >>> enc = VRMEncoder(2, 1, rnn_size=3)
            >>> enc.head_context(torch.zeros(4, 6), torch.ones(4, 1))[:, -1].tolist()
            [1.0, 1.0, 1.0, 1.0]
            >>> VRMEncoder(2, 1, rnn_size=3, heads_read_reward=False).head_context(
            ...     torch.zeros(4, 6), torch.ones(4, 1)).shape
            torch.Size([4, 6])
        """
        if not self.heads_read_reward:
            return states
        return torch.cat([states, reward.to(states.dtype)], -1)

    @property
    def is_recurrent(self) -> bool:
        """True: acting carries both models' states."""
        return True

    def make_tensordict_primer(self):
        """The env primer of both models' states (zeros).

        Examples:
            >>> enc = VRMEncoder(2, 1, latent_size=2, rnn_size=3, layers=(4,), decoder_layers=(4,), cell="gru")
            >>> sorted(enc.make_tensordict_primer().primers.keys())
            ['actor_vrm_first_impression_d', 'actor_vrm_keep_learning_d']
        """
        from torchrl.envs import TensorDictPrimer

        specs = Composite({k: Unbounded(shape=(self.rnn_size,)) for k in self.state_keys})
        return TensorDictPrimer(specs, expand_specs=True)

    # ------------------------------------------------------------ the passes
    def model_inputs(self, td: TensorDictBase) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
        """``(x, prev_action, is_init, dt)`` of a tensordict: ``x = concat(o_t, r_t)``."""
        x = torch.cat([td.get(self.observation_key), td.get(self.prev_reward_key)], -1)
        dt = td.get(self.dt_key) if self.dt_key is not None else None
        return x, td.get(self.prev_action_key), td.get(keys.IS_INIT), dt

    def encode_model(self, model: str, batch: TensorDictBase, *, burn_in: int = 0) -> VRNNOutput:
        """One model's pass over a ``[B, T]`` window, after ``burn_in`` steps that only warm its
        state (no gradient); the output covers the remaining ``T - burn_in`` steps.

        Raises:
            ValueError: ``model`` not one of :data:`MODEL_NAMES`.
        """
        if model not in MODEL_NAMES:
            raise ValueError(f"model={model!r} is not one of VRM's models {MODEL_NAMES}")
        net = getattr(self, model)
        x, action, is_init, dt = self.model_inputs(batch)
        state = None
        if burn_in:
            with torch.no_grad():
                warm = net.scan(x[:, :burn_in], action[:, :burn_in], is_init[:, :burn_in],
                                None if dt is None else dt[:, :burn_in])  # fmt: skip
            state = warm.final_state
        x, action, is_init = x[:, burn_in:], action[:, burn_in:], is_init[:, burn_in:]
        return net.scan(x, action, is_init, None if dt is None else dt[:, burn_in:], state)

    # ---------------------------------------------------------------- acting
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """One acting step of both models (any leading batch shape; no gradient)."""
        fix = "Append agent.primers (the encoder's make_tensordict_primer()) to the env."
        require_key(tensordict, self.prev_action_key, "The env must write prev_action.")
        require_key(tensordict, self.prev_reward_key, "The env must write prev_reward.")
        require_key(tensordict, keys.IS_INIT, "Append torchrl.envs.InitTracker() to the env.")
        if self.dt_key is not None:
            require_key(tensordict, self.dt_key, "The env must write the interval (an irregular task).")
        x, action, is_init, dt = self.model_inputs(tensordict)
        lead = x.shape[:-1]
        sample = exploration_type() is not None
        outs = []
        with torch.no_grad():
            for model in MODEL_NAMES:
                state = tuple(_flat(require_key(tensordict, k, fix)) for k in self._model_state_keys(model))
                new = getattr(self, model).step(
                    _flat(x), _flat(action), state, is_init=_flat(is_init), dt=_flat(dt), sample=sample
                )
                for key, value in zip(self._model_state_keys(model), new):
                    tensordict.set(("next", key), value.reshape(*lead, -1))
                outs.append(new[0])
        states = torch.cat(outs, -1).reshape(*lead, -1)
        reward = x[..., self.observation_size :]  # prev_reward: r_t, received on arriving at o_t
        tensordict.set(self.context_key, self.head_context(states, reward))
        return tensordict
