# DiCuRL on the mazes as the authors ran it (TrainConfig's CurriculumConfig defaults):
# refresh every 25 episodes, 300 Eq. 11 steps at batch 700, 700 pooled trajectories,
# K = 100, Eq. 12's spread cost, pool noise 0.5, residual goals on.
every_episodes: 25
