# @package _global_
# preset=pickandplace_lift (python examples/train_fetch.py env=FetchPickAndPlace method=dicurl
# preset=pickandplace_lift): the settings with which DiCuRL's curriculum on the hard
# FetchPickAndPlace rose into the air and its test success reached 1.0
# (benchmarks/results/fetch_pickandplace_cpu/README.md, "aimtask_xir20"). Not the paper's: the
# grasped starts are the HER paper's exploration aid (the test episodes start on the table), the
# AIM's task goal is the authors' Fetch code's, the AIM weight is this project's.
env:
  grasp_start: 0.5           # half of the training episodes start with the object in the gripper
curriculum:
  aim_train_goal: task       # Eq. 4 fits the AIM towards the task goal, lifted in half the tasks
  xi_r: 20.0                 # Eq. 11's AIM term 20 x: Q's fall over the heights outweighed the AIM's rise at 1
