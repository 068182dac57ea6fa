# Reproduction of the paper's capability table in simulation (long, not run in CI):
#   onetwovla-reproduce                      # CPU, object tokens
#   onetwovla-reproduce model_size=tiny_pixels train_steps=30000  # pixels (GPU advised)
# OneTwoVLA vs flat vs dual-system on long-horizon planning (Hotpot, Cocktail, TomatoEgg), error
# recovery (Hotpot misaligned strainer grasp and missed ingredient grasps, TomatoEgg slip),
# interaction (Hotpot, Cocktail) and Single-Env grounding. Paper targets (real robot): long-horizon
# avg >= 85% and 25 points above flat; >= 80% of injected errors recovered; >= 95% of interactions
# handled; grounding >= 85% with flat <= 20%.
defaults:
  - _self_
  - override hydra/hydra_logging: disabled
  - override hydra/job_logging: disabled

root: runs/capabilities
tasks: [hotpot, cocktail, tomato_egg, hotpot_recovery, hotpot_regrasp, hotpot_hri, grounding_single]
methods: [onetwovla, flat, dual_system]
collect_workers: 2
collect_episodes: null                     # null: each task's collect.episodes
collect_cameras: auto                      # store camera frames: auto = only when the model reads pixels
                                           # (a dataset collected with frames resumes with them)
# Each run trains a fixed number of steps, so the study gives the same models on any machine and
# can be resumed on another day (OneTwoVLA ~23 min, flat ~17 min per run on one core of a 2-core VM).
# train_steps=null train_minutes=N sizes every run to N minutes of wall time instead.
train_steps: 12000
train_minutes: null
train_overrides: [train.batch_size=16, train.val_every=250, train.checkpoint_every=250]
eval_episodes: 20
eval_videos: 1
eval_overrides: []                         # e.g. ["+eval.torch_seed=1"] (another draw of the flow noise); reports of other settings are redone
model_size: tiny
max_parallel: 2                            # child processes at once (one torch thread each)

hydra:
  run:
    dir: .
  output_subdir: null
