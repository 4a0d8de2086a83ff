"""``RewardTermsSum``: the reward composed in one place, from the terms the transforms write.

The env's own reward is the information gain (the newly known area, m^2). Shaping transforms
do not touch it: each writes its own term as an observation key (the APF reward's ``R_e`` as
``apf_reward``, the frontier field's progress as ``frontier_progress``) and declares it with
its weight (their ``reward_terms``). One ``RewardTermsSum`` after them computes::

    reward = reward + w_1 * term_1 + w_2 * term_2 + ...

in the order of its ``terms``, each product and sum in the reward's dtype.
:func:`explore.pipeline.make_env` puts one at the end of its transforms with every enabled
term.

Like TorchRL's ``RewardScaling``, it reads and writes the step's keys: ``next_tensordict``'s in
an env, the root of a bare tensordict in ``forward`` (a replay buffer's transitions: pass
``("next", ...)`` keys).
"""

from collections.abc import Mapping

from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, TensorSpec
from torchrl.envs import Transform


class RewardTermsSum(Transform):
    """``reward += sum_k weight_k * term_k`` (see the module docstring).

    Args:
        terms: ``{term_key: weight}``, added in this order; each term a ``[*B, 1]`` tensor.
        reward_key: the reward the terms are added to.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from explore.transforms import RewardTermsSum
        >>> td = TensorDict(
        ...     reward=torch.tensor([[1.0]]),
        ...     apf_reward=torch.tensor([[0.5]]),
        ...     frontier_progress=torch.tensor([[-0.25]]),
        ...     batch_size=[1],
        ... )
        >>> total = RewardTermsSum({"frontier_progress": 2.0, "apf_reward": 1.0})
        >>> total
        RewardTermsSum(terms={'frontier_progress': 2.0, 'apf_reward': 1.0}, reward_key='reward')
        >>> total(td)["reward"]
        tensor([[1.]])
    """

    def __init__(self, terms: Mapping[NestedKey, float], reward_key: NestedKey = "reward") -> None:
        if not terms:
            raise ValueError("RewardTermsSum needs at least one term")
        self.terms = dict(terms)
        super().__init__(in_keys=[reward_key, *self.terms], out_keys=[reward_key])

    def __repr__(self) -> str:
        return f"{type(self).__name__}(terms={self.terms!r}, reward_key={self.out_keys[0]!r})"

    def _call(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Add the terms to the reward of ``tensordict`` (the step's keys)."""
        reward_key = self.out_keys[0]
        reward = tensordict.get(reward_key, None)
        if reward is None:
            raise KeyError(f"{type(self).__name__}: reward key {reward_key!r} not found")
        for key, weight in self.terms.items():
            term = tensordict.get(key, None)
            if term is None:
                raise KeyError(f"{type(self).__name__}: reward term {key!r} not found")
            if term.shape != reward.shape:
                raise ValueError(
                    f"{type(self).__name__}: term {key!r} has shape {tuple(term.shape)}, the "
                    f"reward {tuple(reward.shape)}"
                )
            reward = reward + weight * term.to(reward.dtype)
        tensordict.set(reward_key, reward)
        return tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The sum on a bare tensordict: its keys are the step's."""
        return self._call(tensordict)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return tensordict_reset  # a reset has no reward

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """Unchanged; the terms must be observations of the env."""
        keys = set(observation_spec.keys(True))
        missing = [key for key in self.terms if key not in keys]
        if missing:
            raise KeyError(f"{type(self).__name__}: the env has no term {missing}")
        return observation_spec

    def transform_reward_spec(self, reward_spec: TensorSpec) -> TensorSpec:
        """Unchanged: a sum of real terms is a real reward (the reward spec is unbounded)."""
        return reward_spec
