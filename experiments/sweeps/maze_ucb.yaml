# The Four-Solution-Maze claim (Figure 2: only ZOSPI-UCB finds the nearest-region policy),
# re-tested with a tuned ZOSPI-UCB at the paper's budget: N=32, 300k interactions, 5 seeds.
# phi and mask_prob are traced (one compiled call per K); K = ensemble_size is static (2 groups).
# On the 2-core CPU one seed at K=5 takes about 28 minutes: this is a GPU job.
#   zospi sweep experiments/sweeps/maze_ucb.yaml --out sweeps/maze_ucb
# Prune first with maze_ucb_prune.yaml (shorter, fewer seeds).
name: maze_ucb
base:
  env: four_solution_maze
  algo: zospi_ucb
  env_kwargs: {size: 32}
  total_steps: 300000
  eval_every: 10000
seeds: 5
grid:
  phi: [0.5, 1.0, 2.0, 4.0]
  ensemble_size: [5, 10]
  mask_prob: [0.5, 0.8]
max_population: 40
