# Figure 3, last panel, in the paper's setting: Walker2d, 100k interactions (paper: ZOSPI 681;
# Gaussian std 0.1: 533, 0.3: 554, 0.5: 606; uniform 0.5: 570; TD3 342). Wants a GPU.
# Networks, Adam 3e-4, eps_uniform 0.1 and the default's uniform +-0.25 local samples follow the
# authors' MuJoCo settings; width, batch, random steps and evaluation are experiments/locomotion.py's
# (40 envs with 40 updates per vectorised step: one update per interaction; the authors' ZOSPI made
# 10 per interaction at batch 25 through a perturbation network, docs/authors_variant.md; at one env,
# 100k sequential MJX steps alone take over 13 minutes on a GPU at about 8 ms a step).
#   zospi sweep experiments/sweeps/fig3_local_range_walker2d.yaml --out results/fig3_walker2d
#   python experiments/fig3_walker2d.py --sweep results/fig3_walker2d    # the figure beside the paper's
name: fig3_local_range_walker2d
base:
  env: walker2d
  total_steps: 100000
  eval_every: 10000
  start_steps: 10000
  num_envs: 40
  batch_size: 256
  updates_per_step: 40
  eval_episodes: 16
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
