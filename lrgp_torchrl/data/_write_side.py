"""What the write-side replay-buffer transforms (:class:`~lrgp_torchrl.data.HERTransform`,
:class:`~lrgp_torchrl.data.HighLevelTransitionsTransform`) share.

``ReplayBuffer.extend`` (torchrl 0.15) calls ``transform.inv(data)`` and writes whatever comes back,
so its batch size may change; a ``None`` result writes nothing (as ``MultiStepTransform`` does).
Sampling goes through ``forward``, the identity here. Neither transform means anything on an env."""
from __future__ import annotations

from tensordict import TensorDictBase
from torchrl.envs.transforms import Transform


class WriteSideTransform(Transform):
    """A replay-buffer transform whose :meth:`_write` turns what ``extend`` receives into the
    ``[M]`` rows to write; no rows (``M == 0``) writes nothing."""

    def __init__(self):
        super().__init__(in_keys=[], out_keys=[])

    def _write(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase | None:
        if self.parent is not None:
            raise self._not_for_envs()
        out = self._write(tensordict)
        return out if out.batch_size[0] else None

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise self._not_for_envs()

    def _not_for_envs(self) -> RuntimeError:
        return RuntimeError(f"{type(self).__name__} is a replay-buffer transform; it cannot be appended to an env")
