# SAC on the mazes: twin critics, clamped learned temperature, one update per env step, the AIM
# reward; 3 x 256 ReLU networks at batch 256 (the committed grids' sizes, ~2x faster per step
# than the authors' 3 x 512 at batch 512, which preset=authors restores).
algorithm: sac
hidden_dim: 256
batch_size: 256
