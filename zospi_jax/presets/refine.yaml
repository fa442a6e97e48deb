description: the maze defaults with the paper's Algorithm 3 (each of 10 global samples refined by 3 steps of 5 Gaussian samples, 150 more critic evaluations per state)
config:
  zo_search: refine
  n_global: 10
  refine_steps: 3
  n_refine: 5
  refine_scale: 0.1
  refine_step: 1.0
