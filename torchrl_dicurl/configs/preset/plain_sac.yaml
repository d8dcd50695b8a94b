# @package _global_
# preset=plain_sac: the paper's Fig. 5 SAC baseline -- no curriculum, the task's sparse reward,
# no hindsight relabelling, no residual goals, the fixed start. (method=sac keeps the maze
# recipe's HER, AIM reward and residual goals: a different, stronger baseline.)
method: plain_sac
agent:
  reward: sparse
  her_ratio: 0.0
curriculum:
  residual_goals: false
