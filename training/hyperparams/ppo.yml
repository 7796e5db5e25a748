# PPO hyperparameters, keyed by environment id (rl-baselines3-zoo style).
#
# Our own keys sit at the top level of each entry; everything under `ppo:` is passed to
# stable_baselines3.PPO as keyword arguments, as data (no eval of strings):
#   shield            none | cbf | dcbf | r1cbf | r2cbf | rdcbf: the filter in the training loop
#   shield_params     keyword arguments of the shield (gymnasium.make(..., shield_params=...))
#   n_envs            parallel environments (SubprocVecEnv; DummyVecEnv when 1)
#   n_timesteps       total environment steps of the run
#   env_kwargs        keyword arguments of the environment (reward weights, scenario, ...)
#   intervention_penalty
#                     shield-aware training, off by default (coef 0): the training reward becomes
#                     reward - coef * ||a_safe - a_nom||_2 (mode: norm, normalised action units) or
#                     reward - coef per intervention (mode: indicator). The monitor files and
#                     rollout/ep_rew_mean keep the environment's own return.
#   residual          residual policy, off by default (planner: null): with a planner name of
#                     training.rollout.PLANNERS (goal, route, ...), the policy's action is a
#                     correction of at most `scale` (normalised units) to that planner's command
#                     and the observation ends with the planner's command (safe_env.residual)
#   bc                warm start, off by default (planner: null): with a planner name, the policy is
#                     first fitted to that planner's commands (behaviour cloning, then DAgger
#                     rounds; keys and defaults in training.bc.BC_DEFAULTS), then PPO trains it
#   init_from         a run folder whose weights and VecNormalize statistics start the run (null:
#                     fresh weights); its spaces and network must match. log_std stays this run's
#   critic_warmup     environment steps at the start during which only the critic learns (the
#                     actor frozen), for a run that starts from weights it should not lose
#   normalize         VecNormalize arguments (the statistics are saved next to the model;
#                     training: false keeps them fixed, e.g. when fine-tuning from init_from,
#                     whose statistics the network was fitted to)
#   checkpoint_freq   environment steps between checkpoints (0: none)
#   torch_threads     torch intra-op threads (the envs run in their own processes)
# policy_kwargs.activation_fn is a name: tanh, relu, elu, leaky_relu, gelu, silu.
# Entries may be overridden from the command line: --set ppo.learning_rate=1e-4.

defaults: &defaults
  shield: none
  shield_params: {}
  n_envs: 2
  n_timesteps: 100000
  env_kwargs: {}
  intervention_penalty: {coef: 0.0, mode: norm}
  residual: {planner: null, scale: 0.3, options: {}}
  init_from: null
  critic_warmup: 0
  normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0, clip_reward: 10.0}
  checkpoint_freq: 50000
  torch_threads: 1
  ppo: &ppo
    policy: MlpPolicy
    learning_rate: 3.0e-4
    n_steps: 1024          # per environment: a rollout is n_steps * n_envs steps
    batch_size: 256
    n_epochs: 10
    gamma: 0.99
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    device: cpu
    policy_kwargs: &policy_kwargs
      net_arch: {pi: [128, 128], vf: [128, 128]}
      activation_fn: tanh
      log_std_init: -0.5

# Scenario A: one base goal 2 m ahead, four approaching obstacles, 500-step episodes.
safe_env/MobileManipulatorApproach-v0:
  <<: *defaults

# Scenario B: grasp then a long drive through clutter under a disturbance, 22 obstacles.
safe_env/MobileManipulatorClutter-v0:
  <<: *defaults
  n_timesteps: 1000000
  ppo:
    <<: *ppo
    n_steps: 2048
    gamma: 0.995
    policy_kwargs:
      <<: *policy_kwargs
      net_arch: {pi: [256, 256], vf: [256, 256]}

# Generated scenarios (domain randomisation): a new hard-tier scenario at every reset, one base
# goal 3-6 m away in a seeded direction; a generalist policy for A and held-out scenarios.
safe_env/MobileManipulatorRandom-v0:
  <<: *defaults
  n_timesteps: 600000
  ppo:
    <<: *ppo
    n_steps: 2048
    gamma: 0.995
