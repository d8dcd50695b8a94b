# @package _global_
# preset=authors: follow the authors' code where it differs from the paper's text
# (docs/fidelity.md), with their sizes: 3 x 512 SAC at batch 512, 300 Eq. 11 steps at batch 700
# every 25 episodes (TrainConfig's defaults; the maze recipe's own are 3 x 256, 256, 50 at 256).
agent:
  hidden_dim: 512
  batch_size: 512
curriculum:
  iterations: 300
  batch_size: 700
  reverse_variance: posterior   # their sampler's posterior variance
  q_action: sampled             # a policy sample, no gradient through the actor
  q_critic: first               # Q1
  aim_goal: pursued             # the goal the stored transition pursued
  aim_term_scale: variance      # (f - mu) / sigma^2 in Eq. 11
  aim_fit: members              # Eq. 4 on each ensemble member
  denoise_target: samples       # Eq. 10 on the model's own samples (their maze code)
  residual_goals: true          # from OUTPACE
  selection_pick: last
  pool_order: cyclic            # episode n trains on pool slot n mod 100
