# the paper's PointUMaze (TrainConfig's defaults otherwise)
name: PointUMaze
