description: SAC with the settings of Haarnoja et al. 2018/2019 (256x256, Adam 3e-4, batch 256, one update per interaction, tau 0.005, temperature tuned to entropy -|A|)
config:
  algo: sac
  num_envs: 8
  updates_per_step: 8
  batch_size: 256
  actor_hidden: [256, 256]
  critic_hidden: [256, 256]
  actor_lr: 0.0003
  critic_lr: 0.0003
  gamma: 0.99
  tau: 0.005
  start_steps: 10000
  algo_kwargs: {autotune: true, init_alpha: 1.0, target_entropy_per_dim: -1.0, alpha_lr: 0.0003}
