"""Look-up tables of points, shared by the is reachable function (thesis Section 4.3.3) and the
visited-goal history (Section 4.3.4): :class:`CellTable` (exact membership of integer keys: a dense
bool table or a sorted array) and :class:`ToleranceTable` (a FIFO of continuous points with a
spatial hash, "some stored point within every dimension's tolerance", thesis eq. A.1), and the
epsilon-greedy answer of both look-ups.
"""
from __future__ import annotations

import itertools
import math

import torch

from lrgp_torchrl.envs.goal_space import Space, normalize_angle

__all__ = ["CellTable", "ToleranceTable", "epsilon_greedy", "check_points", "in_space", "on_cells", "on_device",
           "DENSE_MAX_KEYS", "BACKENDS"]

DENSE_MAX_KEYS = 1 << 24
""":class:`CellTable` uses a dense bool table (one byte per key) up to this many keys."""

#: CellTable back-ends
BACKENDS = ("auto", "dense", "sorted")


def on_device(x: torch.Tensor, device: torch.device) -> torch.Tensor:
    """``x`` on ``device``: ``x`` itself where it is there already, without the call (the look-ups
    run every collector tick, where a no-op ``.to`` costs a few microseconds each)."""
    return x if x.device == device else x.to(device)


def epsilon_greedy(result: torch.Tensor, epsilon: float, generator: torch.Generator | None) -> torch.Tensor:
    """``result`` or True with probability ``epsilon`` per entry (thesis Section 4.3.3)."""
    epsilon = float(epsilon)
    if not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"epsilon must lie in [0, 1], got {epsilon}")
    if epsilon == 0.0 or result.numel() == 0:
        return result
    device = generator.device if generator is not None else result.device
    # the size as ints where it has any (a torch.Size parses in twice the time; the same draws)
    size = tuple(result.shape) or ((),)
    u = on_device(torch.rand(*size, generator=generator, device=device), result.device)
    return result | (u < epsilon)


def check_points(x: torch.Tensor, dim: int, name: str) -> torch.Tensor:
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a tensor, got {type(x).__name__}")
    if x.ndim != 2 or x.shape[-1] != dim:
        raise ValueError(f"{name} must have shape [N, {dim}], got {tuple(x.shape)}")
    return x


def on_cells(x: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
    """Whether points ``[N, d]`` are integer points of the box ``[low, high]`` (``[N]`` bool)."""
    return ((x == torch.floor(x)) & (x >= low) & (x <= high)).all(-1)


def in_space(space: Space, x: torch.Tensor) -> torch.Tensor:
    """Whether integer points lie on the cells of a discrete space (``[N]`` bool)."""
    return on_cells(x, space.low.to(x.device), space.high.to(x.device))


def _unique_in_order(keys: torch.Tensor) -> torch.Tensor:
    """Distinct keys in order of first occurrence."""
    u, inverse = torch.unique(keys, return_inverse=True)
    first = torch.full((u.numel(),), keys.numel(), dtype=torch.long, device=keys.device)
    first.scatter_reduce_(0, inverse, torch.arange(keys.numel(), device=keys.device), "amin")
    return u[first.argsort()]


def _merge_sorted(old: torch.Tensor, new_sorted: torch.Tensor, *payloads):
    """Merge sorted ``new_sorted`` into sorted ``old`` (and their payloads, pairs of
    ``(old_payload, new_payload)``) in O(N + m log N), without a full sort."""
    n, m = old.numel(), new_sorted.numel()
    pos = torch.searchsorted(old, new_sorted, right=True) + torch.arange(m, device=old.device)
    is_old = torch.ones(n + m, dtype=torch.bool, device=old.device)
    is_old[pos] = False
    old_pos = is_old.nonzero().squeeze(-1)
    out = []
    for o, nw in ((old, new_sorted),) + payloads:
        merged = torch.empty((n + m,) + o.shape[1:], dtype=o.dtype, device=o.device)
        merged.index_copy_(0, pos, nw)
        merged.index_copy_(0, old_pos, o)
        out.append(merged)
    return out


# --- exact look-up over discrete cells -------------------------------------------------------
class CellTable:
    """A set of integer keys ``0..n_keys-1`` (discrete cells), optionally a FIFO of ``capacity``
    distinct keys.

    Back-ends: ``"dense"``, a bool table over all keys (one byte per key; Simple MiniGrid 15x15
    reachability has 225*4*225 = 202,500 keys); ``"sorted"``, a sorted tensor of the stored keys
    looked up with :func:`torch.searchsorted` and grown by merging (no Python loop per entry);
    ``"auto"``: dense up to :data:`DENSE_MAX_KEYS` keys. Their speed: docs/speed.md, "Look-up
    tables".
    """

    def __init__(self, n_keys: int, capacity: int | None = None, backend: str = "auto", device="cpu"):
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; valid backends are {', '.join(BACKENDS)}")
        if n_keys < 1:
            raise ValueError(f"n_keys must be >= 1, got {n_keys}")
        if capacity is not None and capacity < 1:
            raise ValueError(f"capacity must be >= 1 or None, got {capacity}")
        self.n_keys = int(n_keys)
        self.capacity = capacity
        self.device = torch.device(device)
        self.backend = backend if backend != "auto" else ("dense" if n_keys <= DENSE_MAX_KEYS else "sorted")
        self.clear()

    def clear(self):
        if self.backend == "dense":
            self._table = torch.zeros(self.n_keys, dtype=torch.bool, device=self.device)
        else:
            self._keys = torch.empty(0, dtype=torch.long, device=self.device)
        self._count = 0
        if self.capacity is not None:
            self._ring = torch.empty(self.capacity, dtype=torch.long, device=self.device)
            self._ptr = 0

    def __len__(self) -> int:
        if self._count is None:
            self._count = int(self._table.sum())
        return self._count

    def contains_valid(self, keys: torch.Tensor) -> torch.Tensor:
        """Membership of int64 ``keys`` already known to lie in ``0..n_keys-1`` on this table's
        device (no conversion or range check: the per-tick look-up of the collector)."""
        if self.backend == "dense":
            return self._table[keys]
        if self._keys.numel() == 0:
            return torch.zeros(keys.shape, dtype=torch.bool, device=self.device)
        pos = torch.searchsorted(self._keys, keys).clamp_(max=self._keys.numel() - 1)
        return self._keys[pos] == keys

    def contains(self, keys: torch.Tensor) -> torch.Tensor:
        """Membership of integer ``keys`` (any shape); keys out of ``0..n_keys-1`` are absent."""
        keys = torch.as_tensor(keys, device=self.device).long()
        inside = (keys >= 0) & (keys < self.n_keys)
        return self.contains_valid(keys.clamp(0, self.n_keys - 1)) & inside

    def add_valid(self, keys: torch.Tensor, mask: torch.Tensor) -> None:
        """Insert the int64 ``keys`` where ``mask`` (same shape), keys already known to lie in
        ``0..n_keys-1`` on this table's device: no conversion, range check or boolean indexing
        (the visited-goal history's per-step add, a few ops where :meth:`add` takes a dozen).
        Only a dense table without a capacity (a plain set) takes this path; any other inserts
        ``keys[mask]`` with :meth:`add`."""
        if self.backend != "dense" or self.capacity is not None:
            self.add(keys[mask])
            return
        # an accumulating put ORs a bool table: duplicate keys with mixed mask entries still add
        if keys.dim() != 1:  # (the collector's keys are [B] already)
            keys, mask = keys.reshape(-1), mask.reshape(-1)
        self._table.index_put_((keys,), mask, accumulate=True)
        self._count = None

    def add(self, keys: torch.Tensor):
        """Insert keys (any shape); keys already stored are ignored (and keep their FIFO age)."""
        keys = torch.as_tensor(keys, device=self.device).long().flatten()
        if keys.numel() == 0:
            return
        lo, hi = torch.aminmax(keys)
        if lo < 0 or hi >= self.n_keys:
            raise ValueError(f"keys must lie in 0..{self.n_keys - 1}, got range {lo.item()}..{hi.item()}")
        if self.backend == "dense" and self.capacity is None:
            # a set without eviction (the visited-goal table, added to on every env step): no
            # de-duplication needed, and the count is kept lazily (__len__)
            self._table[keys] = True
            self._count = None
            return
        keys = _unique_in_order(keys) if self.capacity is not None else torch.unique(keys)
        new = keys[~self.contains_valid(keys)]
        if self.capacity is not None:
            cap = self.capacity
            new = new[-cap:]
            m = new.numel()
            n_evict = max(0, self._count + m - cap)
            if n_evict:
                slots = (self._ptr - self._count + torch.arange(n_evict, device=self.device)) % cap
                self._remove(self._ring[slots])
            self._ring[(self._ptr + torch.arange(m, device=self.device)) % cap] = new
            self._ptr = (self._ptr + m) % cap
            self._count = min(cap, self._count + m)
        else:
            self._count += new.numel()
        if self.backend == "dense":
            self._table[new] = True
        else:
            (self._keys,) = _merge_sorted(self._keys, new.sort().values)

    def _remove(self, keys: torch.Tensor):
        if self.backend == "dense":
            self._table[keys] = False
        else:
            keep = torch.ones(self._keys.numel(), dtype=torch.bool, device=self.device)
            keep[torch.searchsorted(self._keys, keys)] = False
            self._keys = self._keys[keep]

    def keys(self) -> torch.Tensor:
        """The stored keys (oldest first with a capacity, ascending otherwise)."""
        if self.capacity is not None:
            slots = (self._ptr - self._count + torch.arange(self._count, device=self.device)) % self.capacity
            return self._ring[slots].clone()
        if self.backend == "dense":
            return self._table.nonzero().squeeze(-1)
        return self._keys.clone()

    def state_dict(self) -> dict:
        return {"n_keys": self.n_keys, "keys": self.keys().cpu()}

    def load_state_dict(self, state: dict):
        if int(state["n_keys"]) != self.n_keys:
            raise ValueError(f"state holds keys of a table of {state['n_keys']} keys, this one has {self.n_keys}")
        self.clear()
        self.add(state["keys"])


# --- tolerance look-up over continuous points (eq. A.1) ---------------------------------------
class ToleranceTable:
    """Points of a space, looked up with tolerances (thesis eq. A.1 / eq. 5.2): a query ``q``
    is found iff some stored ``p`` has ``|q_d - p_d| < tolerance_d`` in every dimension ``d``
    (angle dimensions: ``|normalize(q_d - p_d)|``). Discrete dimensions are matched exactly
    (tolerance 0.5 on integer points). A FIFO of ``capacity`` points (None: unbounded).

    The look-up is a uniform-grid hash: on up to ``max_grid_dims`` dimensions (the ones with the
    most cells) the points are binned in cells at least one tolerance wide (angle dimensions: an
    integer number of cells around the circle, wrapping around), and a sorted tensor of cell ids
    (kept sorted by merging on insertion) gives, with :func:`torch.searchsorted`, the stored points
    of the ``3^G`` cells around each query; only those are compared exactly. Everything is
    vectorised over queries and candidates.

    A query is first settled, where it can be, by one stored point of its own cell (points of
    one cell are within tolerance of each other up to rounding); the rest check up to 16 points
    per neighbouring cell, then, if still unmatched, the remainder. Evicted points leave stale
    index entries that point at their slot's new (stored) point, so look-ups stay exact; the
    index is re-sorted once they make up a quarter of it. Its speed: docs/speed.md, "Look-up
    tables".
    """

    def __init__(self, space: Space, capacity: int | None = None, device="cpu", max_grid_dims: int = 4):
        if capacity is not None and capacity < 1:
            raise ValueError(f"capacity must be >= 1 or None, got {capacity}")
        self.device = torch.device(device)
        self.dim = space.dim
        self.capacity = capacity
        self._low = space.low.to(self.device, torch.float64)
        self._high = space.high.to(self.device, torch.float64)
        tol = torch.full((self.dim,), 0.5) if space.discrete else space.tolerance.cpu()
        if (tol <= 0).any():
            raise ValueError(f"tolerances must be > 0, got {tol.tolist()}")
        self._tol = tol.to(self.device, torch.float32)
        self._angle = torch.zeros(self.dim, dtype=torch.bool)
        self._angle[list(space.angle_dims)] = True
        self._angle = self._angle.to(self.device)
        self._setup_grid(tol.double(), max_grid_dims)
        self.clear()

    def _setup_grid(self, tol: torch.Tensor, max_grid_dims: int):
        margin = 1 + 1e-4  # cells slightly wider than the tolerance, against rounding
        candidates = []
        for d in range(self.dim):
            if self._angle[d]:
                n = math.floor(2 * math.pi / (tol[d].item() * margin))
                if n >= 3:
                    candidates.append((n, d, 2 * math.pi / n, -math.pi, True))
            else:
                low, high = self._low[d].item(), self._high[d].item()
                if math.isfinite(low) and math.isfinite(high):
                    width = tol[d].item() * margin
                    n = math.floor((high - low) / width) + 1
                    if n >= 2:
                        candidates.append((n, d, width, low, False))
        candidates.sort(key=lambda c: -c[0])
        grid, n_ids = [], 1
        for c in candidates:
            if len(grid) < max_grid_dims and n_ids * c[0] < 2**62:
                grid.append(c)
                n_ids *= c[0]
        grid.sort(key=lambda c: c[1])
        dev = self.device
        self._grid_dims = torch.tensor([c[1] for c in grid], dtype=torch.long, device=dev)
        self._grid_n = torch.tensor([c[0] for c in grid], dtype=torch.long, device=dev)
        self._grid_width = torch.tensor([c[2] for c in grid], dtype=torch.float64, device=dev)
        self._grid_origin = torch.tensor([c[3] for c in grid], dtype=torch.float64, device=dev)
        self._grid_wrap = torch.tensor([c[4] for c in grid], dtype=torch.bool, device=dev)
        strides = [1] * len(grid)
        for g in range(len(grid) - 2, -1, -1):
            strides[g] = strides[g + 1] * grid[g + 1][0]
        self._grid_stride = torch.tensor(strides, dtype=torch.long, device=dev)
        offsets = list(itertools.product((-1, 0, 1), repeat=len(grid)))  # the 3^G neighbouring cells
        self._offsets = torch.tensor(offsets, dtype=torch.long, device=dev).reshape(len(offsets), len(grid))

    def clear(self):
        alloc = self.capacity if self.capacity is not None else 1024
        self._points = torch.empty(alloc, self.dim, dtype=torch.float32, device=self.device)
        self._size = 0
        self._ptr = 0
        self._ids = torch.empty(0, dtype=torch.long, device=self.device)  # sorted cell ids
        self._slots = torch.empty(0, dtype=torch.long, device=self.device)  # their storage slots
        self._stale = 0  # index entries of evicted points

    def __len__(self) -> int:
        return self._size

    def _normalize(self, x: torch.Tensor) -> torch.Tensor:
        x = check_points(x, self.dim, "points").to(self.device, torch.float32)
        return torch.where(self._angle, normalize_angle(x), x) if bool(self._angle.any()) else x

    def _cells(self, x: torch.Tensor) -> torch.Tensor:
        """``[N, G]`` grid cells of normalised points."""
        rel = (x[:, self._grid_dims].double() - self._grid_origin) / self._grid_width
        return torch.floor(rel).long().clamp_(min=torch.zeros_like(self._grid_n), max=self._grid_n - 1)

    def add(self, points: torch.Tensor):
        """Append ``[N, dim]`` points (the oldest are evicted beyond the capacity)."""
        x = self._normalize(points)
        if not bool(torch.isfinite(x).all()):
            raise ValueError("points to store must be finite")
        if self.capacity is not None:
            x = x[-self.capacity:]
        m = x.shape[0]
        if m == 0:
            return
        if self.capacity is None:
            if self._size + m > self._points.shape[0]:
                grown = torch.empty(max(2 * self._points.shape[0], self._size + m), self.dim, device=self.device)
                grown[: self._size] = self._points[: self._size]
                self._points = grown
            slots = self._size + torch.arange(m, device=self.device)
            self._size += m
        else:
            slots = (self._ptr + torch.arange(m, device=self.device)) % self.capacity
            # Evicted points keep stale index entries: they now point at the slot's new point,
            # which is stored, so look-ups stay exact; the index is rebuilt when they pile up.
            self._stale += max(0, self._size + m - self.capacity)
            self._size = min(self._size + m, self.capacity)
            self._ptr = (self._ptr + m) % self.capacity
        self._points[slots] = x
        if self._stale > max(1024, self._ids.numel() // 4):
            self._rebuild_index()
            return
        new_ids, order = self._cell_ids(x).sort()
        self._ids, self._slots = _merge_sorted(self._ids, new_ids, (self._slots, slots[order]))

    def _cell_ids(self, x: torch.Tensor) -> torch.Tensor:
        return (self._cells(x) * self._grid_stride).sum(-1)

    def _rebuild_index(self):
        self._ids, self._slots = self._cell_ids(self._points[: self._size]).sort()
        self._stale = 0

    def contains(self, points: torch.Tensor) -> torch.Tensor:
        """``[Q]`` bool: whether each query point is within tolerance of a stored point."""
        q = self._normalize(points)
        out = torch.zeros(q.shape[0], dtype=torch.bool, device=self.device)
        if self._size == 0 or q.shape[0] == 0:
            return out
        cells = self._cells(q)
        # Shortcut: points sharing the query's cell are (up to rounding) within tolerance, so
        # checking one of them settles most queries in dense regions.
        own = (cells * self._grid_stride).sum(-1)  # = self._cell_ids(q)
        pos = torch.searchsorted(self._ids, own).clamp_(max=self._ids.numel() - 1)
        out = (self._ids[pos] == own) & self._close(q, self._points[self._slots[pos]])
        rest = (~out).nonzero().squeeze(-1)
        if rest.numel():
            self._contains_near(q[rest], cells[rest], rest, out)
        return out

    def _close(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        diff = a - b
        diff = torch.where(self._angle, normalize_angle(diff), diff)
        return (diff.abs() < self._tol).all(-1)

    def _contains_near(self, q, cells, rows, out, first: int = 16, max_candidates: int = 1 << 22):
        """Exact check of queries ``q`` against the stored points of the 3^G cells around
        ``cells``; sets ``out[rows]`` where found. Two rounds: up to ``first`` points per cell,
        then the rest of the cells for the queries still unmatched (in dense regions the first
        round nearly always settles a query)."""
        n_q, n_nb = q.shape[0], self._offsets.shape[0]
        nb = cells.unsqueeze(1) + self._offsets  # [Q, K, G]
        n = self._grid_n
        inside = ((nb >= 0) & (nb < n)) | self._grid_wrap
        nb = torch.where(self._grid_wrap, nb % n, nb)
        ids = (nb * self._grid_stride).sum(-1).masked_fill_(~inside.all(-1), -1)  # [Q, K]
        lo = torch.searchsorted(self._ids, ids)
        counts = torch.searchsorted(self._ids, ids, right=True) - lo
        found = self._check_ranges(q, lo, counts.clamp(max=first), max_candidates)
        out[rows[found]] = True
        again = ~found & (counts > first).any(-1)
        if again.any():
            rest = (counts[again] - first).clamp(min=0)
            found = self._check_ranges(q[again], lo[again] + first, rest, max_candidates)
            out[rows[again][found]] = True

    def _check_ranges(self, q, lo, counts, max_candidates) -> torch.Tensor:
        """``[Q]`` whether some stored point at sorted positions ``lo[q, c] + 0..counts[q, c]-1``
        is within tolerance of ``q``."""
        n_q, n_nb = counts.shape
        total = int(counts.sum())
        if total == 0:
            return torch.zeros(n_q, dtype=torch.bool, device=self.device)
        if total > max_candidates and n_q > 1:  # bound memory: split the queries
            h = n_q // 2
            return torch.cat([self._check_ranges(q[:h], lo[:h], counts[:h], max_candidates),
                              self._check_ranges(q[h:], lo[h:], counts[h:], max_candidates)])
        counts, lo = counts.flatten(), lo.flatten()
        cell = torch.repeat_interleave(torch.arange(n_q * n_nb, device=self.device), counts)
        start = torch.cumsum(counts, 0) - counts
        within = torch.arange(total, device=self.device) - start[cell]
        slots = self._slots[lo[cell] + within]
        query = cell // n_nb
        found = torch.zeros(n_q, dtype=torch.bool, device=self.device)
        found[query[self._close(q[query], self._points[slots])]] = True
        return found

    def points(self) -> torch.Tensor:
        """The stored points, oldest first."""
        if self.capacity is None or self._size < self.capacity:
            return self._points[: self._size].clone()
        return torch.cat([self._points[self._ptr:], self._points[: self._ptr]])

    def state_dict(self) -> dict:
        return {"points": self.points().cpu()}

    def load_state_dict(self, state: dict):
        points = state["points"]
        if points.ndim != 2 or points.shape[-1] != self.dim:
            raise ValueError(f"state holds points of shape {tuple(points.shape)}, this table stores [N, {self.dim}]")
        self.clear()
        self.add(points)
