# Figure 3, last panel: the sampling-range ablation, on the Four-Solution-Maze in a small CPU
# setting (the paper ran it on Walker2d: see fig3_local_range_walker2d.yaml).
# Local-only ZOSPI with Gaussian local samples of std 0.1/0.3/0.5 and uniform samples of
# half-width 0.5 (same candidate count as the default), the default local+global ZOSPI, and TD3.
# local_dist, n_local, n_global and algo are static, so the launcher makes 4 compiled calls:
# the three Gaussian settings x seeds share one.
#   zospi sweep experiments/sweeps/fig3_local_range_maze.yaml --out sweeps/fig3_maze
name: fig3_local_range_maze
base:
  env: four_solution_maze
  env_kwargs: {size: 16}
  total_steps: 12000
  eval_every: 2000
  start_steps: 2000
  num_envs: 8
  batch_size: 64
  updates_per_step: 2
  eval_episodes: 32
  actor_hidden: [32, 32]
  critic_hidden: [64, 64]
  n_local: 16
  n_global: 16
seeds: 4
variants:
  - {label: "N(0.1)", n_local: 32, n_global: 0, local_dist: gaussian, local_std: 0.1}
  - {label: "N(0.3)", n_local: 32, n_global: 0, local_dist: gaussian, local_std: 0.3}
  - {label: "N(0.5)", n_local: 32, n_global: 0, local_dist: gaussian, local_std: 0.5}
  - {label: "U(0.5)", n_local: 32, n_global: 0, local_dist: uniform, local_std: 0.5}
  - {label: "ZOSPI local+global", local_dist: gaussian, local_std: 0.3}
  - {label: TD3, algo: td3}
