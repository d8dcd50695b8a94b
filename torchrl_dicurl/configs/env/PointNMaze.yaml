# the paper's PointNMaze (TrainConfig's defaults otherwise)
name: PointNMaze
