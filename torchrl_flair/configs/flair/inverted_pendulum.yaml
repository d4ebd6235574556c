# FLAIR on InvertedPendulum: the shipped ip_stream (4 prototypes interleaved with 6 known
# mixtures of earlier ones, ground truth per demonstration) observed in its own order.
# Run: flair run inverted_pendulum             (or python recipes/flair.py)
#      flair run inverted_pendulum seed=1 flair.epsilon=0.8 stream.order=[3,7,5,6,0,8,1,9,4,2]
# `flair run inverted_pendulum --help` / `python recipes/flair.py --help` explain every knob.
env: InvertedPendulum
seed: 0
out_dir: runs/flair/inverted_pendulum/seed${seed}
resume: true          # continue from out_dir/checkpoint.pt after the last finished demonstration
progress: true
threads: 1
stream:
  path: ip_stream     # a DemonstrationSet folder, a shipped set's name, or an authors' .pkl
  order: null         # demonstration indices in arrival order (null: the set's order)
  limit: null         # observe only the first `limit` of them (null: all)
  horizon: null       # .pkl only: T (null: the env's reference T)
  repeats: 3          # .pkl only: trajectories per demonstration
evaluation:
  enabled: true
  episodes: 10        # rollouts per demonstration (the reference's 10)
  seed: 0
  pooled_kl: false
  test_trajectories: ip_test_trajectories   # set for the task-reward correlation (null: skip)
report: true          # write out_dir/report.md + PNGs at the end
flair:
  epsilon: 1.0        # KL threshold ε (the reference's IP default)
  start_msrd: 3       # the MSRD phase runs once there are this many strategy slots (reference 3)
  use_action_fit: true    # fit the mixture weights to the demo's actions first (no episodes)
  train_candidate: when_needed  # or always: also train (and record) the candidate below ε
  msrd_after: new_strategy      # or every_demonstration (the reference: new_strategy)
  checkpoint_every: 10
  eval_episodes: 0     # per-decision evaluation rollouts (0: off; the run evaluates at the end)
  action_fit_steps: 1500
  action_fit: joint   # refine prototype copies with the weights: ip_stream worst L1 0.37 -> 0.15
  joint_fit:          # torchrl_flair.mixture.JointFitConfig
    steps: 1500
    lr: 0.0003
    weight_lr: 0.05
    anchor: 1.0
    batch: 1024
    max_mixtures: 10
  search_stop_floor: 2.0   # search on until KL <= min(eps, 2 x floor) (150 episodes at most)
  search:             # torchrl_flair.mixture.MixtureSearchConfig
    epsilon: ${flair.epsilon}
    max_episodes: 150 # GP search: matches the reference search's final KL at 60-75 episodes
    mix_repeats: 3    # (benchmarks/RESULTS.md, "Mixture search"); rllab: 10 000 vectors x 1
    num_envs: 30      # the rllab version's 30 vectorised envs
    strategy: gp
    seed: ${seed}
    horizon: null
    protocol: null
    k: 3
    kl_processes: null
    device: cpu
  airl:               # torchrl_flair.training.AIRLConfig: recipes/config/airl/inverted_pendulum.yaml
    iterations: 100   # 100 x 10 000 steps = 1 M env steps (reference airl_itrs 600); met the
    train_horizon: 250  # KL-within-2x and return-within-10% checks on 9 of 9 runs (RESULTS.md)
    disc_steps: 40
    disc_batch: 128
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
    normalize_reward_inputs: true
    keep_best: true
    select_by: kl
    policy_ema: 0.9
    bc_coeff: 0.1
    bc_batch: 256
    std_from: ppo      # or bc: the action std from the BC term alone (needs bc_coeff > 0)
    eval_every: 10
    eval_episodes: 3
    checkpoint_every: 10
    ppo:
      num_envs: 40
      epochs: 10
      minibatch_size: 500
      lr: 0.001
      gamma: 0.99
      lmbda: 0.98
      clip_epsilon: 0.2
      entropy_coeff: 0.0
      critic_coeff: 0.5
      max_grad_norm: 0.5
      value_hidden: [64, 64]
      normalize_advantage: true
  msrd:               # torchrl_flair.training.MSRDConfig: recipes/config/msrd/inverted_pendulum.yaml
    epochs: 20        # per MSRD phase (reference msrd_itrs 400, i.e. 4 M steps per strategy)
    train_horizon: 250
    disc_steps: 40
    disc_batch: 128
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
    eval_every: 5
    eval_episodes: 3
    checkpoint_every: 5
    keep_best: true
    select_by: kl
    policy_ema: 0.9
    bc_coeff: 0.1
    bc_batch: 256
    std_from: ppo      # or bc: the action std from the BC term alone (needs bc_coeff > 0)
    ppo:
      num_envs: 40
      epochs: 10
      minibatch_size: 500
      lr: 0.001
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
