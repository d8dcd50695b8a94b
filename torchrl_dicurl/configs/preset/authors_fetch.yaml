# @package _global_
# preset=authors_fetch (python examples/train_fetch.py method=dicurl preset=authors_fetch): the
# authors' Fetch code (erdiphd/DiCuRL, robot_manipulation) where it differs from the Fetch recipe
# and a setting selects it (docs/fetch.md, "Choices and what is left out"). Not switchable, and
# so left as the recipe has them: their AIM is one ReLU network (ours an ensemble of 5), their
# Eq. 11 runs 540 iterations over the whole pool per refresh (ours 50 batches of 256: at 300 x 700
# a refresh took 61 % of a PickAndPlace run's time), and they test on 100 episodes per cycle.
agent:
  init_random_steps: 10000     # random warm-up steps (theirs also train nothing during them)
  replay_priority: energy      # HGG's energy-prioritised replay
  buffer_capacity: 500000      # 10,000 episodes of 50 steps
curriculum:
  aim_train_goal: task         # Eq. 4 fits the AIM towards the task goal
  diffusion_data: pool_final   # Eq. 11 on the pooled episodes' final steps
  aim_lambda: 10.0
  aim_smoothness_margin: 0.1
  aim_iterations: 1            # one AIM step of 256 per 50-episode cycle
  aim_batch_size: 256
  aim_every_steps: 2500
