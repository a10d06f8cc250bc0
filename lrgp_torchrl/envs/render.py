"""Pictures of goal environments with their goal stacks (thesis Figures 5.2 and 5.3).

Plain numpy drawing (no pygame): :func:`render_minigrid` and :func:`render_pendulum` return an
RGB ``uint8`` array ``[H, W, 3]`` of one env of the batch (``index``, default 0). A goal stack
(a list or tensor of goals, bottom first; a ``[*batch, depth, goal_dim]`` tensor is indexed like
the env, rows containing NaN are padding and skipped) is drawn in a colour gradient from dark red
(the bottom) to light yellow (the top): lighter subgoals are to be reached first, as in the
thesis's figures. :func:`show` puts a frame on a matplotlib axis, :func:`save_gif` writes frames
as an animated GIF with pillow.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import torch

__all__ = ["render_minigrid", "render_pendulum", "stack_colors", "show", "save_gif"]

FLOOR = (20, 20, 20)
GRID_LINE = (60, 60, 60)
WALL = (130, 130, 130)
AGENT = (220, 40, 40)
GOAL = (40, 200, 60)
BACKGROUND = (255, 255, 255)
ROD = (204, 77, 77)
PIVOT = (0, 0, 0)
TRACK = (210, 210, 210)
#: goal-stack gradient: bottom (reached last) -> top (reached first)
STACK_DARK = np.array([120, 0, 40], dtype=np.float64)
STACK_LIGHT = np.array([255, 220, 90], dtype=np.float64)


def stack_colors(depth: int) -> np.ndarray:
    """``[depth, 3]`` uint8 colours of a goal stack, bottom first (dark) to top (light)."""
    if depth <= 0:
        return np.zeros((0, 3), dtype=np.uint8)
    t = np.linspace(0.0, 1.0, depth)[:, None] if depth > 1 else np.ones((1, 1))
    return np.round(STACK_DARK + t * (STACK_LIGHT - STACK_DARK)).astype(np.uint8)


# --- helpers ---------------------------------------------------------------------------------------
def _pick_index(env, index) -> tuple[int, ...]:
    bs = tuple(env.batch_size)
    if not bs:
        if index not in (None, 0, ()):
            raise IndexError(f"env has batch_size (): index must be None or 0, got {index!r}")
        return ()
    if index is None:
        index = 0
    n_envs = int(np.prod(bs))
    if isinstance(index, (int, np.integer)):
        if not 0 <= index < n_envs:
            raise IndexError(f"index {index!r} out of range for batch_size {bs}")
        idx = tuple(np.unravel_index(int(index), bs))
    else:
        idx = tuple(index)
    if len(idx) != len(bs) or any(not 0 <= i < n for i, n in zip(idx, bs)):
        raise IndexError(f"index {index!r} out of range for batch_size {bs}")
    return tuple(int(i) for i in idx)


def _goal_rows(goal_stack, idx: tuple[int, ...], goal_dim: int, batch_dims: int) -> np.ndarray:
    """The goal stack of env ``idx`` as a float ``[depth, goal_dim]`` array (NaN rows dropped)."""
    if goal_stack is None:
        return np.zeros((0, goal_dim))
    if isinstance(goal_stack, torch.Tensor):
        g = goal_stack.detach().to("cpu", torch.float64).numpy()
    else:
        g = np.asarray([np.asarray(torch.as_tensor(x).detach().cpu(), dtype=np.float64) for x in goal_stack]
                       if len(goal_stack) else np.zeros((0, goal_dim)), dtype=np.float64)
    if g.ndim == 2 + batch_dims and batch_dims:
        g = g[idx]
    if g.ndim == 1 and g.size == goal_dim:
        g = g[None]
    if g.ndim != 2 or g.shape[-1] != goal_dim:
        raise ValueError(f"goal_stack must be goals of dimension {goal_dim} ([depth, {goal_dim}] or "
                         f"[*batch, depth, {goal_dim}]), got shape {g.shape}")
    return g[~np.isnan(g).any(-1)]


def _pixel_grid(h: int, w: int):
    ys, xs = np.mgrid[0:h, 0:w]
    return xs + 0.5, ys + 0.5


def _fill_disk(img, cx, cy, r, color):
    x, y = _pixel_grid(*img.shape[:2])
    img[(x - cx) ** 2 + (y - cy) ** 2 <= r * r] = color


def _fill_segment(img, x0, y0, x1, y1, half_width, color):
    x, y = _pixel_grid(*img.shape[:2])
    dx, dy = x1 - x0, y1 - y0
    t = np.clip(((x - x0) * dx + (y - y0) * dy) / max(dx * dx + dy * dy, 1e-12), 0.0, 1.0)
    img[(x - x0 - t * dx) ** 2 + (y - y0 - t * dy) ** 2 <= half_width ** 2] = color


def _fill_triangle(img, pts, color):
    x, y = _pixel_grid(*img.shape[:2])
    (ax, ay), (bx, by), (cx, cy) = pts

    def side(px, py, qx, qy):
        return (qx - px) * (y - py) - (qy - py) * (x - px)

    s1, s2, s3 = side(ax, ay, bx, by), side(bx, by, cx, cy), side(cx, cy, ax, ay)
    img[((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))] = color


# --- Simple MiniGrid (Figure 5.2) ------------------------------------------------------------------
def render_minigrid(env, index=None, goal_stack=None, cell: int = 16) -> np.ndarray:
    """Picture of one Simple MiniGrid env: walls (the outer border included) grey, the episode goal
    green, the goal stack in the gradient of :func:`stack_colors` (smaller squares, so the goal
    shows around them), and the agent as a red triangle pointing in its direction.

    Returns ``uint8 [(N + 2) * cell, (N + 2) * cell, 3]``; row = y, column = x (origin top-left).
    """
    if not isinstance(cell, int) or cell < 4:
        raise ValueError(f"cell must be an integer >= 4 (pixels per cell), got {cell!r}")
    idx = _pick_index(env, index)
    n = env.size
    side = n + 2
    img = np.empty((side * cell, side * cell, 3), dtype=np.uint8)
    img[:] = FLOOR
    img[::cell] = GRID_LINE
    img[:, ::cell] = GRID_LINE
    walls = np.ones((side, side), dtype=bool)  # [x, y] with the border
    walls[1:-1, 1:-1] = env.walls.cpu().numpy()
    for x, y in zip(*np.nonzero(walls)):
        img[y * cell:(y + 1) * cell, x * cell:(x + 1) * cell] = WALL

    def square(x, y, color, inset):
        x0, y0 = (int(x) + 1) * cell + inset, (int(y) + 1) * cell + inset
        img[y0:(int(y) + 2) * cell - inset, x0:(int(x) + 2) * cell - inset] = color

    goal = env._goal[idx].cpu().numpy()
    square(goal[0], goal[1], GOAL, 1)
    rows = _goal_rows(goal_stack, idx, env.goal_space.dim, env.batch_dims)
    for (gx, gy), color in zip(rows, stack_colors(len(rows))):
        if not (0 <= gx < n and 0 <= gy < n):
            raise ValueError(f"goal_stack holds a goal outside the grid: {(gx, gy)}")
        square(gx, gy, color, max(cell // 5, 2))
    x, y, d = env._state[idx].cpu().numpy()
    cx, cy = (x + 1.5) * cell, (y + 1.5) * cell
    (dx, dy) = [(1, 0), (0, 1), (-1, 0), (0, -1)][int(d)]
    r = 0.38 * cell
    tip = (cx + dx * r, cy + dy * r)
    left = (cx - dx * r - dy * r, cy - dy * r + dx * r)
    right = (cx - dx * r + dy * r, cy - dy * r - dx * r)
    _fill_triangle(img, (tip, left, right), AGENT)
    return img


# --- Pendulum (Figure 5.3) -------------------------------------------------------------------------
def render_pendulum(env, index=None, goal_stack=None, size: int = 200) -> np.ndarray:
    """Picture of one goal Pendulum env: the rod (red) from the pivot at angle ``theta`` (0 up,
    counter-clockwise), the episode goal angle as a green marker on the rod's circle, and each
    goal of the stack as a marker at its angle in the gradient of :func:`stack_colors`, with a
    tangential tick whose length and side show its angular velocity (``theta_dot / 8``).

    Returns ``uint8 [size, size, 3]``.
    """
    if not isinstance(size, int) or size < 32:
        raise ValueError(f"size must be an integer >= 32 (pixels), got {size!r}")
    idx = _pick_index(env, index)
    img = np.empty((size, size, 3), dtype=np.uint8)
    img[:] = BACKGROUND
    c = size / 2.0
    radius = 0.36 * size
    marker = max(size / 40.0, 2.0)

    def point(theta, r=radius):  # screen coordinates (y down) of angle theta, counter-clockwise from up
        return c - r * math.sin(theta), c - r * math.cos(theta)

    # the circle the free end travels on
    x, y = _pixel_grid(size, size)
    dist = np.sqrt((x - c) ** 2 + (y - c) ** 2)
    img[np.abs(dist - radius) <= 0.6] = TRACK

    def goal_marker(theta, theta_dot, color, r):
        px, py = point(theta)
        tick = radius * 0.5 * float(np.clip(theta_dot / env.max_speed, -1, 1))
        if abs(tick) >= 1:  # counter-clockwise tangent is (-cos, +sin) in screen coordinates
            _fill_segment(img, px, py, px - tick * math.cos(theta), py + tick * math.sin(theta), r / 3, color)
        _fill_disk(img, px, py, r, color)

    goal = env._goal[idx].cpu().numpy().astype(np.float64)
    goal_marker(goal[0], goal[1], GOAL, 1.6 * marker)
    rows = _goal_rows(goal_stack, idx, env.goal_space.dim, env.batch_dims)
    for (th_g, thd_g), color in zip(rows, stack_colors(len(rows))):
        goal_marker(th_g, thd_g, color, marker)
    theta = float(env._theta[idx])
    tx, ty = point(theta)
    _fill_segment(img, c, c, tx, ty, size / 40.0, ROD)
    _fill_disk(img, c, c, size / 50.0, PIVOT)
    return img


# --- viewing and saving ----------------------------------------------------------------------------
def _as_frame(frame_or_env, **render_kwargs) -> np.ndarray:
    if hasattr(frame_or_env, "render") and not isinstance(frame_or_env, np.ndarray):
        frame = frame_or_env.render(**render_kwargs)
    else:
        frame = frame_or_env
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[-1] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"a frame is a uint8 array [H, W, 3], got dtype {frame.dtype} shape {frame.shape}")
    return frame


def show(frame_or_env, ax=None, **render_kwargs):
    """Show a frame (or ``env.render(**render_kwargs)``) on a matplotlib axis; returns the axis."""
    frame = _as_frame(frame_or_env, **render_kwargs)
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()
    ax.imshow(frame)
    ax.set_axis_off()
    return ax


def save_gif(frames: Sequence[np.ndarray], path, fps: float = 10) -> None:
    """Write ``frames`` (uint8 ``[H, W, 3]``, all of one shape) to ``path`` as a looping GIF."""
    from PIL import Image

    frames = [_as_frame(f) for f in frames]
    if not frames:
        raise ValueError("save_gif needs at least one frame")
    if any(f.shape != frames[0].shape for f in frames):
        raise ValueError(f"all frames must have one shape, got {sorted({f.shape for f in frames})}")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps!r}")
    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=max(int(round(1000 / fps)), 1), loop=0)
