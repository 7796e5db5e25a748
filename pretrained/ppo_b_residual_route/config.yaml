shield: rdcbf
shield_params: {}
n_envs: 2
n_timesteps: 300000
env_kwargs: {}
intervention_penalty:
  coef: 0.0
  mode: norm
residual:
  planner: route
  scale: 0.3
  options: {}
normalize:
  norm_obs: true
  norm_reward: true
  clip_obs: 10.0
  clip_reward: 10.0
checkpoint_freq: 50000
torch_threads: 1
ppo:
  policy: MlpPolicy
  learning_rate: 0.0003
  n_steps: 2048
  batch_size: 256
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  device: cpu
  policy_kwargs:
    net_arch:
      pi:
      - 256
      - 256
      vf:
      - 256
      - 256
    activation_fn: tanh
    log_std_init: -1.0
env_id: safe_env/MobileManipulatorClutter-v0
seed: 0
hyperparams: training/hyperparams/ppo.yml
