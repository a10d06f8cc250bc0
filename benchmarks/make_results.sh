#!/usr/bin/env bash
# Tables and plots of docs/results.md from the runs of benchmarks/reproduce.sh.
#   bash benchmarks/make_results.sh [RUNS_DIR]     (default: runs/results; docs/results/runs works too)
set -euo pipefail
cd "$(dirname "$0")/.."
R=${1:-runs/results}
REF=../shared/reference
agg() { python scripts/aggregate.py "$@"; }
# runs made after the fix of the collector's partial resets (commit f3a73f7; docs/results.md, "The B > 1
# reset defect"): thesis settings at B = 1, 4 and 16 parallel episodes; B = 16 before and after the fix
agg "$R"/lrgp_fourrooms_b16_s{0,1,2} --group-by algorithm --out docs/results/fourrooms15.md --plot docs/img/fourrooms15.png \
    --reference "$REF/author-rerun-fourrooms15.csv" --reference-label "author's code (rerun, seed 12345)" \
    --title "LRGP, FourRooms 15x15 (SAC high, DDQN low, Hl=4, Hh=15), 3 seeds, B=16"
agg "$R"/lrgp_fourrooms_b1_s{0,1,2} "$R"/lrgp_fourrooms_b4_s{0,1,2} "$R"/lrgp_fourrooms_b16_s{0,1,2} --group-by train.num_envs \
    --out docs/results/fourrooms15_parallel.md --plot docs/img/fourrooms15_parallel.png \
    --reference "$REF/author-rerun-fourrooms15.csv" --reference-label "author's code (rerun, seed 12345)" \
    --title "FourRooms 15x15, thesis settings, seeds 0, 1, 2: B = 1, 4, 16 parallel episodes"
agg "$R"/lrgp_fourrooms_s{0,1,2} "$R"/lrgp_fourrooms_b16_s{0,1,2} --group-by run \
    --out docs/results/fourrooms15_reset_fix.md --plot docs/img/fourrooms15_reset_fix.png \
    --reference "$REF/author-rerun-fourrooms15.csv" --reference-label "author's code (rerun, seed 12345)" \
    --title "FourRooms 15x15, B=16, 3 seeds: before (lrgp_fourrooms) / after (_b16) the reset fix"
agg "$R"/lrgp_empty_s{0,1,2} "$R"/lrgp_empty_b16_s{0,1,2} --group-by run --out docs/results/empty15_reset_fix.md
# --- the tables below are of runs made before the fix where they are LRGP runs with B > 1 (docs/results.md)
# before / after the fused update arithmetic (stock runs: agent.*.fused=false, or no such key:
# made before it existed), and HER with 4 relabels per transition
agg "$R"/lrgp_fourrooms_stock_s{0,1,2} "$R"/lrgp_fourrooms_s{0,1,2} "$R"/lrgp_fourrooms_her4_s{0,1,2} \
    --group-by agent.low.fused,her.n_relabel --out docs/results/fourrooms15_before_after.md \
    --plot docs/img/fourrooms15_before_after.png \
    --reference "$REF/author-rerun-fourrooms15.csv" --reference-label "author's code (rerun, seed 12345)" \
    --title "FourRooms 15x15, 3 seeds: stock vs fused updates, HER 1 vs 4 relabels (before the reset fix)"
agg "$R"/lrgp_fourrooms_her4_s{0,1,2} "$R"/lrgp_fourrooms_her4_authorhigh_s{0,1,2} --group-by lrgp.one_run_pairs,lrgp.penalty \
    --out docs/results/fourrooms15_her4_authorhigh.md
# test-time retries of every penalised proposal (lrgp.test_retry=penalised) against the author's rule,
# on training-identical pairs (the evaluation protocol does not touch training): seeds 1 and 2 of the
# hand-written-gradient her4 runs and their retry runs (seed 0's pair, her4_s0 and retry_s0, was made
# with the autograd gradients and predates the test_retry key: compared in docs/results.md's text)
agg "$R"/lrgp_fourrooms_her4_handgrad_s{1,2} "$R"/lrgp_fourrooms_her4_retry_s{1,2} \
    --group-by lrgp.test_retry --out docs/results/fourrooms15_test_retry.md --plot docs/img/fourrooms15_test_retry.png \
    --reference "$REF/author-rerun-fourrooms15.csv" --reference-label "author's code (rerun, seed 12345)" \
    --title "FourRooms 15x15, her.n_relabel=4, seeds 1, 2: test-time retries (before the reset fix)"
# before / after the hand-written gradients of lrgp_torchrl/modules/fused.py (no config key differs,
# so one table per set): thesis settings seeds 0, 1 and her.n_relabel=4 seeds 0, 1, 2
agg "$R"/lrgp_fourrooms_stock_s{0,1} --group-by algorithm --out docs/results/fourrooms15_stock_s01.md
agg "$R"/lrgp_fourrooms_s{0,1} --group-by algorithm --out docs/results/fourrooms15_autograd_s01.md
agg "$R"/lrgp_fourrooms_handgrad_s{0,1} --group-by algorithm --out docs/results/fourrooms15_handgrad_s01.md
agg "$R"/lrgp_fourrooms_her4_s{0,1,2} --group-by algorithm --out docs/results/fourrooms15_her4_autograd.md
agg "$R"/lrgp_fourrooms_her4_handgrad_s{0,1,2} --group-by algorithm --out docs/results/fourrooms15_her4_handgrad.md
agg "$R"/lrgp_empty_b16_s{0,1,2} "$R"/ddqn_empty_s{0,1,2} "$R"/ddqnher_empty_s{0,1,2} --group-by algorithm \
    --out docs/results/empty15.md --plot docs/img/empty15.png \
    --reference "$REF/author-rerun-empty15.csv" --reference-label "author's LRGP (rerun, seed 12345)" \
    --title "Simple MiniGrid Empty 15x15: LRGP vs DDQN vs DDQN+HER, 3 seeds each, B=16"
# B = 16 against B = 64 on Empty (the grids' default B since 2026-12-18)
agg "$R"/lrgp_empty_b{16,64}_s{0,1,2} --group-by train.num_envs \
    --out docs/results/empty15_parallel.md --plot docs/img/empty15_parallel.png \
    --title "Simple MiniGrid Empty 15x15: LRGP with B=16 and B=64 parallel episodes, 3 seeds each"
# FourRooms, B = 64: the thesis's 5 / 5 updates per episode against 5 / 2 and 8 / 2 (low / high), to 0.90
agg "$R"/fourrooms_b64_u5x5_s{0,1} "$R"/fourrooms_b64_u5x2_s0 "$R"/fourrooms_b64_u8x2_s{0,1} \
    --group-by env.low_updates_per_episode,env.high_updates_per_episode \
    --out docs/results/fourrooms15_update_budget.md --plot docs/img/fourrooms15_update_budget.png \
    --title "Simple MiniGrid FourRooms 15x15, B=64: low / high updates per episode, to 0.90"
# ... and replay batches of 256 (the thesis's) against 128 on both levels
agg "$R"/fourrooms_b64_u5x5_s{0,1} "$R"/fourrooms_b64_b128_s{0,1} --group-by agent.low.batch_size \
    --out docs/results/fourrooms15_batch.md --plot docs/img/fourrooms15_batch.png \
    --title "FourRooms 15x15, B=64: replay batch 256 against 128, to 0.90"
agg "$R"/lrgp_fourrooms_b16_s{0,1,2} "$R"/ddqn_fourrooms_s{0,1,2} "$R"/ddqnher_fourrooms_s{0,1,2} --group-by algorithm \
    --out docs/results/fourrooms15_sota.md --plot docs/img/fourrooms15_sota.png \
    --reference "$REF/author-rerun-fourrooms15.csv" --reference-label "author's LRGP (rerun, seed 12345)" \
    --title "Simple MiniGrid FourRooms 15x15: LRGP vs DDQN vs DDQN+HER, 3 seeds each, B=16"
agg "$R"/lrgp_pendulum_b16_s0 "$R"/sac_pendulum_s0 "$R"/sacher_pendulum_s0 --group-by algorithm \
    --out docs/results/pendulum.md --plot docs/img/pendulum.png \
    --title "Goal Pendulum: LRGP (SAC/SAC) vs SAC vs SAC+HER, 2,000 episodes, seed 0, B=16"
agg "$R"/lrgp_pendulum10k_s0 "$R"/sacher_pendulum10k_s0 --group-by algorithm \
    --out docs/results/pendulum10k.md --plot docs/img/pendulum10k.png \
    --title "Goal Pendulum: LRGP (SAC/SAC) vs SAC+HER, 10,000 episodes (the thesis's budget), seed 0, B=16 (before the reset fix)"
# thesis Figure 5.11 with the settings that learn (env=pendulum, at 100/20 updates per episode): LRGP
# (seed 0 evaluated with the thesis's test rule through episode 416), SAC+HER, SAC; each group's curve
# ends with its shortest run
agg "$R"/pendulum_lrgp_s0 "$R"/pendulum_lrgp_direct_s{1,2} "$R"/pendulum_sacher_s{0,1,2} "$R"/pendulum_sac_s{0,1,2} \
    --group-by algorithm --out docs/results/pendulum_settings.md --plot docs/img/pendulum_settings.png \
    --title "Goal Pendulum, 100/20 updates: LRGP (SAC/SAC), SAC+HER, SAC; 3 seeds, B=16"
# ... and at both update budgets (LRGP, SAC+HER, SAC): 100 low / 20 high updates per episode (the env=pendulum default until
# 2026-12-18) and 50 / 10 (the default since); LRGP's seed 0 at 100/20 used the thesis's test rule through 416
agg "$R"/pendulum_lrgp_s0 "$R"/pendulum_lrgp_direct_s{1,2} "$R"/pendulum_lrgp_u50_s{0,1,2} \
    "$R"/pendulum_sacher_s{0,1,2} "$R"/pendulum_sacher_u50_s{0,1,2} "$R"/pendulum_sac_s{0,1,2} "$R"/pendulum_sac_u50_s{0,1,2} \
    --group-by algorithm,agent.low.updates_per_episode \
    --out docs/results/pendulum_updates.md --plot docs/img/pendulum_updates.png \
    --title "Goal Pendulum: LRGP, SAC+HER, SAC at 100/20 and 50/10 updates, 3 seeds, B=16"
# PointMaze UMaze (gymnasium-robotics through the adapter), after the observation-bounds fix (commit
# 93ed671): env=pointmaze defaults, 3 seeds each, and the old defaults (seed 0)
agg "$R"/pointmaze_{lrgp,sacher}_s{0,1,2} "$R"/pointmaze_{lrgp,sacher}_olddefaults_s0 --group-by run \
    --out docs/results/pointmaze.md --plot docs/img/pointmaze.png \
    --title "PointMaze UMaze: LRGP (SAC/SAC) vs SAC+HER, 3 seeds, B=16"
# PointMaze Medium (600 steps): LRGP with the thesis's expansion and with next_run_subgoals, SAC+HER
agg "$R"/pointmaze_medium_{lrgp,lrgp_nextrun,sacher}_s{0,1,2} --group-by run \
    --out docs/results/pointmaze_medium.md --plot docs/img/pointmaze_medium.png \
    --title "PointMaze Medium: LRGP, LRGP with next_run_subgoals, SAC+HER; 3 seeds, B=16"
# the thesis's preliminary studies (Section 5.2; lrgp_empty_s* is the SAC / Monte Carlo / Hl=4 row)
agg "$R"/lrgp_empty_s{0,1,2} "$R"/high_{ddqn,td3,ddpg}_empty_s{0,1,2} --group-by agent.high.algorithm \
    --out docs/results/high_learners.md --plot docs/img/high_learners.png \
    --title "Thesis Figure 5.4: the high level's learner, Empty 15x15, 3 seeds, B=16 (before the reset fix)"
agg "$R"/high_{td3,ddpg}_empty_s0 "$R"/high_{td3,ddpg}_retry_empty_s0 "$R"/high_td3_retry_noise03_empty_s0 \
    --group-by agent.high.algorithm,lrgp.test_retry,agent.high.kwargs.exploration_noise \
    --out docs/results/high_learners_retry.md --plot docs/img/high_learners_retry.png \
    --title "TD3 / DDPG proposers, Empty 15x15, seed 0: test rule and exploration noise (before the reset fix)"
agg "$R"/high_{td3,ddpg}_empty_s0 "$R"/high_{td3,ddpg}_norunpairs_empty_s{0,1,2} "$R"/lrgp_empty_s0 \
    --group-by agent.high.algorithm,lrgp.one_run_pairs --out docs/results/high_learners_runpairs.md \
    --plot docs/img/high_learners_runpairs.png --title "Proposers with and without the one-run pairs, Empty 15x15, seed 0 (before the reset fix)"
agg "$R"/lrgp_empty_s{0,1,2} "$R"/bellman_empty_s{0,1,2} "$R"/bellman_alpha005_empty_s0 --group-by lrgp.estimator,agent.high.alpha \
    --out docs/results/estimators.md --plot docs/img/estimators.png \
    --title "Thesis Figure 5.5: Monte Carlo vs Bellman estimation, Empty 15x15, B=16 (before the reset fix)"
agg "$R"/lrgp_empty_s{0,1,2} "$R"/hl8_empty_s{0,1,2} --group-by env.low_horizon \
    --out docs/results/low_horizon.md --plot docs/img/low_horizon.png \
    --metrics subgoals_success_mean,high_buffer,low_success_rate,low_buffer,reachable_size \
    --title "Thesis Figure 5.8: Hl = 4 vs 8, Empty 15x15, 3 seeds, B=16 (before the reset fix)"
agg "$R"/lrgp_fourrooms_s0 "$R"/novisited_fourrooms_s0 --group-by env.visited_goals \
    --out docs/results/visited_goals.md --plot docs/img/visited_goals.png \
    --title "Thesis Figure 5.7: the visited-goal history on and off, FourRooms 15x15, seed 0, B=16 (before the reset fix)"
# keep the measured runs' small files next to the docs (unless the tables were made from them)
[ "$(realpath "$R")" = "$(realpath docs/results/runs)" ] && exit 0
for d in "$R"/*/; do
  n=$(basename "$d"); mkdir -p "docs/results/runs/$n"
  cp "$d"/eval.csv "$d"/summary.json "$d"/config.yaml "docs/results/runs/$n/"
done
