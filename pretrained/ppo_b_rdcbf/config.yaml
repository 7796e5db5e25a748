shield: rdcbf
shield_params: {}
n_envs: 2
n_timesteps: 1200000
env_kwargs: {}
intervention_penalty:
  coef: 0.0
  mode: norm
residual:
  planner: null
  scale: 0.3
  options: {}
init_from: runs/b_bc_s0/bc
critic_warmup: 20480
normalize:
  norm_obs: true
  norm_reward: true
  clip_obs: 10.0
  clip_reward: 10.0
  training: false
checkpoint_freq: 100000
torch_threads: 1
ppo:
  policy: MlpPolicy
  learning_rate: 3.0e-05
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
    log_std_init: -2.0
bc:
  planner: null
  options: {}
  episodes: 40
  dagger_rounds: 2
  dagger_episodes: 20
  beta: 0.5
  epochs: 30
  batch_size: 256
  learning_rate: 0.001
env_id: safe_env/MobileManipulatorClutter-v0
seed: 0
hyperparams: training/hyperparams/ppo.yml
