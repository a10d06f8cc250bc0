"""Hindsight Experience Replay (HER; thesis Section 2.3.2, Algorithm 2.4), relabelling at write time.

For every transition ``(s_t, a_t, r_t, s'_t, g)`` of a finished episode of length T, HER adds a
*hindsight transition* whose goal is the achieved goal of the next state of a transition of the
same episode, ``g'_t = sgm(s'_f)``, and whose reward is recomputed as if that goal had been
asked for. Strategies (the names of Andrychowicz et al. and of Stable-Baselines3):
``"future"`` (``f`` uniform in ``[t, T-1]``: Algorithm 2.4, the thesis's choice), ``"final"``
(``f = T-1``) and ``"episode"`` (``f`` uniform in ``[0, T-1]``). For a relabelled transition,
``next.reward`` is 0 if ``goal_achieved(next.achieved_goal, g')`` else -1 (the sparse -1/0
reward of our envs), ``next.terminated`` is that same ``achieved`` (reaching the goal ends the
task; the author's code, like SB3, kept the original done flag, and then with gamma = 1 nothing
pins a critic's value at a relabelled goal), ``next.done = terminated | truncated``, and a time
limit (``truncated``) is kept as it was: a timeout is not a terminal state.

Relabelling happens when an episode is *written*, not when a batch is sampled:

- an episode is complete when it is written, so every "future" goal exists and is known to be
  of the same episode, with no per-sample search of episode boundaries in a flat storage;
- what the buffer holds are plain transitions, which any stock TorchRL loss (DQNLoss, SACLoss,
  ...) and any stock sampler read as they are;
- the price is memory: the buffer holds ``(1 + n_relabel)`` rows per environment step, and the
  relabelled goals are drawn once per transition rather than afresh at every sample.

Three layers, each built on the previous one:

- :func:`her_relabel`: a pure, vectorised function from padded episodes ``[E, L]`` to the
  originals plus ``n_relabel`` relabelled copies of each valid transition (``[M]``);
- :class:`HindsightExperienceReplay`: assembles the episodes of B parallel envs from a stream
  of steps or collector rollouts (never mixing envs), and relabels each one when it ends;
- :class:`HERTransform`: the same as a write-side replay-buffer transform, so that
  ``ReplayBuffer(storage=LazyTensorStorage(N), transform=HERTransform(...))`` fed with stock
  :class:`~torchrl.collectors.Collector` batches writes originals + relabelled transitions.

Relation to ``torchrl.data.HERReplayBuffer`` (read in the installed torchrl 0.15 source,
``torchrl/data/replay_buffers/her.py``): it relabels at *sample* time a fraction ``her_ratio``
of each batch; it sets the goal (root and ``next``) and the reward from ``reward_fn`` but leaves
``terminated``/``done`` as stored; its goals come from ``achieved_goal_key``, by default the root
(pre-step) ``"achieved_goal"`` of the chosen transition, not the next state's (so "future" with
``f = t`` gives the goal the transition started from); and it finds episodes only from the
done flags of a 1-D storage in write order (it raises for ``ndim != 1`` and does not read
trajectory ids), so when the flattened batches of parallel envs are written, an unfinished
episode of one env is contiguous with rows of the other envs and its "episode" range runs
across them. (Checked by running it: with two interleaved envs, goals of env 0's transitions
are drawn from env 1's rows.)

Stable-Baselines3's ``HerReplayBuffer`` (``stable_baselines3/her/her_replay_buffer.py``),
whose semantics users expect: strategies future/final/episode, "future" inclusive of the
current transition (``randint(t, T)``), goals from ``next_observations["achieved_goal"]``,
``n_sampled_goal`` virtual transitions per real one (at sample time: a fraction
``1 - 1 / (n_sampled_goal + 1)`` of each batch, from complete episodes only), episodes stored
per env (a ``[buffer_size, n_envs]`` layout), and timeouts handled (``handle_timeout_termination``: a
time-limit ``done`` does not stop bootstrapping); it keeps a relabelled transition's original
done flag, where we recompute ``terminated``.
"""
from __future__ import annotations

from typing import Callable, Mapping

import torch
from tensordict import TensorDict, TensorDictBase

from ._write_side import WriteSideTransform
from ..choices import HER_STRATEGIES

__all__ = ["her_relabel", "HindsightExperienceReplay", "HERTransform", "HER_STRATEGIES"]

#: goal-selection strategies (Andrychowicz et al. 2017; SB3's names)

GoalAchieved = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def _check_strategy(strategy: str, n_relabel: int) -> None:
    if strategy not in HER_STRATEGIES:
        raise ValueError(f"unknown HER strategy {strategy!r}; choose one of {list(HER_STRATEGIES)}")
    if not isinstance(n_relabel, int) or isinstance(n_relabel, bool) or n_relabel < 0:
        raise ValueError(f"n_relabel must be a non-negative integer, got {n_relabel!r}")


def her_relabel(
    episodes: TensorDictBase,
    lengths: torch.Tensor,
    goal_achieved: GoalAchieved,
    strategy: str = "future",
    n_relabel: int = 1,
    generator: torch.Generator | None = None,
) -> TensorDictBase:
    """Originals plus hindsight transitions of padded episodes (thesis Algorithm 2.4).

    Args:
        episodes: ``[E, L]``, one episode per row, row ``e`` valid for ``t < lengths[e]``; needs
            ``desired_goal`` and ``("next", "achieved_goal")``; every other entry is carried along.
        lengths: ``[E]`` integer episode lengths in ``[0, L]``.
        goal_achieved: vectorised ``(achieved_goal [..., G], desired_goal [..., G]) -> bool [...]``
            (e.g. ``env.goal_achieved``).
        strategy: ``"future"`` (f uniform in ``[t, T-1]``), ``"final"`` (f = T-1) or
            ``"episode"`` (f uniform in ``[0, T-1]``).
        n_relabel: hindsight copies per transition (the HER ratio; 0 gives the originals only).
        generator: random source of the goal indices (default: torch's global one).

    Returns:
        ``[M]`` with ``M = (1 + n_relabel) * lengths.sum()``: the valid originals (row-major:
        episode, then step) unchanged, then ``n_relabel`` blocks of relabelled copies in the same
        order; the new goal is ``next.achieved_goal`` at step f of the same episode and replaces
        ``desired_goal`` at the root and under ``next``; ``next.reward`` (0 achieved / -1),
        ``next.terminated`` (achieved) and ``next.done`` (terminated | truncated) are recomputed.
        A bool entry ``relabelled`` [M] tells the copies from the originals.
    """
    if not isinstance(episodes, TensorDictBase):
        raise TypeError(f"her_relabel: episodes must be a TensorDict, got {type(episodes).__name__}")
    if episodes.batch_dims != 2:
        raise ValueError(f"her_relabel: episodes must have batch size [E, L], got {list(episodes.batch_size)}")
    _check_strategy(strategy, n_relabel)
    E, L = episodes.batch_size
    device = episodes.device
    lengths = torch.as_tensor(lengths)
    if lengths.shape != (E,) or lengths.is_floating_point() or lengths.dtype == torch.bool:
        raise ValueError(f"her_relabel: lengths must be an integer tensor of shape [{E}], got "
                         f"{lengths.dtype} {list(lengths.shape)}")
    lengths = lengths.to(device=device, dtype=torch.long)
    if ((lengths < 0) | (lengths > L)).any():
        raise ValueError(f"her_relabel: lengths must lie in [0, {L}], got {lengths.tolist()}")
    for key in ("desired_goal", ("next", "achieved_goal")):
        if key not in episodes.keys(include_nested=True):
            raise KeyError(f"her_relabel: episodes have no entry {key!r}")

    # valid (episode, step) pairs, row-major like a boolean mask
    steps = torch.arange(L, device=device)
    ep, t = (steps < lengths.unsqueeze(-1)).nonzero(as_tuple=True)
    n = ep.numel()
    originals = episodes[ep, t]
    originals.set("relabelled", torch.zeros(n, dtype=torch.bool, device=device))
    if n_relabel == 0:
        return originals

    # n_relabel draws per transition, vectorised (block k = copy k)
    ep_r, t_r = ep.repeat(n_relabel), t.repeat(n_relabel)
    length = lengths[ep_r]
    if strategy == "final":
        f = length - 1
    else:
        u = torch.rand(ep_r.shape, generator=generator, dtype=torch.float64,
                       device=generator.device if generator is not None else device).to(device)
        low = t_r if strategy == "future" else torch.zeros_like(t_r)
        f = torch.minimum(low + (u * (length - low)).long(), length - 1)
    new_goal = episodes.get(("next", "achieved_goal"))[ep_r, f]

    copies = episodes[ep_r, t_r]
    m = ep_r.numel()  # (TensorDict.numel() is 1 for an empty batch)
    copies.set("desired_goal", new_goal.to(copies.get("desired_goal").dtype))
    copies.set(("next", "desired_goal"), new_goal.to(copies.get("desired_goal").dtype))
    if m:
        achieved = goal_achieved(copies.get(("next", "achieved_goal")), new_goal)
        achieved = torch.as_tensor(achieved, device=device)
        if achieved.numel() != m or (achieved.ndim > 1 and achieved.shape[0] != m):
            raise ValueError(f"her_relabel: goal_achieved returned shape {list(achieved.shape)} for {m} goals; "
                             f"expected [{m}] (achieved_goal {list(new_goal.shape)})")
        achieved = achieved.reshape(m).to(torch.bool)
    else:  # a user's goal_achieved need not handle empty inputs
        achieved = torch.zeros(0, dtype=torch.bool, device=device)

    def _like(key, value, dtype):
        old = copies.get(key, None)
        shape = old.shape if old is not None and old.numel() == m else (m, 1)
        return value.reshape(shape).to(old.dtype if old is not None else dtype)

    reward = torch.where(achieved, 0.0, -1.0)
    copies.set(("next", "reward"), _like(("next", "reward"), reward, torch.float32))
    terminated = _like(("next", "terminated"), achieved, torch.bool)
    copies.set(("next", "terminated"), terminated)
    truncated = copies.get(("next", "truncated"), None)
    done = terminated.bool() | truncated.reshape(terminated.shape).bool() if truncated is not None else terminated.bool()
    copies.set(("next", "done"), _like(("next", "done"), done, torch.bool))
    copies.set("relabelled", torch.ones(m, dtype=torch.bool, device=device))
    return torch.cat([originals, copies], 0)


class HindsightExperienceReplay:
    """Assembles the episodes of B parallel envs from a stream of steps and relabels each finished
    one with :func:`her_relabel` (thesis Algorithm 2.4: "do an episode and store, then create and
    insert HER transitions").

    Args:
        goal_achieved: the env's vectorised ``goal_achieved(achieved_goal, desired_goal)``.
        batch_size: the env's batch size: ``B`` / ``(B,)`` for B parallel envs, ``()`` for one.
        max_episode_steps: the longest episode (the env's time limit); sizes the pending buffer.
        strategy, n_relabel: as for :func:`her_relabel`.
        generator: random source of the goal indices; default: a new one seeded from torch's
            global generator (so ``torch.manual_seed`` makes runs repeatable).
        device: where the pending episodes live.

    Pending episodes are a padded buffer ``[B, max_episode_steps, ...]`` (allocated from the
    first step) with ``lengths`` ``[B]``; episodes of different envs never mix.
    """

    @property
    def lengths(self) -> torch.Tensor:
        """``[B]``: the length of each env's pending episode (staged ticks of :meth:`add_step` included)."""
        self._flush()
        return self._lengths

    def __init__(self, goal_achieved: GoalAchieved, batch_size, max_episode_steps: int,
                 strategy: str = "future", n_relabel: int = 1,
                 generator: torch.Generator | None = None, device="cpu"):
        if not callable(goal_achieved):
            raise TypeError(f"goal_achieved must be callable, got {type(goal_achieved).__name__}")
        if isinstance(batch_size, int) and not isinstance(batch_size, bool):
            batch_size = (batch_size,)
        batch_size = torch.Size(batch_size)
        if len(batch_size) > 1 or (len(batch_size) == 1 and batch_size[0] < 1):
            raise ValueError(f"batch_size must be a positive int, (B,) or (), got {tuple(batch_size)}")
        if not isinstance(max_episode_steps, int) or isinstance(max_episode_steps, bool) or max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be a positive integer, got {max_episode_steps!r}")
        _check_strategy(strategy, n_relabel)
        self.goal_achieved = goal_achieved
        self.batch_size = batch_size
        self.max_episode_steps = max_episode_steps
        self.strategy, self.n_relabel = strategy, n_relabel
        self.device = torch.device(device)
        if generator is None:
            generator = torch.Generator(device=self.device)
            generator.manual_seed(int(torch.randint(2**62, ()).item()))
        self.generator = generator
        self._n_envs = batch_size[0] if len(batch_size) else 1
        self._lengths = torch.zeros(self._n_envs, dtype=torch.long, device=self.device)
        #: a Python int >= every pending length, staged ticks included (what spares _write_one a host
        #: read per step: it reads the lengths only once this bound reaches max_episode_steps)
        self._longest = 0
        #: ticks of add_step not yet written into the packed episodes, each (its leaves in column
        #: order, its valid flags): see add_step
        self._staged: list[tuple[list, torch.Tensor]] = []
        self._env_rows = torch.arange(self._n_envs, device=self.device)
        # packed [B, L + 1, F], allocated from the first step: slots 0..L-1 hold an episode's
        # steps, slot L is a spare that a step of an env that did not act may land in (_write_one)
        self._episodes: torch.Tensor | None = None
        self._keys: set | None = None

    # --- writing ---------------------------------------------------------------------------------
    def add(self, step: TensorDictBase, episode_end: torch.Tensor | None = None,
            valid: torch.Tensor | None = None) -> TensorDictBase:
        """Append one step (``[*batch_size]``) or a rollout (``[*batch_size, T]``) to the pending
        episodes; return the originals + relabelled transitions (``[M]``, maybe ``M == 0``) of
        the episodes that end in it (where ``episode_end``, default ``step["next", "done"]``).

        ``valid`` (one step only, ``[*batch_size]``): envs whose entry is False did not act this
        step (e.g. a hierarchical episode that ended on a proposal): their step is not appended,
        but their episode still ends where ``episode_end`` says so."""
        if not isinstance(step, TensorDictBase):
            raise TypeError(f"HindsightExperienceReplay.add: step must be a TensorDict, got {type(step).__name__}")
        bs, nb = tuple(self.batch_size), len(self.batch_size)
        if tuple(step.batch_size[:nb]) != bs or step.batch_dims not in (nb, nb + 1):
            raise ValueError(f"HindsightExperienceReplay.add: step has batch size {list(step.batch_size)}; expected "
                             f"{list(bs)} (one step) or {list(bs) + ['T']} (a rollout) for batch_size {list(bs)}")
        if episode_end is None:
            episode_end = step.get(("next", "done"), None)
            if episode_end is None:
                raise KeyError("HindsightExperienceReplay.add: step has no ('next', 'done') entry; pass episode_end")
        episode_end = torch.as_tensor(episode_end)
        if tuple(episode_end.shape) not in (tuple(step.batch_size), (*step.batch_size, 1)):
            raise ValueError(f"HindsightExperienceReplay.add: episode_end has shape {list(episode_end.shape)}, "
                             f"expected {list(step.batch_size)} (or with a trailing 1)")
        end = episode_end.reshape(step.batch_size).to(device=self.device, dtype=torch.bool)
        if step.device != self.device:
            step = step.to(self.device)
        if valid is not None:
            if step.batch_dims != nb:
                raise ValueError("HindsightExperienceReplay.add: valid is supported for one step, not a rollout")
            valid = torch.as_tensor(valid, device=self.device, dtype=torch.bool).reshape(step.batch_size)
        else:
            valid = torch.ones(step.batch_size, dtype=torch.bool, device=self.device)
        self._flush()  # ticks staged by add_step come first
        if step.batch_dims == nb == 1:  # one step of B envs: the collector's hot path
            self._check_layout(step)
            return self._write_one(self._pack(step), end, valid)
        if step.batch_dims == nb:  # one step -> a rollout of length 1
            step, end, valid = step.unsqueeze(-1), end.unsqueeze(-1), valid.unsqueeze(-1)
        if nb == 0:  # one env -> B = 1
            step, end, valid = step.unsqueeze(0), end.unsqueeze(0), valid.unsqueeze(0)
        return self._write(step, end, valid)

    def add_step(self, leaves: Mapping, episode_end: torch.Tensor, valid: torch.Tensor,
                 any_end: bool | None = None) -> TensorDictBase:
        """:meth:`add` for one step of B envs (``batch_size (B,)``) given as its leaves: a mapping
        from the keys of the step TensorDict that :meth:`add` would take (nested ones as tuples,
        ``("next", "reward")``) to ``[B, ...]`` tensors, with ``episode_end`` and ``valid`` as
        ``[B]`` bool tensors on this device. The same result as :meth:`add`, without building a
        TensorDict and checking it each step (the hierarchical collector's append, every tick:
        at B = 1 that construction and those checks cost more than the append itself).
        ``any_end``: whether ``episode_end`` has a True entry, where the caller knows (spares a
        host read of it); None: read it.

        A tick in which no episode ends is *staged*: its tensors are kept as they are, not copied,
        and written into the pending episodes with the other staged ticks, one stack per leaf, at
        the next tick in which an episode ends (or when the episodes could outgrow
        ``max_episode_steps``, or anything reads them). At B = 1 that is once per episode instead
        of a cat, a cast and an indexed write every tick (docs/speed.md, "HER's ticks staged").
        So, as with the steps ``EnvBase.rollout`` keeps until it stacks them, the tensors passed in
        must not be modified in place afterwards."""
        if len(self.batch_size) != 1:
            raise ValueError("HindsightExperienceReplay.add_step: for batched envs (batch_size (B,)); use add")
        B = self._n_envs
        for name, flags in (("episode_end", episode_end), ("valid", valid)):
            if not isinstance(flags, torch.Tensor) or flags.shape != (B,) or flags.dtype != torch.bool:
                raise ValueError(f"HindsightExperienceReplay.add_step: {name} must be a [{B}] bool tensor, got "
                                 f"{tuple(flags.shape) if isinstance(flags, torch.Tensor) else type(flags).__name__}"
                                 f"{'' if not isinstance(flags, torch.Tensor) else ' ' + str(flags.dtype)}")
        if self._episodes is None:  # the first step sets the layout, through add's checks
            step = TensorDict(dict(leaves), batch_size=[B], device=self.device)
            return self.add(step, episode_end=episode_end, valid=valid)
        if leaves.keys() != self._keys:
            self._check_keys(set(leaves.keys()))
        values = [leaves[key] for key in self._layout_keys]
        if [v.shape for v in values] != self._step_shapes:  # one comparison; the loop only to name the entry
            for (key, shape, *_), value in zip(self._packing, values):
                if value.shape != (B, *shape):
                    raise ValueError(f"HindsightExperienceReplay.add_step: {key!r} has shape {list(value.shape)}, "
                                     f"expected {[B, *shape]}")
        if any_end is None:
            any_end = bool(episode_end.any())
        if not any_end and self._longest < self.max_episode_steps:
            self._staged.append((values, valid))
            self._longest += 1
            return self._empty()
        self._flush()
        parts = [v if flat else v.reshape(B, -1) for v, flat in zip(values, self._step_flat)]
        return self._write_one(self._cat_blocks(parts), episode_end, valid, any_end)

    def _cat_blocks(self, parts: list) -> torch.Tensor:
        """The packed float64 rows of the leaves ``parts`` (``[..., n]`` each, in column order)."""
        # one cat per dtype, then one cast each: a cat that casts as it goes (into a float64 out=)
        # takes twice as long at B = 1 (33 against 16 us here, for the 11 leaves of a tick)
        blocks = [(parts[a] if b - a == 1 else torch.cat(parts[a:b], -1)).to(torch.float64) for a, b in self._blocks]
        return blocks[0] if len(blocks) == 1 else torch.cat(blocks, -1)

    def _flush(self) -> None:
        """Write the staged ticks of :meth:`add_step` into the pending episodes: one stack per leaf
        and one indexed write of the steps that are valid, each at its episode's next free slot."""
        staged = self._staged
        if not staged:
            return
        self._staged = []
        B, k = self._n_envs, len(staged)
        parts = [torch.stack(leaf, 1).reshape(B, k, -1) for leaf in zip(*(values for values, _ in staged))]
        packed = self._cat_blocks(parts)  # [B, k, F]
        valid = torch.stack([v for _, v in staged], 1)  # [B, k]
        steps = valid.long().cumsum(1)
        # (the staging bound _longest kept every slot below max_episode_steps)
        self._episodes[self._env_rows.unsqueeze(1).expand(B, k)[valid],
                       (self._lengths.unsqueeze(1) + steps - 1)[valid]] = packed[valid]
        self._lengths = self._lengths + steps[:, -1]

    # Pending episodes are one packed float64 tensor [B, L + 1, F] (every leaf flattened side by
    # side; exact for the floats, ints and bools of a transition): writing a step is then a single
    # indexing op instead of one per TensorDict leaf, which dominated the per-step cost.
    def _set_layout(self, step: TensorDictBase):
        entries = [(key, step.get(key).shape[step.batch_dims:], step.get(key).dtype)
                   for key in sorted(step.keys(include_nested=True, leaves_only=True), key=str)]
        # columns grouped by dtype (in the order the dtypes first appear), so that add_step packs a
        # step with one cat and one cast per dtype
        first = {}
        for i, (_, _, dtype) in enumerate(entries):
            first.setdefault(dtype, i)
        order = sorted(range(len(entries)), key=lambda i: first[entries[i][2]])  # stable: key order within a dtype
        offsets, offset = {}, 0
        for i in order:
            offsets[i] = offset
            offset += entries[i][1].numel()
        #: (key, shape, dtype, column offset, width) per leaf, in key order (what _unpack writes)
        self._layout = [(k, shape, d, offsets[i], shape.numel()) for i, (k, shape, d) in enumerate(entries)]
        self._width = offset
        self._keys = {k for k, *_ in self._layout}
        #: the leaves in column order (what _pack and add_step concatenate), and each dtype's run in it
        self._packing = [self._layout[i] for i in order]
        dtypes = [d for _, _, d, _, _ in self._packing]
        starts = [j for j in range(len(dtypes)) if j == 0 or dtypes[j] != dtypes[j - 1]]
        self._blocks = list(zip(starts, starts[1:] + [len(dtypes)]))
        # add_step's view of the layout: the keys in column order, a step's shapes, which leaves are [B, n] already
        self._layout_keys = [k for k, *_ in self._packing]
        self._step_shapes = [torch.Size([self._n_envs, *shape]) for _, shape, *_ in self._packing]
        self._step_flat = [len(shape) == 1 for _, shape, *_ in self._packing]

    def _pack(self, step: TensorDictBase) -> torch.Tensor:
        lead = step.batch_size
        out = torch.empty(*lead, self._width, dtype=torch.float64, device=self.device)
        # cat casts every leaf (bool, int, float) into the float64 output: no per-leaf .to()
        return torch.cat([step.get(k).reshape(*lead, n) for k, _, _, _, n in self._packing], -1, out=out)

    def _unpack(self, packed: torch.Tensor) -> TensorDictBase:
        lead = packed.shape[:-1]
        td = TensorDict({}, batch_size=lead, device=self.device)
        for k, shape, dtype, off, n in self._layout:
            td.set(k, packed[..., off:off + n].reshape(*lead, *shape).to(dtype))
        return td

    def _check_layout(self, step: TensorDictBase):
        """Allocate the pending buffer from the first step; later steps must have the same entries."""
        if self._episodes is None:
            self._set_layout(step)
            self._episodes = torch.zeros(step.batch_size[0], self.max_episode_steps + 1, self._width,
                                         dtype=torch.float64, device=self.device)
            return
        self._check_keys(set(step.keys(include_nested=True, leaves_only=True)))

    def _check_keys(self, keys: set):
        """A step's entries must be those of the first step (the pending episodes' layout)."""
        if keys != self._keys:
            raise ValueError(f"HindsightExperienceReplay: the step's entries changed: "
                             f"missing {sorted(map(str, self._keys - keys))}, new {sorted(map(str, keys - self._keys))}")

    def _write(self, step: TensorDictBase, end: torch.Tensor, valid: torch.Tensor) -> TensorDictBase:
        B, T = step.batch_size
        L = self.max_episode_steps
        self._check_layout(step)
        packed = self._pack(step)  # [B, T, F]
        if T == 1:
            return self._write_one(packed[:, 0], end[:, 0], valid[:, 0])
        t = torch.arange(T, device=self.device).expand(B, T)
        # position of each step in its episode: steps before the first end continue the pending
        # episode (which starts at -lengths), later ones start after the previous end
        prev_end = torch.zeros_like(end)
        prev_end[:, 1:] = end[:, :-1]
        start = torch.where(prev_end, t, -self._lengths.unsqueeze(-1)).cummax(dim=1).values
        pos = t - start
        if (pos >= L).any():
            b = int((pos >= L).any(1).nonzero()[0])
            raise ValueError(f"HindsightExperienceReplay: env {b}'s episode is longer than max_episode_steps={L} "
                             f"(no episode end within {L} steps); raise max_episode_steps to the env's time limit")
        # steps whose episode ends in this chunk -> finished episodes [E, L]; the rest stays pending
        ends_before = end.long().cumsum(1) - end.long()
        n_ends = end.sum(1)
        finished = ends_before < n_ends.unsqueeze(-1)
        env = torch.arange(B, device=self.device)
        pending = ~finished & valid
        any_end = bool(n_ends.any())
        if any_end:
            first_episode = n_ends.cumsum(0) - n_ends
            episode = first_episode.unsqueeze(-1) + ends_before
            # each finished episode starts from a copy of its env's pending row (the prefix written
            # by earlier adds, for the first one ending in this chunk); this chunk's steps go on top
            done_episodes = self._episodes[env.repeat_interleave(n_ends), :L]
            write = finished & valid
            done_episodes[episode[write], pos[write]] = packed[write]
            done_lengths = pos[end] + valid[end].long()  # row-major order of `end` = episode order
        self._episodes[env.unsqueeze(-1).expand(B, T)[pending], pos[pending]] = packed[pending]
        self._lengths = torch.where(n_ends > 0, 0, self._lengths) + pending.sum(1)
        self._longest = L  # (checked above: no episode is longer)
        if not any_end:
            return self._empty()
        return her_relabel(self._unpack(done_episodes), done_lengths, self.goal_achieved, self.strategy,
                           self.n_relabel, self.generator)

    def _write_one(self, packed: torch.Tensor, end: torch.Tensor, valid: torch.Tensor,
                   any_end: bool | None = None) -> TensorDictBase:
        """The one-step case (a collector tick) without boolean indexing: one indexed write to
        append, and the episode expansion only when some episode ends.

        Every env's step is written at its episode's next free slot, whether it is ``valid`` or
        not: an invalid step's row lands where that env's next valid step will be written (or in
        the spare slot L of a full episode) and is never read, since only the first ``lengths``
        steps of an episode are. That makes the append one write, not a read, a select and a
        write (at B = 1 each of those costs as much as the copy itself)."""
        L = self.max_episode_steps
        self._episodes[self._env_rows, self._lengths] = packed
        lengths = self._lengths + valid  # long + bool: the valid envs' episodes grow by one step
        if self._longest < L:  # no episode can be longer than L yet: no read of the lengths
            self._longest += 1
        else:
            self._longest = int(lengths.max())
            if self._longest > L:
                b = int((lengths > L).nonzero()[0])
                raise ValueError(f"HindsightExperienceReplay: env {b}'s episode is longer than max_episode_steps={L} "
                                 f"(no episode end within {L} steps); raise max_episode_steps to the env's time limit")
        self._lengths = lengths
        if not (bool(end.any()) if any_end is None else any_end):
            return self._empty()
        done_lengths = self._lengths[end]
        done_episodes = self._episodes[end, :L]
        self._lengths = torch.where(end, 0, self._lengths)
        # a tight bound again (one host read per tick in which an episode ends): at B = 1 it lets
        # add_step stage the next episode's ticks from its first
        self._longest = int(self._lengths.max())
        return her_relabel(self._unpack(done_episodes), done_lengths, self.goal_achieved, self.strategy,
                           self.n_relabel, self.generator)

    def _empty(self) -> TensorDictBase:
        """The empty result (the output's entries, batch size [0]); one shared, locked instance
        (returned on most steps: a clone per step cost a quarter of a step's time)."""
        if getattr(self, "_empty_td", None) is None:
            none = torch.zeros(0, dtype=torch.long, device=self.device)
            no_episodes = self._unpack(self._episodes[:0, :self.max_episode_steps])
            self._empty_td = her_relabel(no_episodes, none, self.goal_achieved, self.strategy, self.n_relabel,
                                         self.generator).lock_()
        return self._empty_td

    # --- checkpoints -----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Pending episodes, their lengths and the generator state (plain tensors and dicts, so
        ``torch.load(weights_only=True)`` reads it)."""
        self._flush()
        return {
            "episodes": (None if self._episodes is None  # the steps' slots, not the spare one
                         else self._unpack(self._episodes[:, :self.max_episode_steps]).to_dict()),
            "lengths": self._lengths.clone(),
            "generator": self.generator.get_state(),
            "max_episode_steps": self.max_episode_steps,
        }

    def load_state_dict(self, state_dict: dict) -> None:
        lengths = torch.as_tensor(state_dict["lengths"], device=self.device, dtype=torch.long)
        if lengths.shape != (self._n_envs,):
            raise ValueError(f"load_state_dict: lengths of shape {list(lengths.shape)} for {self._n_envs} envs")
        if state_dict.get("max_episode_steps", self.max_episode_steps) != self.max_episode_steps:
            raise ValueError(f"load_state_dict: saved with max_episode_steps={state_dict['max_episode_steps']}, "
                             f"this one has {self.max_episode_steps}")
        episodes = state_dict["episodes"]
        self._empty_td, self._staged = None, []
        if episodes is None:
            self._episodes, self._keys = None, None
        else:
            td = TensorDict(episodes, batch_size=[self._n_envs, self.max_episode_steps], device=self.device)
            self._set_layout(td)
            packed = self._pack(td)
            self._episodes = torch.cat([packed, torch.zeros_like(packed[:, :1])], 1)  # and the spare slot
        self._lengths = lengths.clone()
        self._longest = self.max_episode_steps
        self.generator.set_state(state_dict["generator"])

    def drop_pending(self) -> None:
        """Forget the pending (unfinished) episodes, keeping the generator: for envs that restart
        their episodes, e.g. a run resumed on an env whose state was not saved
        (``GoalEnv.restores_episodes`` False)."""
        self._episodes, self._keys, self._empty_td, self._staged = None, None, None, []
        self._lengths = torch.zeros_like(self._lengths)
        self._longest = 0


class HERTransform(WriteSideTransform):
    """HER as a write-side replay-buffer transform (docs/design.md: "ReplayBuffers with HER").

    ``ReplayBuffer(storage=LazyTensorStorage(N), transform=HERTransform(env.goal_achieved,
    batch_size=env.batch_size, max_episode_steps=env.max_episode_steps))`` fed with stock
    :class:`~torchrl.collectors.Collector` batches (``[B, T]``, or ``[T]`` for an unbatched env)
    writes the originals + relabelled transitions (``[M]``) of the episodes that ended; the
    steps of unfinished episodes wait in the transform until their episode ends. Arguments as
    for :class:`HindsightExperienceReplay` (its instance is :attr:`her`).

    How this fits ``ReplayBuffer.extend`` (torchrl 0.15, ``replay_buffers/base.py`` and
    ``tensordict.py``): ``extend`` calls ``transform.inv(data)`` (a ``Compose`` calls its
    transforms' ``_inv_call`` last to first) and writes whatever comes back, so the batch size
    may change (here ``[B, T]`` -> ``[M]``, already flat for a 1-D storage); a ``None`` result
    writes nothing and returns an empty index (as ``MultiStepTransform`` does), which is what we
    return when no episode ended. In a ``Compose``, put this transform first, so its output is
    the one written. Use ``extend``, not ``add`` (``add`` squeezes a dimension that no longer
    exists). Sampling is untouched (``forward`` is the identity). Pending episodes are in this
    module's ``state_dict`` (extra state), hence in ``ReplayBuffer.state_dict()``/``dumps``.
    Extra collector entries (``("collector", "traj_ids")``, ...) are carried along unchanged.
    Data that already has a ``"relabelled"`` entry (what :attr:`her` returns) is written as it is:
    :class:`~lrgp_torchrl.collectors.HierarchicalCollector` finds this transform on its low buffer,
    adds each tick to :attr:`her` and extends the buffer with the finished episodes.
    """

    def __init__(self, goal_achieved: GoalAchieved, batch_size, max_episode_steps: int,
                 strategy: str = "future", n_relabel: int = 1,
                 generator: torch.Generator | None = None, device="cpu"):
        super().__init__()
        self.her = HindsightExperienceReplay(goal_achieved, batch_size, max_episode_steps, strategy=strategy,
                                             n_relabel=n_relabel, generator=generator, device=device)

    @classmethod
    def wrapping(cls, her: HindsightExperienceReplay) -> "HERTransform":
        """The transform of an existing :class:`HindsightExperienceReplay` (shared, not copied)."""
        out = cls.__new__(cls)
        WriteSideTransform.__init__(out)
        out.her = her
        return out

    def _write(self, tensordict: TensorDictBase) -> TensorDictBase:
        if "relabelled" in tensordict.keys():
            # HER's own output (originals + hindsight copies of finished episodes): written as it
            # is. The hierarchical collector adds its ticks to :attr:`her` itself (a tick says which
            # envs acted) and extends the buffer with what comes back.
            return tensordict
        return self.her.add(tensordict)

    def get_extra_state(self) -> dict:
        return self.her.state_dict()

    def set_extra_state(self, state: dict) -> None:
        self.her.load_state_dict(state)
