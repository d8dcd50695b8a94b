# DDPG + HER as HER / HGG run it on Fetch: 3 x 256 ReLU, 20 batches of 256 per 50-step
# episode, one polyak-0.95 target step per episode, sparse reward, action penalty 1.
algorithm: ddpg
hidden_dim: 256
num_layers: 3
lr: 0.001
gamma: 0.98
polyak: 0.95
target_update: batch
batch_size: 256
frames_per_batch: 50
updates_per_step: 0.4
init_random_steps: 0
reward: sparse
scale_inputs: false
