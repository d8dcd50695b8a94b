# @package _global_
# preset=harness: what every teacher's comparison run shares, so that the teachers differ only
# in their goals: the maze recipe's SAC + HER + AIM reward + residual goals (unchanged), the
# PointUMaze budget of 50,000 env steps (PointNMaze: add total_steps=150000), evaluation every
# 1,000 steps on 10 episodes of the task's own goals, and a stop 5,000 steps after the first
# evaluation at success 1.0, so that sustained success is measured as well as the first hit.
#   python benchmarks/sample_efficiency.py run --methods dicurl,uniform,alp_gmm,acl,currot,plr \
#       --seeds 0,1,2 preset=harness
total_steps: 50000
eval_every_steps: 1000
eval_episodes: 10
stop_at_success: 1.0
stop_margin_steps: 5000
