# SAC as the authors ran it on the mazes: 3 x 512 ReLU, batch 512, one update per env step,
# AIM reward (TrainConfig's AgentConfig defaults).
algorithm: sac
