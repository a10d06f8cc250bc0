"""Simple MiniGrid Empty and FourRooms (thesis Section 5.1.1) as a torch-native batched EnvBase.

State ``(x, y, dir)`` with x, y in ``0..N-1`` (origin top-left; ``size`` N is the walkable
interior) and dir 0=+x, 1=+y (down), 2=-x, 3=-y; goal ``(x, y)``; sgm(s) = s[:2]. Actions
0 = turn left, 1 = turn right, 2 = forward (into a wall or the border: no move). Reward -1 per
step, 0 on the step that reaches the goal cell (orientation ignored), which terminates the
episode. The time limit ``8 N`` steps is a truncation. Reset: start uniform over the free cells,
direction uniform, goal uniform over the free cells other than the start.

FourRooms: a wall column at x = N//2 and a wall row at y = N//2, with doors at
(N//2, N//4), (N//2, 3N//4), (N//4, N//2), (3N//4, N//2): at N = 15 exactly 200 free cells.
Everything is a tensor with the env's batch dimensions: no Python loop over envs.
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical

from .base import GoalEnv
from .goal_space import CellKeys, Space

__all__ = ["SimpleMiniGridEnv", "fourrooms_walls", "LAYOUTS"]

TURN_LEFT, TURN_RIGHT, FORWARD = 0, 1, 2
# (dx, dy) per direction: 0=+x, 1=+y (down), 2=-x, 3=-y
#: largest grid (size * size * 4 directions * 3 actions) whose dynamics are tabulated
_MAX_TABLE_KEYS = 1 << 22
_DIRS = torch.tensor([[1, 0], [0, 1], [-1, 0], [0, -1]], dtype=torch.float32)


def empty_walls(size: int) -> torch.Tensor:
    return torch.zeros(size, size, dtype=torch.bool)


def fourrooms_walls(size: int) -> torch.Tensor:
    """Wall mask ``[x, y]`` of FourRooms of interior ``size`` (walls at N//2, doors at N//4, 3N//4)."""
    if size < 5:
        raise ValueError(f"FourRooms needs size >= 5, got {size}")
    walls = torch.zeros(size, size, dtype=torch.bool)
    mid, q1, q3 = size // 2, size // 4, (3 * size) // 4
    walls[mid, :] = True
    walls[:, mid] = True
    for x, y in ((mid, q1), (mid, q3), (q1, mid), (q3, mid)):
        walls[x, y] = False
    return walls


LAYOUTS = {"empty": empty_walls, "fourrooms": fourrooms_walls}


class SimpleMiniGridEnv(GoalEnv):
    """Batched Simple MiniGrid (thesis Section 5.1.1).

    Args:
        size: walkable interior N (>= 2; >= 5 for FourRooms).
        layout: ``"empty"`` or ``"fourrooms"``.
        max_steps: time limit (a truncation); default ``8 * size``.
        batch_size, seed, device: as for any EnvBase; ``seed`` seeds :attr:`rng`.
    """

    forward_action = FORWARD
    _state_keys = ("_state", "_goal", "_steps")

    def __init__(self, size: int = 15, layout: str = "empty", max_steps: int | None = None, *,
                 batch_size=(), seed: int | None = None, device="cpu"):
        if not isinstance(size, int) or isinstance(size, bool) or size < 2:
            raise ValueError(f"size must be an integer >= 2, got {size!r}")
        if layout not in LAYOUTS:
            raise ValueError(f"unknown layout {layout!r}; choose one of {sorted(LAYOUTS)}")
        if max_steps is None:
            max_steps = 8 * size
        if not isinstance(max_steps, int) or max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
        super().__init__(batch_size=batch_size, seed=seed, device=device)
        self.size, self.layout, self.max_episode_steps = size, layout, max_steps
        self.walls = LAYOUTS[layout](size).to(self.device)
        self.free_cells = (~self.walls).nonzero().float()  # [F, 2] as (x, y)
        if self.free_cells.shape[0] < 2:
            raise ValueError("the layout needs at least two free cells")
        self._dirs = _DIRS.to(self.device)
        self.state_space = Space(low=[0, 0, 0], high=[size - 1, size - 1, 3], discrete=True)
        self.goal_space = Space(low=[0, 0], high=[size - 1, size - 1], discrete=True)
        self._make_goal_specs([0, 0, 0], [size - 1, size - 1, 3],
                              Categorical(3, shape=self.batch_size, dtype=torch.int64, device=self.device))
        # the dynamics as a next-state table over every (x, y, dir, action): a step is then one
        # gather instead of a dozen small ops (most of a step's cost at small batch sizes)
        n_keys = size * size * 4 * 3
        self._next_state = None
        if n_keys <= _MAX_TABLE_KEYS:
            x, y, d, a = torch.meshgrid(*(torch.arange(n, device=self.device) for n in (size, size, 4, 3)), indexing="ij")
            states = torch.stack([x, y, d], -1).reshape(-1, 3).float()
            self._next_state = self._transition(states, a.reshape(-1))
            # the table's key of (state, action): the state's cell key (x, y, dir) times 3 plus the action
            self._cell_keys = CellKeys(torch.zeros(3, device=self.device),
                                       torch.tensor([size - 1.0, size - 1.0, 3.0], device=self.device))
            # per (state, action) key: the next state's key and its position (a step is then three
            # look-ups); the key of the current state is kept between steps (_table_key, below)
            self._next_key = self._cell_keys(self._next_state) * 3
            self._next_pos = self._next_state[:, :2].contiguous()
        #: the current state's table key, and the state tensor it belongs to: a plain dict, so the
        #: step updates it without nn.Module's __setattr__. The env replaces ``_state`` and never
        #: writes into it (its steps hand out a copy): a state set elsewhere (a reset, a checkpoint,
        #: a test) is another tensor, and its key is computed anew
        self._table_key = {"state": None, "key": None}
        bs = self.batch_size
        self._state = torch.zeros(*bs, 3, device=self.device)
        self._goal = torch.zeros(*bs, 2, device=self.device)
        self._steps = torch.zeros(bs, dtype=torch.long, device=self.device)

    # --- dynamics --------------------------------------------------------------------------------
    def _sample_start_goal(self):
        bs, F = self.batch_size, self.free_cells.shape[0]
        i = torch.randint(F, bs, generator=self.rng, device=self.device)
        j = torch.randint(F - 1, bs, generator=self.rng, device=self.device)
        j = j + (j >= i).long()  # uniform over the free cells other than the start
        direction = torch.randint(4, bs, generator=self.rng, device=self.device).float()
        state = torch.cat([self.free_cells[i], direction.unsqueeze(-1)], -1)
        return state, self.free_cells[j]

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = self._reset_mask(tensordict)
        state, goal = self._sample_start_goal()
        self._state = torch.where(mask.unsqueeze(-1), state, self._state)
        self._goal = torch.where(mask.unsqueeze(-1), goal, self._goal)
        self._steps = torch.where(mask, torch.zeros_like(self._steps), self._steps)
        false = torch.zeros(*self.batch_size, 1, dtype=torch.bool, device=self.device)
        return TensorDict(
            observation=self._state.clone(), achieved_goal=self._state[..., :2].clone(),
            desired_goal=self._goal.clone(), done=false, terminated=false.clone(), truncated=false.clone(),
            batch_size=self.batch_size, device=self.device,
        )

    def _transition(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The next state of states ``[..., 3]`` under valid actions ``[...]`` (the dynamics)."""
        direction = state[..., 2].long()
        direction = torch.where(action == TURN_LEFT, (direction - 1) % 4, direction)
        direction = torch.where(action == TURN_RIGHT, (direction + 1) % 4, direction)
        pos = state[..., :2]
        target = pos + self._dirs[direction]
        inside = ((target >= 0) & (target <= self.size - 1)).all(-1)
        tx, ty = target.long().clamp(0, self.size - 1).unbind(-1)
        can_move = (action == FORWARD) & inside & ~self.walls[tx, ty]
        pos = torch.where(can_move.unsqueeze(-1), target, pos)
        return torch.cat([pos, direction.float().unsqueeze(-1)], -1)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        self._check_action_shape(action, ())
        if action.is_floating_point():
            raise TypeError(f"SimpleMiniGridEnv: actions are integers 0..2, got dtype {action.dtype}")
        lo, hi = torch.aminmax(action)  # one op for the range check (three and a reduction otherwise)
        if int(lo) < 0 or int(hi) > 2:
            bad = action[(action < 0) | (action > 2)]
            raise ValueError(f"SimpleMiniGridEnv: actions must be 0 (left), 1 (right) or 2 (forward), got {bad.tolist()}")
        if self._next_state is not None:
            keys = self._table_key
            key = keys["key"] if keys["state"] is self._state else self._cell_keys(self._state) * 3
            idx = key + action
            self._state = state = self._next_state[idx]
            keys["state"], keys["key"] = state, self._next_key[idx]
            pos = self._next_pos[idx]
        else:
            self._state = state = self._transition(self._state, action)
            pos = state[..., :2].clone()
        self._steps.add_(1)  # in place: env_state() hands out copies, a reset replaces it
        reached = (pos == self._goal).all(-1, keepdim=True)
        done = reached | (self._steps >= self.max_episode_steps).unsqueeze(-1)
        # every entry is built here with the env's batch size and device: skip TensorDict's checks
        # of them (a third of a B = 1 step's own time), as torchrl's envs do on their hot paths
        return TensorDict._new_unsafe(
            dict(observation=state.clone(), achieved_goal=pos, desired_goal=self._goal.clone(),
                 reward=torch.where(reached, 0.0, -1.0), terminated=reached, truncated=done ^ reached, done=done),
            batch_size=self.batch_size, device=self.device,
        )

    # --- views -----------------------------------------------------------------------------------
    def render(self, index=None, goal_stack=None, **kwargs):
        """RGB array of env ``index`` (thesis Figure 5.2); see :mod:`lrgp_torchrl.envs.render`."""
        from .render import render_minigrid

        return render_minigrid(self, index=index, goal_stack=goal_stack, **kwargs)
