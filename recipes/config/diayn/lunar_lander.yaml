# DIAYN skills on LunarLanderContinuous. NOT run to completion on the 2-core box (budget):
# the DIAYN notes estimate 300-500k frames; this config is the starting point.
# Run: python recipes/diayn.py --config-name lunar_lander
# Training uses the *standard* protocol (episodes end at crash/rest, T<=500): under the reference
# protocol gymnasium pays +-100 per step after landing/crashing, which would swamp r_z.
# task_reward_weight 0.1: shaped Lunar rewards are O(1) per step and +-100 at the end, so
# 0.1·r_env keeps landing worth more than a skill's log N = 2.3 per step over ~30 steps, while
# r_z still dominates the per-step signal (DIAYN-sum, DIAYN_NOTES.md §4).
env: LunarLanderContinuous
seed: 0
out_dir: runs/diayn/lunar_lander/seed${seed}
resume: true
progress: true
threads: 1
demos:
  make: true
  repeats: 3
  horizon: 500
  seed: 2000
  out: null
diayn:
  n_skills: 10
  total_frames: 300000
  num_envs: 10
  frames_per_batch: 200
  train_horizon: 500
  protocol: standard
  init_random_frames: 5000
  utd: 0.5
  batch_size: 256
  hidden: [128, 128]
  disc_hidden: [128, 128]
  obs_scale: null
  lr: 0.0003
  disc_lr: 0.0003
  gamma: 0.99
  tau: 0.005
  alpha: 0.1
  task_reward_weight: 0.1
  skill_reward_weight: 1.0
  eval_every: 50000
  eval_horizon: 500
  checkpoint_every: 10000
hydra:
  run:
    dir: ${out_dir}
  job:
    chdir: false
