"""HER (thesis Section 2.3.2, Algorithm 2.4): lrgp_torchrl/data/her.py.

Hand-built episodes encode provenance in their goals: a transition of episode ``code`` at step
t has ``achieved_goal = (code, t)`` and ``next.achieved_goal = (code, t + 1)``, so a relabelled
goal ``(c, f + 1)`` names the episode and the step f it was taken from.
"""
from __future__ import annotations

import io
import os

import pytest
import torch
from tensordict import TensorDict

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from lrgp_torchrl.data.her import HERTransform, HindsightExperienceReplay, her_relabel  # noqa: E402

torch.set_num_threads(1)
PAD = 99.0  # padding rows: any goal taken from them fails the provenance checks


def all_equal(achieved, desired):
    return (achieved == desired).all(-1)


def transition(code: int, t: int, last: bool, action: int = 0) -> TensorDict:
    """One unbatched transition; episodes end by a time limit (truncated), with goal (-1, -1)."""
    ag = torch.tensor([code, t], dtype=torch.float32)
    dg = torch.tensor([-1.0, -1.0])
    flag = torch.tensor([last])
    return TensorDict(
        observation=ag.clone(), achieved_goal=ag, desired_goal=dg, action=torch.tensor(action),
        next=TensorDict(observation=ag + torch.tensor([0.0, 1.0]), achieved_goal=ag + torch.tensor([0.0, 1.0]),
                        desired_goal=dg.clone(), reward=torch.tensor([-1.0]),
                        terminated=torch.tensor([False]), truncated=flag.clone(), done=flag.clone()),
        batch_size=[],
    )


def padded_episodes(lengths, L):
    rows = []
    for e, n in enumerate(lengths):
        row = [transition(e, t, t == n - 1, action=t % 3) for t in range(n)]
        pad = transition(0, 0, False)
        pad.apply_(lambda x: x.fill_(PAD) if x.is_floating_point() else x)
        row += [pad.clone() for _ in range(L - n)]
        rows.append(torch.stack(row))
    return torch.stack(rows), torch.tensor(lengths)


def check_provenance(out, lengths: dict, strategy="future"):
    """Each relabelled goal is next.achieved_goal of the same episode at f (>= t for future)."""
    rel = out[out["relabelled"]]
    code, t = rel["achieved_goal"].unbind(-1)
    goal = rel["desired_goal"]
    assert (goal == rel["next", "desired_goal"]).all()
    assert (goal[:, 0] == code).all(), "goal taken from another episode"
    f = goal[:, 1] - 1
    length = torch.tensor([lengths[int(c)] for c in code])
    assert ((f >= 0) & (f < length)).all()
    if strategy == "future":
        assert (f >= t).all()
    if strategy == "final":
        assert (f == length - 1).all()
    return f, t, length


def check_rewards(out):
    """reward / terminated agree with goal_achieved on every row; done = terminated | truncated."""
    achieved = all_equal(out["next", "achieved_goal"], out["desired_goal"])
    assert out["next", "reward"].shape == (out.batch_size[0], 1)
    assert out["next", "reward"].dtype == torch.float32
    assert (out["next", "reward"].squeeze(-1) == torch.where(achieved, 0.0, -1.0)).all()
    assert (out["next", "terminated"].squeeze(-1) == achieved).all()
    assert (out["next", "done"] == (out["next", "terminated"] | out["next", "truncated"])).all()


# --- her_relabel ---------------------------------------------------------------------------------
def test_future_goals_same_episode_at_or_after_step_and_originals_unchanged():
    lengths = [6, 3, 1]
    episodes, lens = padded_episodes(lengths, L=7)
    g = torch.Generator().manual_seed(0)
    out = her_relabel(episodes, lens, all_equal, "future", n_relabel=40, generator=g)
    n = sum(lengths)
    assert out.batch_size == (41 * n,)
    assert not out["relabelled"][:n].any() and out["relabelled"][n:].all()
    # originals: the valid rows, unchanged, in episode-then-step order
    mask = torch.arange(7) < lens.unsqueeze(-1)
    assert (out[:n].exclude("relabelled") == episodes[mask]).all()
    # copies: same transitions except goal / reward / terminated / done
    for k in range(40):
        block = out[n * (k + 1): n * (k + 2)]
        for key in ("observation", "achieved_goal", "action", ("next", "observation"), ("next", "achieved_goal"),
                    ("next", "truncated")):
            assert (block[key] == out[:n][key]).all()
    f, t, length = check_provenance(out, dict(enumerate(lengths)), "future")
    check_rewards(out)
    # f covers [t, T-1]: with 40 draws both ends occur for every transition of the 6-step episode
    first = (out[out["relabelled"]]["achieved_goal"][:, 0] == 0)
    for step in range(6):
        fs = f[first & (t == step)]
        assert fs.min() == step and fs.max() == 5
    assert out[out["relabelled"]]["next", "reward"].eq(0).any()  # f == t: the goal is reached


@pytest.mark.parametrize("strategy", ["final", "episode"])
def test_final_and_episode_strategies(strategy):
    lengths = [5, 2, 4]
    episodes, lens = padded_episodes(lengths, L=5)
    out = her_relabel(episodes, lens, all_equal, strategy, n_relabel=30, generator=torch.Generator().manual_seed(1))
    f, t, length = check_provenance(out, dict(enumerate(lengths)), strategy)
    check_rewards(out)
    if strategy == "final":
        # reached exactly on the last step
        rel = out[out["relabelled"]]
        assert (rel["next", "terminated"].squeeze(-1) == (t == length - 1)).all()
    else:
        assert (f < t).any() and (f > t).any()  # anywhere in the episode, before and after t
        assert set(f[length == 5].long().tolist()) == set(range(5))


@pytest.mark.parametrize("n_relabel", [0, 1, 2, 4])
def test_relabel_ratio(n_relabel):
    lengths = [4, 1, 3]
    episodes, lens = padded_episodes(lengths, L=4)
    out = her_relabel(episodes, lens, all_equal, n_relabel=n_relabel)
    assert out["relabelled"].sum() == n_relabel * 8
    assert (~out["relabelled"]).sum() == 8


def test_relabelled_done_keeps_truncation_and_terminated_recomputed():
    episodes, lens = padded_episodes([3], L=3)
    out = her_relabel(episodes, lens, all_equal, "final", n_relabel=1)
    rel = out[out["relabelled"]]
    # goal = next.achieved_goal of step 2: reached (terminated) only there, and done there also
    # because that step was a time limit; steps 0, 1 are neither
    assert rel["next", "terminated"].squeeze(-1).tolist() == [False, False, True]
    assert rel["next", "done"].squeeze(-1).tolist() == [False, False, True]
    assert rel["next", "truncated"].squeeze(-1).tolist() == [False, False, True]
    assert rel["next", "reward"].squeeze(-1).tolist() == [-1.0, -1.0, 0.0]


def test_her_relabel_bad_input():
    episodes, lens = padded_episodes([2, 2], L=2)
    with pytest.raises(ValueError, match="strategy"):
        her_relabel(episodes, lens, all_equal, "random")
    with pytest.raises(ValueError, match="lengths"):
        her_relabel(episodes, torch.tensor([3, 1]), all_equal)
    with pytest.raises(ValueError, match="lengths"):
        her_relabel(episodes, torch.tensor([1.0, 1.0]), all_equal)
    with pytest.raises(ValueError, match=r"\[E, L\]"):
        her_relabel(episodes[0], lens[:1], all_equal)
    with pytest.raises(ValueError, match="n_relabel"):
        her_relabel(episodes, lens, all_equal, n_relabel=-1)
    with pytest.raises(KeyError, match="desired_goal"):
        her_relabel(episodes.exclude("desired_goal"), lens, all_equal)
    with pytest.raises(ValueError, match="goal_achieved returned"):
        her_relabel(episodes, lens, lambda a, d: (a == d))


# --- HindsightExperienceReplay: parallel envs ---------------------------------------------------
def stream(env_lengths):
    """Ticks ([B] TensorDicts) of B envs whose episodes (code = 10 * env + k) have the given lengths."""
    per_env = []
    for b, lengths in enumerate(env_lengths):
        per_env.append([transition(10 * b + k, t, t == n - 1, action=t % 3)
                        for k, n in enumerate(lengths) for t in range(n)])
    assert len({len(p) for p in per_env}) == 1
    return [torch.stack(list(tick)) for tick in zip(*per_env)]


ENV_LENGTHS = [[3, 5, 2], [4, 1, 4, 1]]  # episodes end at different ticks in the two envs
CODES = {10 * b + k: n for b, ls in enumerate(ENV_LENGTHS) for k, n in enumerate(ls)}


def originals_by_episode(out):
    orig = out[~out["relabelled"]]
    return sorted(map(tuple, orig["achieved_goal"].long().tolist()))


def test_parallel_envs_never_exchange_goals():
    her = HindsightExperienceReplay(all_equal, batch_size=2, max_episode_steps=5, n_relabel=2,
                                    generator=torch.Generator().manual_seed(0))
    outs = []
    for tick, step in enumerate(stream(ENV_LENGTHS)):
        out = her.add(step)
        outs.append(out)
        # what comes out at a tick is exactly the episodes that ended there
        ended_codes = {int(step["achieved_goal"][b, 0]) for b in range(2) if step["next", "done"][b]}
        assert {int(c) for c in out["achieved_goal"][:, 0].tolist()} == ended_codes
        assert out.batch_size[0] == 3 * sum(CODES[c] for c in ended_codes)
    out = torch.cat(outs)
    check_provenance(out, CODES, "future")
    check_rewards(out)
    # every transition of every episode comes out once as an original
    expected = sorted((c, t) for c, n in CODES.items() for t in range(n))
    assert originals_by_episode(out) == expected
    assert her.lengths.tolist() == [0, 0]


def test_rollout_chunks_equal_step_by_step():
    ticks = stream(ENV_LENGTHS)
    her = HindsightExperienceReplay(all_equal, batch_size=(2,), max_episode_steps=5, n_relabel=1)
    outs = []
    for i in range(0, len(ticks), 3):  # [2, T] rollouts whose episodes span chunks
        outs.append(her.add(torch.stack(ticks[i:i + 3], dim=1)))
    out = torch.cat(outs)
    check_provenance(out, CODES, "future")
    check_rewards(out)
    assert originals_by_episode(out) == sorted((c, t) for c, n in CODES.items() for t in range(n))
    assert out["relabelled"].sum() == (~out["relabelled"]).sum()


@pytest.mark.parametrize("told", [False, True])
def test_add_step_of_leaves_equals_add(told):
    """The collector's append (a mapping of leaves, with valid masks) gives what add gives, also
    when the caller says whether an episode ends (``any_end``, no read of the flags)."""
    ticks = stream(ENV_LENGTHS)
    gen = torch.Generator().manual_seed(3)
    valids = [torch.rand(2, generator=gen) < 0.8 for _ in ticks]
    by_td, by_leaves = (HindsightExperienceReplay(all_equal, batch_size=2, max_episode_steps=5, n_relabel=2,
                                                  generator=torch.Generator().manual_seed(0)) for _ in range(2))
    for step, valid in zip(ticks, valids):
        end = step["next", "done"].squeeze(-1)
        a = by_td.add(step, episode_end=end, valid=valid)
        leaves = {k: step.get(k) for k in step.keys(include_nested=True, leaves_only=True)}
        b = by_leaves.add_step(leaves, episode_end=end, valid=valid, any_end=bool(end.any()) if told else None)
        assert a.batch_size == b.batch_size and (a == b).all()
        assert torch.equal(by_td.lengths, by_leaves.lengths)
    leaves = {k: ticks[0].get(k) for k in ticks[0].keys(include_nested=True, leaves_only=True)}
    no = torch.zeros(2, dtype=torch.bool)
    with pytest.raises(ValueError, match="entries changed"):
        by_leaves.add_step({**leaves, "extra": torch.zeros(2, 1)}, episode_end=no, valid=no)
    with pytest.raises(ValueError, match="'observation' has shape"):
        by_leaves.add_step({**leaves, "observation": torch.zeros(2, 4)}, episode_end=no, valid=no)
    with pytest.raises(ValueError, match=r"valid must be a \[2\] bool tensor"):
        by_leaves.add_step(leaves, episode_end=no, valid=no.unsqueeze(-1))
    with pytest.raises(ValueError, match="episode_end must be"):
        by_leaves.add_step(leaves, episode_end=no.long(), valid=no)
    with pytest.raises(ValueError, match="batched envs"):
        HindsightExperienceReplay(all_equal, batch_size=(), max_episode_steps=5).add_step(leaves, no, no)


@pytest.mark.parametrize("env_lengths", [[[7, 3, 10, 2]], [[6, 10, 3, 3], [9, 4, 6, 3]]])
def test_add_step_stages_ticks_and_gives_what_add_gives(env_lengths):
    """Ticks in which no episode ends are staged (kept as they are and written into the pending
    episodes at the next end, several at once); what comes out, tick by tick, and the episodes
    left pending are those of add, which writes every tick at once, with steps that did not act
    among them."""
    ticks = stream(env_lengths)
    B = len(env_lengths)
    gen = torch.Generator().manual_seed(5)
    valids = [torch.rand(B, generator=gen) < 0.8 for _ in ticks]
    by_td, by_leaves = (HindsightExperienceReplay(all_equal, batch_size=B, max_episode_steps=10, n_relabel=2,
                                                  generator=torch.Generator().manual_seed(0)) for _ in range(2))
    most_staged = 0
    for step, valid in zip(ticks[:-1], valids):  # the last tick is left pending (no episode ends in it)
        end = step["next", "done"].squeeze(-1)
        a = by_td.add(step, episode_end=end, valid=valid)
        leaves = {k: step.get(k) for k in step.keys(include_nested=True, leaves_only=True)}
        b = by_leaves.add_step(leaves, episode_end=end, valid=valid, any_end=bool(end.any()))
        assert a.batch_size == b.batch_size and (a == b).all()
        most_staged = max(most_staged, len(by_leaves._staged))
    assert most_staged >= 3  # (white box: several ticks were written in one go)
    assert len(by_leaves._staged) > 0
    # the pending episodes (read through the public API, which writes the staged ticks first)
    lengths = by_leaves.lengths
    assert not by_leaves._staged and torch.equal(lengths, by_td.lengths) and lengths.sum() > 0
    pending = [TensorDict(state["episodes"], batch_size=[B, 10]) for state in (by_td.state_dict(), by_leaves.state_dict())]
    for b, n in enumerate(lengths.tolist()):
        assert (pending[0][b, :n] == pending[1][b, :n]).all()
    # and from a state saved with ticks staged, a twin goes on as the original does
    twin = HindsightExperienceReplay(all_equal, batch_size=B, max_episode_steps=10, n_relabel=2)
    for _ in range(3):
        by_leaves.add_step(leaves, episode_end=torch.zeros(B, dtype=torch.bool), valid=torch.ones(B, dtype=torch.bool))
    assert by_leaves._staged
    twin.load_state_dict(by_leaves.state_dict())
    end = torch.ones(B, dtype=torch.bool)
    a = twin.add_step(leaves, episode_end=end, valid=end)
    b = by_leaves.add_step(leaves, episode_end=end, valid=end)
    assert a.batch_size[0] > 0 and a.batch_size == b.batch_size and (a == b).all()


def test_unbatched_env_steps_and_rollouts():
    ticks = [tick[0] for tick in stream([[2, 3]])]  # batch [] steps
    her = HindsightExperienceReplay(all_equal, batch_size=(), max_episode_steps=3)
    sizes = [her.add(s).batch_size[0] for s in ticks]
    assert sizes == [0, 4, 0, 0, 6]
    her2 = HindsightExperienceReplay(all_equal, batch_size=(), max_episode_steps=3)
    out = her2.add(torch.stack(ticks))  # a [T] rollout
    assert out.batch_size == (10,)
    check_provenance(out, {0: 2, 1: 3})
    check_rewards(out)
    with pytest.raises(ValueError, match="batch size"):
        her2.add(torch.stack([torch.stack(ticks)] * 2))


def test_episode_overflow_raises_and_keeps_state():
    ticks = stream([[4], [2, 2]])
    her = HindsightExperienceReplay(all_equal, batch_size=2, max_episode_steps=3)
    for s in ticks[:3]:
        her.add(s)
    with pytest.raises(ValueError, match="env 0.*max_episode_steps=3"):
        her.add(ticks[3])
    assert her.lengths.tolist() == [3, 1]
    rollout = torch.stack(ticks, 1)  # [2, 4], no episode end: overflows inside one rollout
    rollout.set(("next", "done"), torch.zeros(2, 4, 1, dtype=torch.bool))
    with pytest.raises(ValueError, match="max_episode_steps"):
        HindsightExperienceReplay(all_equal, 2, 3).add(rollout)


def test_drop_pending_forgets_unfinished_episodes():
    """After drop_pending (a resume on envs that restart their episodes) the old steps are gone:
    a new episode as long as max_episode_steps fits and is written alone."""
    ticks = stream([[4], [2, 2]])
    her = HindsightExperienceReplay(all_equal, batch_size=2, max_episode_steps=3, n_relabel=1)
    her.add(ticks[0])
    assert her.lengths.tolist() == [1, 1]  # without the drop, env 0's next 3-step episode overflows
    her.drop_pending()
    assert her.lengths.tolist() == [0, 0]
    fresh = stream([[3], [3]])
    outs = [her.add(s) for s in fresh]
    assert [o.batch_size[0] for o in outs] == [0, 0, 2 * 3 * 2]  # two 3-step episodes, originals + 1 relabel each


def test_bad_step_input():
    her = HindsightExperienceReplay(all_equal, batch_size=2, max_episode_steps=3)
    with pytest.raises(ValueError, match="batch size"):
        her.add(stream([[3]])[0])
    with pytest.raises(ValueError, match="episode_end"):
        her.add(stream(ENV_LENGTHS)[0], episode_end=torch.zeros(3, dtype=torch.bool))
    with pytest.raises(ValueError, match="strategy"):
        HindsightExperienceReplay(all_equal, 2, 3, strategy="futur")
    her.add(stream(ENV_LENGTHS)[0])
    with pytest.raises(ValueError, match="entries changed"):
        her.add(stream(ENV_LENGTHS)[1].exclude("action"))


def test_episode_end_argument_overrides_done():
    ticks = stream([[3]])
    her = HindsightExperienceReplay(all_equal, batch_size=1, max_episode_steps=3, n_relabel=0)
    outs = [her.add(s, episode_end=torch.tensor([i == 1])) for i, s in enumerate(ticks)]
    assert [o.batch_size[0] for o in outs] == [0, 2, 0]
    assert her.lengths.tolist() == [1]


def test_state_dict_round_trip_continues_identically():
    ticks = stream(ENV_LENGTHS)
    a = HindsightExperienceReplay(all_equal, batch_size=2, max_episode_steps=5, n_relabel=3,
                                  generator=torch.Generator().manual_seed(3))
    for s in ticks[:4]:
        a.add(s)
    buf = io.BytesIO()
    torch.save(a.state_dict(), buf)
    buf.seek(0)
    b = HindsightExperienceReplay(all_equal, batch_size=2, max_episode_steps=5, n_relabel=3,
                                  generator=torch.Generator().manual_seed(123))
    b.load_state_dict(torch.load(buf, weights_only=True))
    assert b.lengths.tolist() == a.lengths.tolist() == [1, 0]
    for s in ticks[4:]:
        oa, ob = a.add(s), b.add(s)
        assert oa.batch_size == ob.batch_size
        assert (oa == ob).all()
    with pytest.raises(ValueError, match="max_episode_steps"):
        HindsightExperienceReplay(all_equal, 2, 6).load_state_dict(a.state_dict())


# --- HERTransform in a ReplayBuffer -------------------------------------------------------------
def test_transform_in_replay_buffer_and_checkpoint():
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    ticks = stream(ENV_LENGTHS)
    rollouts = [torch.stack(ticks[i:i + 2], dim=1) for i in range(0, 10, 2)]  # [2, 2] batches

    def make():
        t = HERTransform(all_equal, batch_size=(2,), max_episode_steps=5, n_relabel=1,
                         generator=torch.Generator().manual_seed(0))
        return ReplayBuffer(storage=LazyTensorStorage(200), transform=t)

    rb = make()
    # no episode ends in the first batch: nothing written (the transform returns None)
    assert rollouts[0]["next", "done"].sum() == 0
    idx = rb.extend(rollouts[0])
    assert idx.numel() == 0 and len(rb) == 0
    rb.extend(rollouts[1])  # env 0's first episode (3 steps) and env 1's (4 steps) end
    assert len(rb) == 2 * (3 + 4)
    sd = rb.state_dict()
    rb2 = make()
    rb2.load_state_dict(sd)
    for r in rollouts[2:]:
        rb.extend(r)
        rb2.extend(r)
    assert len(rb) == len(rb2) == 2 * sum(CODES.values())
    assert (rb[:] == rb2[:]).all()
    data = rb[:]
    check_provenance(data, CODES)
    check_rewards(data)
    sample = rb.sample(16)
    assert sample.batch_size == (16,)
    check_rewards(sample)


def test_transform_writes_her_output_as_it_is():
    """What the transform's own HindsightExperienceReplay returns (it carries "relabelled") is
    written unchanged, not assembled again: the hierarchical collector adds its ticks to
    ``transform.her`` and extends the buffer with the finished episodes."""
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    t = HERTransform(all_equal, batch_size=(2,), max_episode_steps=5, generator=torch.Generator().manual_seed(0))
    rb = ReplayBuffer(storage=LazyTensorStorage(200), transform=t)
    written = []
    for s in stream(ENV_LENGTHS):
        out = t.her.add(s)
        if out.batch_size[0]:
            rb.extend(out)
            written.append(out)
    assert len(written) > 1 and int(t.her.lengths.sum()) == 0  # nothing left pending in the transform
    expected = torch.cat(written)
    assert len(rb) == expected.shape[0] == 2 * sum(CODES.values())
    assert (rb[:].select(*expected.keys(True, True)) == expected).all()


def test_collector_end_to_end():
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.envs import StepCounter, TransformedEnv

    from lrgp_torchrl.envs import make_env

    torch.manual_seed(0)
    base = make_env("minigrid_empty", batch_size=(4,), size=5, seed=0)
    env = TransformedEnv(base, StepCounter())  # step_count: an extra entry, and the step index
    rb = ReplayBuffer(storage=LazyTensorStorage(20_000),
                      transform=HERTransform(base.goal_achieved, batch_size=base.batch_size,
                                             max_episode_steps=base.max_episode_steps))
    collector = Collector(env, policy=None, frames_per_batch=32, total_frames=32 * 20)  # 8 steps per batch
    batches = []
    for batch in collector:
        batches.append(batch.clone())
        rb.extend(batch)
    collector.shutdown()
    data = torch.cat([b.reshape(-1) for b in batches])
    traj = data["collector", "traj_ids"]
    ended = traj[data["next", "done"].squeeze(-1)].unique()
    spanning = [int(i) for i in ended if len({int(k) for k, b in enumerate(batches)
                                              if (b["collector", "traj_ids"] == i).any()}) > 1]
    assert spanning, "no episode spans collector batches: the test would not exercise pending episodes"
    n_finished = int(torch.isin(traj, ended).sum())
    assert len(rb) == 2 * n_finished
    stored = rb[:]
    assert stored["relabelled"].sum() == n_finished
    check_rewards(stored)

    sample = rb.sample(256)
    check_rewards(sample)
    achieved = base.goal_achieved(sample["next", "achieved_goal"], sample["desired_goal"])
    assert (sample["next", "reward"].squeeze(-1) == torch.where(achieved, 0.0, -1.0)).all()
    assert (sample["next", "terminated"].squeeze(-1) == achieved).all()
    rel = sample[sample["relabelled"]]
    assert 0 < rel.batch_size[0] < 256
    for row in rel:
        tid, step = row["collector", "traj_ids"], row["step_count"]
        same = data[(traj == tid) & (data["step_count"].squeeze(-1) >= step.squeeze(-1))]
        assert (same["next", "achieved_goal"] == row["desired_goal"]).all(-1).any(), \
            "relabelled goal is not an achieved goal of its own trajectory at or after its step"
    # originals are the env's transitions
    orig = sample[~sample["relabelled"]]
    assert (orig["desired_goal"] == orig["next", "desired_goal"]).all()


def test_collector_unbatched_env():
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    from lrgp_torchrl.envs import make_env

    env = make_env("minigrid_empty", size=4, seed=1)
    rb = ReplayBuffer(storage=LazyTensorStorage(5000),
                      transform=HERTransform(env.goal_achieved, batch_size=(), max_episode_steps=env.max_episode_steps,
                                             n_relabel=2))
    collector = Collector(env, policy=None, frames_per_batch=10, total_frames=200)
    n_done = 0
    for batch in collector:
        assert batch.batch_size == (10,)
        rb.extend(batch)
        n_done += int(batch["next", "done"].sum())
    collector.shutdown()
    assert n_done > 0 and len(rb) > 0
    stored = rb[:]
    assert stored["relabelled"].sum() * 3 == 2 * len(rb)
    check_rewards(stored)


def two_env_step(t: int) -> TensorDict:
    """Step t of two envs without an episode end: env e's achieved goal is (t, e), its next one (t + 1, e + 1)."""
    g = torch.tensor([[float(t), 0.0], [float(t), 1.0]])
    flag = torch.zeros(2, 1, dtype=torch.bool)
    nxt = TensorDict(achieved_goal=g + 1, desired_goal=torch.zeros(2, 2), reward=torch.zeros(2, 1),
                     terminated=flag, truncated=flag.clone(), done=flag.clone(), batch_size=[2])
    return TensorDict(achieved_goal=g, desired_goal=torch.zeros(2, 2), next=nxt, batch_size=[2])


def test_steps_of_envs_that_did_not_act_are_not_appended():
    """``valid=False`` (a hierarchical episode that ended on a proposal) ends the episode without
    appending that env's step."""
    from lrgp_torchrl.data.her import HindsightExperienceReplay

    same = lambda a, b: (a == b).all(-1)  # noqa: E731

    her = HindsightExperienceReplay(same, 2, 10, n_relabel=1, generator=torch.Generator().manual_seed(0))
    assert her.add(two_env_step(0), episode_end=torch.tensor([False, False])).batch_size[0] == 0
    out = her.add(two_env_step(1), episode_end=torch.tensor([True, False]), valid=torch.tensor([False, True]))
    # env 0's episode holds only its first step (its second was not valid)
    assert out.batch_size[0] == 2 and (out["achieved_goal"][:, 1] == 0).all()
    assert (out["achieved_goal"][:, 0] == 0).all()
    assert her.lengths.tolist() == [0, 2]


def test_a_step_that_did_not_act_leaves_a_full_episode_intact():
    """An env's invalid step is written where its next step would go; with its episode already
    max_episode_steps long that is the spare slot, never a step of the episode."""
    same = lambda a, b: (a == b).all(-1)  # noqa: E731

    her = HindsightExperienceReplay(same, 2, 3, n_relabel=1, generator=torch.Generator().manual_seed(0))
    leaves = lambda t: dict(two_env_step(t).items(include_nested=True, leaves_only=True))  # noqa: E731
    no, env0 = torch.tensor([False, False]), torch.tensor([True, False])
    for t in range(3):
        assert her.add_step(leaves(t), episode_end=no, valid=torch.tensor([True, True])).batch_size[0] == 0
    assert her.lengths.tolist() == [3, 3]
    assert her.add_step(leaves(7), episode_end=no, valid=no).batch_size[0] == 0  # both full: the spare slot
    with pytest.raises(ValueError, match="env 1.*max_episode_steps=3"):  # a fourth step of env 1
        her.add_step(leaves(7), episode_end=no, valid=torch.tensor([False, True]))
    assert her.lengths.tolist() == [3, 3]
    out = her.add_step(leaves(8), episode_end=env0, valid=no)  # env 0 ends on a step it did not take
    originals = out[~out["relabelled"]]
    assert originals["achieved_goal"].tolist() == [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]
    assert her.lengths.tolist() == [0, 3]
