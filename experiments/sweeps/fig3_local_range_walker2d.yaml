# Figure 3, last panel, in the paper's setting: Walker2d, 100k interactions (paper: ZOSPI 681;
# Gaussian std 0.1: 533, 0.3: 554, 0.5: 606; uniform 0.5: 570; TD3 342). Wants a GPU.
# Networks, Adam 3e-4, eps_uniform 0.1 and the default's uniform +-0.25 local samples follow the
# authors' MuJoCo settings; revisit the rest when the locomotion issue lands.
#   zospi sweep experiments/sweeps/fig3_local_range_walker2d.yaml --out sweeps/fig3_walker2d
name: fig3_local_range_walker2d
base:
  env: walker2d
  total_steps: 100000
  eval_every: 10000
  start_steps: 10000
  num_envs: 1
  batch_size: 256
  updates_per_step: 1
  eval_episodes: 10
  actor_hidden: [256, 256]
  critic_hidden: [256, 256]
  actor_lr: 0.0003
  critic_lr: 0.0003
  eps_uniform: 0.1
  n_local: 50
  n_global: 50
seeds: 5
variants:
  - {label: "N(0.1)", n_local: 100, n_global: 0, local_dist: gaussian, local_std: 0.1}
  - {label: "N(0.3)", n_local: 100, n_global: 0, local_dist: gaussian, local_std: 0.3}
  - {label: "N(0.5)", n_local: 100, n_global: 0, local_dist: gaussian, local_std: 0.5}
  - {label: "U(0.5)", n_local: 100, n_global: 0, local_dist: uniform, local_std: 0.5}
  - {label: "ZOSPI local+global", local_dist: uniform, local_std: 0.25}
  - {label: TD3, algo: td3}
