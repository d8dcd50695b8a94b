# @package _global_
# The spiral maze: the authors used a smoother AIM potential and a longer AIM memory here.
env:
  name: PointSpiralMaze
curriculum:
  aim_lambda: 50.0
  aim_buffer_capacity: 20000
