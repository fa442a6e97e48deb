description: ZOSPI on brax locomotion as in docs/locomotion.md (40 envs, one update per interaction, 256x256, uniform local +-0.25)
# Shared by every algorithm of experiments/locomotion.py (which sets env, algo, total_steps
# and eval_every itself; ZOSPI's settings below reach only ZOSPI, and the script keeps eps_uniform
# for ZOSPI alone).
config:
  env: hopper
  algo: zospi
  total_steps: 300000
  eval_every: 30000
  num_envs: 40
  updates_per_step: 40
  batch_size: 256
  actor_hidden: [256, 256]
  critic_hidden: [256, 256]
  actor_lr: 0.0003
  critic_lr: 0.0003
  start_steps: 10000
  buffer_size: 1000000
  eval_episodes: 16
  backend: mjx
  # ZOSPI's own settings, and its uniform exploration
  n_local: 50
  n_global: 50
  local_dist: uniform
  local_std: 0.25
  eps_uniform: 0.1
