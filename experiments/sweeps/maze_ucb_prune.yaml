# The pruning pass before maze_ucb.yaml: the same ZOSPI-UCB grid (phi x K x mask_prob) at a fifth
# of the budget (60k interactions) with 2 seeds; keep the settings whose final return leads
# and run them at the full budget.
#   zospi sweep experiments/sweeps/maze_ucb_prune.yaml --out sweeps/maze_ucb_prune
name: maze_ucb_prune
base:
  env: four_solution_maze
  algo: zospi_ucb
  env_kwargs: {size: 32}
  total_steps: 60000
  eval_every: 6000
seeds: 2
grid:
  phi: [0.5, 1.0, 2.0, 4.0]
  ensemble_size: [5, 10]
  mask_prob: [0.5, 0.8]
max_population: 16
