# HGG's and the authors' Fetch curriculum: one refresh per 50-episode cycle over 1,000
# pooled episodes that moved the object, K = 50 tasks, no pool noise; DiCuRL selects with
# HGG's distance plus 3 x the start distance (Eq. 11 weights 5 / 1 / 1); the AIM trains on
# the agent's buffer; no residual goals.
every_episodes: 50
# 50 Eq. 11 steps at batch 256 per refresh, as every committed Fetch run and the mazes (the
# authors: 540 steps over the pooled episodes' final states). At 300 x 700 the refresh took
# 61 % of a 5,000-step PickAndPlace run's time (cProfile, 2026-12-23).
iterations: 50
batch_size: 256
pool_trajectories: 1000
pool_min_displacement: 0.01
pool_repeat_to_capacity: true
n_desired_goals: 50
goal_noise: 0.0
selection_cost: distance
selection_pick: nearest
start_weight: 3.0
xi_d: 5.0
xi_q: 1.0
xi_r: 1.0
aim_buffer_capacity: 0
aim_goal_noise: 0.01
aim_smoothness_margin: 0.05
aim_goal: task  # the AIM term of Eq. 11 on the task goal (the loss's default key)
aim_train_goal: pursued  # Eq. 4 fits the AIM towards the pursued goal; the authors' code: task
residual_goals: false
