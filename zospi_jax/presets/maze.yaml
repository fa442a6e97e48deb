description: ZOSPI on the Four-Solution-Maze, the project's defaults (Config() as it is)
config: {}
