description: ZOSPI as the authors' published drivers ran it (perturbation network phi 0.05, target scoring and centring, mask, global box of half-width action_dim/2 clamped by the perturbation, batch 25 x 10 updates per interaction, 25k start steps); sources in docs/authors_variant.md
config:
  algo: zospi
  # the zeroth-order step
  zo_critic: target
  zo_center: target
  zo_score: first
  zo_mask: true
  n_local: 50
  n_global: 50
  local_dist: uniform
  local_std: 0.25
  global_range: 0.5
  global_range_per_action_dim: true
  clip_candidates: false  # the perturbation network's clamp puts them into the box (as the authors' code)
  # the perturbation network xi(s, a) (PHI_NET, phi 0.05 in every published driver)
  perturb_phi: 0.05
  perturb_samples: 50
  # exploration
  expl_noise: 0.1
  eps_uniform: 0.1
  start_steps: 25000
  # updates
  num_envs: 1
  batch_size: 25
  updates_per_step: 10
  buffer_size: 1000000
  # the targets step every 2 updates and the actor on every one: ZOSPI's actor_every and target_every
  target_noise: 0.2
  target_noise_clip: 0.5
  gamma: 0.99
  tau: 0.005
  # networks and optimiser
  actor_hidden: [256, 256]
  critic_hidden: [256, 256]
  actor_lr: 0.0003
  critic_lr: 0.0003
