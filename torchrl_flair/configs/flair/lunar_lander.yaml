# FLAIR on LunarLanderContinuous: the shipped lunar_experts set (10 scripted landers) as a stream.
# Run: flair run lunar_lander [seed=1 stream.order=[...] ...]
# The authors' Lunar values where they apply (docs/original_implementation.md); the AIRL
# budget is the AIRL Lunar recipe's, MSRD the reference's 20 epochs per phase.
env: LunarLanderContinuous
seed: 0
out_dir: runs/flair/lunar_lander/seed${seed}
resume: true          # continue from out_dir/checkpoint.pt after the last finished demonstration
progress: true
threads: 1
stream:
  path: lunar_experts
  order: null         # demonstration indices in arrival order (null: the set's order)
  limit: null         # observe only the first `limit` of them (null: all)
  horizon: null       # .pkl only: T (null: the env's reference T)
  repeats: 3          # .pkl only: trajectories per demonstration
evaluation:
  enabled: true
  episodes: 10        # rollouts per demonstration (the reference's 10)
  seed: 0
  pooled_kl: false
  test_trajectories: lunar_test_trajectories
report: true          # write out_dir/report.md + PNGs at the end
flair:
  epsilon: 40.0  # the authors' 100-demo Lunar script; their 10-demo script left 1.0, a defect (KLs 10-70)
  start_msrd: 3       # the MSRD phase runs once there are this many strategy slots (reference 3)
  use_action_fit: true    # fit the mixture weights to the demo's actions first (no episodes)
  train_candidate: when_needed  # or always: also train (and record) the candidate below ε
  msrd_after: new_strategy      # or every_demonstration (the reference: new_strategy)
  checkpoint_every: 10
  eval_episodes: 0     # per-decision evaluation rollouts (0: off; the run evaluates at the end)
  action_fit_steps: 1500
  action_fit: weights  # or joint: weights and prototype copies (slower; measured on ip_stream)
  joint_fit:          # torchrl_flair.mixture.JointFitConfig
    steps: 1500
    lr: 0.0003
    weight_lr: 0.05
    anchor: 1.0
    batch: 1024
    max_mixtures: 10
  search_stop_floor: null  # or c: the search stops at min(eps, c x the demo's noise floor)
  search:             # torchrl_flair.mixture.MixtureSearchConfig
    epsilon: ${flair.epsilon}
    max_episodes: 2700  # the reference: 900 random weights x 3 repeats
    mix_repeats: 3
    num_envs: 30      # reference 9 episodes per round; 30 steps faster, same candidates
    strategy: reference
    seed: ${seed}
    horizon: null
    protocol: null
    k: 3
    kl_processes: null
    device: cpu
  airl:  # recipes/config/airl/lunar_lander.yaml (reference airl_itrs 1000)
    iterations: 300
    train_horizon: null
    disc_steps: 10
    disc_batch: 32
    disc_lr: 0.001
    l2_strategy: 0.01
    gamma_d: 1.0
    terminal_next_value: zero_obs
    terminal_key: terminated
    reward_hidden: [32, 32]
    policy_hidden: [32, 32]
    init_log_std: -0.5
    fusion_capacity: 100000
    fusion_fraction: 0.5
    select_by: kl
    policy_ema: 0.0
    bc_coeff: 0.0
    bc_batch: 256
    std_from: ppo      # or bc: the action std from the BC term alone (needs bc_coeff > 0)
    eval_every: 10
    eval_episodes: 3
    checkpoint_every: 10
    ppo:
      num_envs: 20
      epochs: 10
      minibatch_size: 500
      lr: 0.0003
      gamma: 0.99
      lmbda: 0.98
      clip_epsilon: 0.2
      entropy_coeff: 0.0
      critic_coeff: 0.5
      max_grad_norm: 0.5
      value_hidden: [64, 64]
      normalize_advantage: true
  msrd:  # recipes/config/msrd/lunar_lander.yaml
    epochs: 20
    train_horizon: null
    disc_steps: 10
    disc_batch: 32
    disc_lr: 0.001
    task_lr: 0.0001
    l2_strategy: 0.01
    l2_task: 0.0001
    gamma_d: 1.0
    terminal_next_value: zero_obs
    terminal_key: terminated
    bcd: true
    bcd_steps: 10
    bcd_batch: 8
    bcd_lr: 0.0001
    bcd_form: log
    bcd_weight_floor: 0.001
    reward_hidden: [32, 32]
    policy_hidden: [32, 32]
    init_log_std: -0.5
    fusion_capacity: 100000
    fusion_fraction: 0.5
    eviction: fifo
    batched_collection: true
    normalize_reward_inputs: true
    eval_every: 10
    eval_episodes: 3
    checkpoint_every: 10
    keep_best: true
    select_by: kl
    policy_ema: 0.0
    bc_coeff: 0.0
    bc_batch: 256
    std_from: ppo      # or bc: the action std from the BC term alone (needs bc_coeff > 0)
    ppo:
      num_envs: 20
      epochs: 10
      minibatch_size: 500
      lr: 0.0003
      gamma: 0.99
      lmbda: 0.98
      clip_epsilon: 0.2
      entropy_coeff: 0.0
      critic_coeff: 0.5
      max_grad_norm: 0.5
      value_hidden: [64, 64]
      normalize_advantage: true
defaults:
  - _self_
  - override hydra/help: flair   # --help: hydra/help/flair.yaml next to this file
hydra:
  run:
    dir: ${out_dir}
  job:
    chdir: false
