# DiCuRL on the mazes: the authors' schedule (refresh every 25 episodes, 700 pooled
# trajectories, K = 100, Eq. 12's spread cost, pool noise 0.5, residual goals on) with 50 Eq. 11
# steps at batch 256 per refresh (the committed grids'; preset=authors restores their 300 at 700).
every_episodes: 25
iterations: 50
batch_size: 256
