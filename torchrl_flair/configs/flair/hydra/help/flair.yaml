# `flair run NAME --help` and `python recipes/flair.py --help`: what every knob of the FLAIR recipe
# means, then the current values. tests/test_cli.py checks that every key of the shipped flair
# configs is described here (a `section.*` line covers a whole section).
app_name: flair
header: |-
  flair: FLAIR, lifelong adaptive inverse RL from a stream of demonstrations (torchrl_flair).
  Each demonstration is explained as a mixture of the strategies learned so far, or becomes a new
  strategy trained with AIRL; rewards are refined with MSRD + BCD.
  Outputs in out_dir: checkpoint.pt (resumable), decisions.jsonl (one decision per line),
  metrics.json (final evaluation), report.md + PNGs, tb/ (tensorboard) and flair.log.
footer: |-
  Override any key as key=value (e.g. seed=1 flair.epsilon=0.8 stream.limit=4);
  `flair run lunar_lander` or --config-name lunar_lander picks another config; `flair run
  path/to/my.yaml` runs your own; --cfg job prints the composed config.
  Powered by Hydra (https://hydra.cc); --hydra-help shows Hydra's own options.
template: |-
  ${hydra.help.header}

  Usage: flair run NAME|PATH.yaml [key=value ...]
         python recipes/flair.py [--config-name NAME] [key=value ...]
  Shipped configs: inverted_pendulum, lunar_lander, bipedal_walker, dmc_cartpole.

  == Knobs ==
  env                  registry name of the environment (flair envs lists them)
  seed                 seed of the learner (networks, rollouts, searches)
  out_dir              output folder (also hydra's run dir: flair.log is written here)
  resume               continue from out_dir/checkpoint.pt when it exists, after the last
                       demonstration it finished; another stream (path, order) is refused
  progress             progress bars with ETA inside each long step (search, AIRL, MSRD)
  threads              torch intra-op threads (1 is fastest for these small MLPs)
  stream.path          the demonstrations, in arrival order: a DemonstrationSet folder, a
                       shipped set's name (flair datasets lists them) or an authors' .pkl file
  stream.order         the indices of the set to observe, in arrival order (null: 0..N-1; the
                       reference's IP order was [3, 7, 5, 6, 0, 8, 1, 9, 4, 2])
  stream.limit         observe only the first `limit` demonstrations of the order (null: all)
  stream.horizon       for a .pkl: T, the trajectory length (null: the env's reference T)
  stream.repeats       for a .pkl: R, trajectories per demonstration (the authors' 3)
  evaluation.enabled   evaluate after the last demonstration (writes metrics.json)
  evaluation.episodes  rollouts of exactly T steps per demonstration's mixture (reference 10)
  evaluation.seed      seed of the evaluation rollouts
  evaluation.pooled_kl also report the KL against the pooled rollouts (the learner's protocol)
  evaluation.test_trajectories  shipped set or folder of test trajectories with true rewards,
                       for the task-reward correlation (null: skip that metric)
  report               write report.md and its figures at the end (also `flair report out_dir`)
  flair.epsilon        KL threshold ε: a demonstration whose best mixture is within ε is a
                       mixture; otherwise a new strategy is trained and kept if its KL is lower
  flair.start_msrd     the MSRD phase (task + strategy rewards, BCD) runs after a new strategy
                       once there are at least this many strategy slots (reference 3)
  flair.use_action_fit fit the mixture weights to the demonstration's actions by maximum
                       likelihood before the KL search (no environment episodes)
  flair.train_candidate  when_needed: train the AIRL candidate only when the best mixture
                       misses ε (the reference); always: also train and record it below ε
  flair.msrd_after     new_strategy: the MSRD phase runs after a demonstration that made a
                       strategy (the reference); every_demonstration: after every one
  flair.checkpoint_every  AIRL iterations (and search rounds) between mid-demonstration
                       checkpoints of the learner
  flair.eval_episodes  rollouts of a per-decision evaluation stored in each decision (0: off)
  flair.action_fit_steps  Adam steps of the action-likelihood fit of the weights
  flair.action_fit     weights: fit the weights under the prototypes as they are; joint: fit
                       them with copies of the prototypes refined on all demonstrations so far
  flair.joint_fit.*    the joint fit: steps, lr, weight_lr, anchor, batch, max_mixtures
  flair.search_stop_floor  null: the search stops at ε; c: at min(ε, c × the demo's floor)
  flair.search.epsilon the search's early stop: stop as soon as a mixture's KL is below it
  flair.search.max_episodes  episode budget of one mixture search (must cover M one-hots)
  flair.search.mix_repeats   rollouts per candidate weight vector (Garage 3, rllab 1)
  flair.search.num_envs      episodes per search round (a multiple of mix_repeats)
  flair.search.strategy      reference (one-hots then uniform random vectors, the authors'),
                       gp (Gaussian-process search), cem (Dirichlet cross-entropy) or likelihood
  flair.search.seed    seed of the search
  flair.search.horizon steps per search rollout (null: the demonstration's T)
  flair.search.protocol  env protocol of the rollouts (null: the env's default)
  flair.search.k       neighbour index of the k-NN KL estimator (reference 3)
  flair.search.kl_processes  KL worker processes (null: automatic)
  flair.search.device  device of the search rollouts
  flair.airl.*         the AIRL training of a new strategy (torchrl_flair.training.AIRLConfig);
                       every key is explained by `python recipes/airl.py --help`
  flair.msrd.*         the MSRD + BCD phase (torchrl_flair.training.MSRDConfig; epochs is per
                       phase); every key is explained in docs/concepts/msrd_training.md
  Reference values are those of the authors' code (docs/original_implementation.md); where a
  config differs, its comment says why.

  == Current config ==
  $CONFIG
  ${hydra.help.footer}
