#!/usr/bin/env bash
# The measured runs behind docs/results.md, two at a time (2-core machine), each run single-threaded
# (threads=1).
#   bash benchmarks/reproduce.sh [OUT_DIR]        (default: runs/results)
# Each line is one `python train.py ...` run; its eval.csv/summary.json/config.yaml land in OUT_DIR/<name>/.
# ONLY=<regex> runs only the jobs whose name matches (e.g. ONLY='^high_' for the base-learner study);
# JOBS=<n> runs n at a time (default 2); a job whose OUT_DIR/<name>/summary.json exists is skipped.
# Then: python scripts/aggregate.py OUT_DIR/<group>* --plot ... (see docs/results.md).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/results}
mkdir -p "$OUT"
jobs() {
  # --- made after the fix of the collector's partial resets (commit f3a73f7): before it, each
  # in-place reset of the envs whose episode ended gave every other env zero observations for one
  # tick when B > 1 (docs/results.md, "The B > 1 reset defect"). Thesis settings, B = 16 and B = 4.
  for s in 0 1 2; do
    echo "lrgp_fourrooms_b16_s$s env=minigrid_fourrooms train.episodes=12000 train.num_envs=16 seed=$s"
    echo "lrgp_empty_b16_s$s env=minigrid_empty train.episodes=5000 train.num_envs=16 seed=$s"
    echo "lrgp_empty_b64_s$s env=minigrid_empty train.episodes=5000 train.num_envs=64 seed=$s"  # the grids' default B since 2026-12-18
  done
  for s in 0 1 2; do
    echo "lrgp_fourrooms_b4_s$s env=minigrid_fourrooms train.episodes=12000 train.num_envs=4 seed=$s"
  done
  # --- FourRooms with B = 64 (the default) and fewer high-level updates per episode, to 0.90 test
  # success (2026-12-18; docs/results.md, "Fewer high-level updates"): compiled updates, as the
  # defaults do; the pairs with one seed ran side by side. u5x5: the thesis's 5 low / 5 high;
  # u5x2: 5 / 2; u8x2: 8 / 2
  stop="train.episodes=12000 train.stop_at_success=0.9 agent.low.compile=true agent.high.compile=true"
  for s in 0 1; do
    echo "fourrooms_b64_u5x5_s$s env=minigrid_fourrooms seed=$s $stop"
    echo "fourrooms_b64_u8x2_s$s env=minigrid_fourrooms seed=$s $stop env.low_updates_per_episode=8 env.high_updates_per_episode=2"
  done
  echo "fourrooms_b64_u5x2_s0 env=minigrid_fourrooms seed=0 $stop env.high_updates_per_episode=2"
  # ... and with replay batches of 128 instead of 256 on both levels (2026-12-18, later; docs/results.md,
  # "Batches of 128 with B = 64"), against the u5x5 runs above
  for s in 0 1; do
    echo "fourrooms_b64_b128_s$s env=minigrid_fourrooms seed=$s $stop agent.low.batch_size=128 agent.high.batch_size=128"
  done
  # --- the goal Pendulum with the settings that work (env=pendulum, 2026-12-17; the Pendulum jobs
  # below it ran the thesis's written settings, now env=pendulum_thesis): LRGP with and without the
  # one-run pairs under the thesis's test rule (the first stopped at episode 288), LRGP with the
  # test_retry=direct default, SAC+HER and SAC; 16 parallel episodes, evaluation every 32. These ran
  # with 100 low / 20 high updates per episode, the env=pendulum default until 2026-12-18 ($u100)
  u100="env.low_updates_per_episode=100 env.high_updates_per_episode=20"
  echo "pendulum_lrgp_s0 env=pendulum $u100 env.test_retry=not_allowed train.episodes=416 eval.every=32 seed=0"
  echo "pendulum_lrgp_runpairs_s0 env=pendulum $u100 env.one_run_pairs=true env.test_retry=not_allowed train.episodes=416 eval.every=32 seed=0"
  echo "pendulum_lrgp_direct_s1 env=pendulum $u100 train.episodes=416 eval.every=32 seed=1"
  echo "pendulum_lrgp_direct_s2 env=pendulum $u100 train.episodes=512 eval.every=32 seed=2"
  echo "pendulum_sacher_s0 algo=sac_her env=pendulum $u100 train.episodes=416 eval.every=32 seed=0"
  echo "pendulum_sacher_s1 algo=sac_her env=pendulum $u100 train.episodes=512 eval.every=32 seed=1"
  echo "pendulum_sacher_s2 algo=sac_her env=pendulum $u100 train.episodes=512 eval.every=32 seed=2"
  echo "pendulum_sac_s0 algo=sac env=pendulum $u100 train.episodes=288 eval.every=32 seed=0"
  for s in 1 2; do
    echo "pendulum_sac_s$s algo=sac env=pendulum $u100 train.episodes=512 eval.every=32 seed=$s"
  done
  # ... and with the updates halved (50 / 10 per episode, the env=pendulum default since 2026-12-18)
  for s in 0 1 2; do
    echo "pendulum_lrgp_u50_s$s env=pendulum train.episodes=512 eval.every=32 seed=$s"
    echo "pendulum_sacher_u50_s$s algo=sac_her env=pendulum train.episodes=512 eval.every=32 seed=$s"
    echo "pendulum_sac_u50_s$s algo=sac env=pendulum train.episodes=512 eval.every=32 seed=$s"
  done
  echo "lrgp_pendulum_b16_s0 env=pendulum_thesis train.episodes=2000 train.num_envs=16 seed=0"
  # Bellman estimation with a learned high-level alpha (thesis Figure 5.5 without the entropy confound)
  echo "bellman_autoalpha_empty_s0 env=minigrid_empty train.episodes=5000 train.num_envs=16 seed=0 lrgp.estimator=bellman agent.high.fixed_alpha=false"
  # --- PointMaze UMaze through the gymnasium adapter (the .[robotics] extra; not a thesis env), made
  # after the observation-bounds fix (commit 93ed671): the env=pointmaze defaults, and the old ones
  for s in 0 1 2; do
    echo "pointmaze_lrgp_s$s env=pointmaze eval.every=32 seed=$s"
    echo "pointmaze_sacher_s$s algo=sac_her env=pointmaze eval.every=32 seed=$s"
  done
  old="env.gamma=0.95 env.sac_fixed_alpha=true env.low_updates_per_episode=5 env.high_updates_per_episode=5 env.one_run_pairs=true env.test_retry=not_allowed"
  echo "pointmaze_lrgp_olddefaults_s0 env=pointmaze $old eval.every=32 seed=0"
  echo "pointmaze_sacher_olddefaults_s0 algo=sac_her env=pointmaze $old eval.every=32 seed=0"
  # ... and the Medium maze (600 steps), the same settings scaled to the longer episodes
  medium="env.kwargs.maze=Medium env.high_horizon=24 env.low_updates_per_episode=300 env.high_updates_per_episode=60 train.episodes=160 eval.every=32"
  echo "pointmaze_medium_lrgp_s0 env=pointmaze $medium seed=0"
  echo "pointmaze_medium_sacher_s0 algo=sac_her env=pointmaze $medium seed=0"
  echo "pointmaze_medium_lrgp_s1 env=pointmaze $medium seed=1"
  echo "pointmaze_medium_sacher_s1 algo=sac_her env=pointmaze $medium seed=1"
  echo "pointmaze_medium_lrgp_s2 env=pointmaze $medium seed=2"
  echo "pointmaze_medium_sacher_s2 algo=sac_her env=pointmaze $medium seed=2"
  # ... and with the expansion's hindsight subgoals one run away (the same config as env=pointmaze_medium)
  for s in 0 1 2; do
    echo "pointmaze_medium_lrgp_nextrun_s$s env=pointmaze $medium env.next_run_subgoals=true seed=$s"
  done
  # ... and with runs of 50 actions (Hl 50 x Hh 12, the same 600 steps), seeds 0 and 1
  for s in 0 1; do
    echo "pointmaze_medium_lrgp_hl50_s$s env=pointmaze $medium env.low_horizon=50 env.high_horizon=12 seed=$s"
  done
  # --- the jobs below this line were measured before that fix. Those of LRGP with train.num_envs > 1
  # (all but the lrgp_fourrooms_b1_* runs and the flat baselines ddqn*, sac*, sacher*) now give
  # different numbers; `git checkout d357e79` reproduces them.
  for s in 0 1 2; do
    echo "lrgp_fourrooms_s$s env=minigrid_fourrooms train.episodes=12000 train.num_envs=16 seed=$s"
    echo "lrgp_fourrooms_stock_s$s env=minigrid_fourrooms train.episodes=12000 train.num_envs=16 seed=$s agent.low.update_path=lean agent.high.update_path=lean"
    echo "lrgp_fourrooms_her4_s$s env=minigrid_fourrooms train.episodes=12000 train.num_envs=16 seed=$s her.n_relabel=4"
    echo "lrgp_fourrooms_her4_authorhigh_s$s env=minigrid_fourrooms train.episodes=12000 train.num_envs=16 seed=$s her.n_relabel=4 lrgp.one_run_pairs=false lrgp.penalty=-15"
    echo "lrgp_fourrooms_her4_retry_s$s env=minigrid_fourrooms train.episodes=12000 train.num_envs=16 seed=$s her.n_relabel=4 lrgp.test_retry=penalised"
  done
  # runs again with the hand-written gradients of lrgp_torchrl/modules/fused.py (the
  # lrgp_fourrooms_s* and lrgp_fourrooms_her4_s* runs in docs were made with its earlier autograd
  # version; rerun now, their lines give hand-written-gradient runs too)
  for s in 0 1; do
    echo "lrgp_fourrooms_handgrad_s$s env=minigrid_fourrooms train.episodes=12000 train.num_envs=16 seed=$s"
  done
  # one episode at a time (B = 1, the thesis's and the author's protocol) against the B = 16 runs above
  for s in 0 1 2; do
    echo "lrgp_fourrooms_b1_s$s env=minigrid_fourrooms train.episodes=12000 train.num_envs=1 seed=$s"
  done
  for s in 0 1 2; do
    echo "lrgp_fourrooms_her4_retry_low10_s$s env=minigrid_fourrooms train.episodes=12000 train.num_envs=16 seed=$s her.n_relabel=4 lrgp.test_retry=penalised agent.low.updates_per_episode=10"
  done
  for s in 0 1 2; do
    echo "lrgp_fourrooms_her4_handgrad_s$s env=minigrid_fourrooms train.episodes=12000 train.num_envs=16 seed=$s her.n_relabel=4"
  done
  for s in 0 1 2; do
    echo "lrgp_empty_s$s env=minigrid_empty train.episodes=5000 train.num_envs=16 seed=$s"
    echo "ddqn_empty_s$s algo=ddqn env=minigrid_empty train.episodes=5000 train.num_envs=16 seed=$s"
    echo "ddqnher_empty_s$s algo=ddqn_her env=minigrid_empty train.episodes=5000 train.num_envs=16 seed=$s"
  done
  # one-seed FourRooms ablations (made with the stock losses, before the fused updates existed)
  echo "ablation_fourrooms_authorhigh env=minigrid_fourrooms train.episodes=12000 train.num_envs=16 seed=0 agent.low.update_path=lean agent.high.update_path=lean lrgp.one_run_pairs=false lrgp.penalty=-15"
  echo "ablation_fourrooms_lowwide env=minigrid_fourrooms train.episodes=12000 train.num_envs=16 seed=0 agent.low.update_path=lean agent.high.update_path=lean agent.low.hidden=[256,256]"
  # flat baselines on FourRooms (thesis Figure 5.10), same budget as the LRGP runs above
  for s in 0 1 2; do
    echo "ddqn_fourrooms_s$s algo=ddqn env=minigrid_fourrooms train.episodes=12000 train.num_envs=16 seed=$s"
    echo "ddqnher_fourrooms_s$s algo=ddqn_her env=minigrid_fourrooms train.episodes=12000 train.num_envs=16 seed=$s"
  done
  echo "lrgp_pendulum_s0 env=pendulum_thesis train.episodes=2000 train.num_envs=16 seed=0"
  echo "sac_pendulum_s0 algo=sac env=pendulum_thesis train.episodes=2000 train.num_envs=16 seed=0"
  echo "sacher_pendulum_s0 algo=sac_her env=pendulum_thesis train.episodes=2000 train.num_envs=16 seed=0"
  echo "lrgp_pendulum10k_s0 env=pendulum_thesis train.episodes=10000 train.num_envs=16 seed=0"
  echo "sacher_pendulum10k_s0 algo=sac_her env=pendulum_thesis train.episodes=10000 train.num_envs=16 seed=0"
  echo "sacher_pendulum_g098_s0 algo=sac_her env=pendulum_thesis train.episodes=2000 train.num_envs=16 seed=0 env.gamma=0.98"
  # ... with 1,000-step episodes (the thesis gives no time limit), thesis SAC and gamma 0.98 + learned alpha
  for a in sac sac_her; do
    echo "${a/_/}_pendulum_ms1000_s0 algo=$a env=pendulum_thesis train.episodes=2000 train.num_envs=16 seed=0 env.max_steps=1000"
    echo "${a/_/}_pendulum_ms1000_g098_auto_s0 algo=$a env=pendulum_thesis train.episodes=2000 train.num_envs=16 seed=0 env.max_steps=1000 env.gamma=0.98 agent.low.fixed_alpha=false"
  done
  echo "sacher_pendulum_g098_auto_her4_s0 algo=sac_her env=pendulum_thesis train.episodes=3000 train.num_envs=16 seed=0 env.gamma=0.98 agent.low.fixed_alpha=false her.n_relabel=4"
  # the thesis's preliminary studies (Section 5.2), Empty 15x15 unless said otherwise:
  # base learner of the high level (Figure 5.4; SAC is lrgp_empty_s*), Bellman against Monte Carlo
  # estimation (Figure 5.5), Hl = 8 against 4 (Figure 5.8), FourRooms without the visited-goal
  # history (Figure 5.7)
  for s in 0 1 2; do
    for h in ddqn td3 ddpg; do
      echo "high_${h}_empty_s$s env=minigrid_empty train.episodes=5000 train.num_envs=16 seed=$s agent.high=$h"
    done
    echo "bellman_empty_s$s env=minigrid_empty train.episodes=5000 train.num_envs=16 seed=$s lrgp.estimator=bellman"
    echo "hl8_empty_s$s env=minigrid_empty train.episodes=5000 train.num_envs=16 seed=$s env.low_horizon=8"
  done
  echo "novisited_fourrooms_s0 env=minigrid_fourrooms train.episodes=12000 train.num_envs=16 seed=0 env.visited_goals=false"
  # Bellman estimation with a smaller SAC entropy weight for the high level (its soft values add
  # alpha * entropy, about 4.4 nats here, per bootstrapped proposal)
  echo "bellman_alpha005_empty_s0 env=minigrid_empty train.episodes=5000 train.num_envs=16 seed=0 lrgp.estimator=bellman agent.high.alpha=0.05"
  # deterministic proposers with test-time retries of every penalised proposal (trains as high_*_s0)
  for h in td3 ddpg; do
    echo "high_${h}_retry_empty_s0 env=minigrid_empty train.episodes=5000 train.num_envs=16 seed=0 agent.high=$h lrgp.test_retry=penalised"
  done
  # ... without the one-run pairs (s_i, sgm(s_i+1), sgm(s_i+1), -1), as the author's code has it
  for s in 0 1 2; do
    for h in td3 ddpg; do
      echo "high_${h}_norunpairs_empty_s$s env=minigrid_empty train.episodes=5000 train.num_envs=16 seed=$s agent.high=$h lrgp.one_run_pairs=false"
    done
  done
  # ... and with 3x the exploration noise (0.3 of the half-width: about 2.2 cells on 15x15)
  echo "high_td3_retry_noise03_empty_s0 env=minigrid_empty train.episodes=5000 train.num_envs=16 seed=0 agent.high=td3 lrgp.test_retry=penalised +agent.high.kwargs.exploration_noise=0.3"
}
run_one() {
  name=$1; shift
  [ -f "$OUT/$name/summary.json" ] && { echo "skip $name (done)"; return 0; }
  # eager updates, as every run here was made (agent.*.compile defaults to auto since 2026-12-17)
  python train.py agent.low.compile=false agent.high.compile=false "$@" threads=1 logger=none train.progress=lines train.log_every=500 hydra.run.dir="$OUT/$name" \
    > "$OUT/$name.log" 2>&1 && echo "done $name" || echo "FAILED $name (see $OUT/$name.log)"
}
export -f run_one; export OUT
jobs | { if [ -n "${ONLY:-}" ]; then grep -E -- "^[^ ]*(${ONLY})" || true; else cat; fi; } | xargs -r -P "${JOBS:-2}" -L 1 bash -c 'run_one "$@"' _
# then the LRGP Pendulum runs of seeds 0 and 1 resumed from episode 416 to 512, evaluated with
# test_retry=direct from there on (docs/results.md, "Three seeds to 512 episodes")
for name in pendulum_lrgp_s0 pendulum_lrgp_direct_s1; do
  if [ -f "$OUT/$name/summary.json" ] && ! grep -q '"episodes": 512' "$OUT/$name/summary.json"; then
    python train.py resume="$OUT/$name" train.episodes=512 lrgp.test_retry=direct threads=1 train.progress=lines \
      > "$OUT/$name.resume.log" 2>&1 && echo "resumed $name" || echo "FAILED resume of $name (see $OUT/$name.resume.log)"
  fi
done
# and the PointMaze UMaze runs resumed from episode 192 to 320, two at a time (docs/results.md, "UMaze
# to 320 episodes"; a resume on a gymnasium env starts fresh episodes)
resume_pointmaze() {
  name=$1
  if [ -f "$OUT/$name/summary.json" ] && grep -q '"episodes": 192' "$OUT/$name/summary.json"; then
    python train.py resume="$OUT/$name" train.episodes=320 threads=1 train.progress=lines \
      > "$OUT/$name.resume.log" 2>&1 && echo "resumed $name" || echo "FAILED resume of $name (see $OUT/$name.resume.log)"
  fi
}
export -f resume_pointmaze
for s in 0 1 2; do echo "pointmaze_lrgp_s$s"; echo "pointmaze_sacher_s$s"; done | \
  { if [ -n "${ONLY:-}" ]; then grep -E -- "^[^ ]*(${ONLY})" || true; else cat; fi; } | \
  xargs -r -P "${JOBS:-2}" -L 1 bash -c 'resume_pointmaze "$@"' _
