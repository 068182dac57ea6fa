# The main job (onetwovla-main): collect demonstrations of one task, train the tiny OneTwoVLA and the
# flat baseline side by side (one core each), evaluate both on held-out seeds, print the table.
# Observation mode: object tokens (what learns in minutes on a CPU); model.size=tiny_pixels for pixels.
defaults:
  - task: hotpot
  - _self_
  - override hydra/hydra_logging: disabled
  - override hydra/job_logging: disabled

root: runs/main
methods: [onetwovla, flat]
collect:
  episodes: 100
  workers: 2
  cameras: auto                            # store camera frames: auto = only when the model reads pixels
train_minutes: 16                          # wall-time budget of each training run (both run at once), at most:
                                           # a fast machine trains what the job bound leaves, up to this
job_minutes: 19                            # bound on the whole job (null: off): training gets what is left
eval_reserve: 3.0                          # after collection, less an evaluation reserve: every episode run to
                                           # its step limit, each step this many times the flat baseline's
                                           # evaluation step, measured here by two probes side by side
                                           # (onetwovla.eval.probe). In thirteen main jobs the evaluation
                                           # took 1.2-2.4x what the limit costs at the probe's step
probe_steps: 256                           # env steps per probe env: 64 read 7.8-13.0 ms on one VM, 256 read
                                           # 7.0-8.1 ms (its start-up spread over more steps; ~5 s longer)
train_steps: null                          # a fixed step count instead (the same models on any machine)
# train.steps is a ceiling only: the wall-time budget decides (20000 bound flat on a fast 2-core VM)
train_overrides: [train.batch_size=16, train.val_every=250, train.checkpoint_every=250, train.steps=100000]
eval:
  episodes: 20
  videos: 2
  num_envs: 4                              # 0.78x the evaluation time of 2 envs (Hotpot, 2-core Xeon)
  max_steps: null                          # null: the task's own step limit (the reserve is sized by this)
eval_overrides: []
model_size: tiny
parallel: true                             # train (and evaluate) the methods at the same time

hydra:
  run:
    dir: .
  output_subdir: null
