# Train / evaluate one method on one task: any task file pairs with any method file.
#   onetwovla-train task=hotpot method=flat
#   onetwovla-eval  task=hotpot method=flat eval.episodes=20
# Pixels instead of object tokens: model.size=tiny_pixels (the paper's path; slow on CPU).
defaults:
  - task: hotpot
  - method: onetwovla
  - _self_
  - override hydra/hydra_logging: disabled
  - override hydra/job_logging: disabled

root: runs                                 # everything of a study lives under here
run_dir: ${root}/${task.id}/${method.name}
threads: 1                                 # torch threads (two cores: two runs side by side)
tokenizer: phrase                          # phrase: byte BPE merging across words (short sequences); word
vocab_size: 1024                           # tokenizer built from the dataset's texts
object_names: false                        # object tokens carry their category name's text embedding
                                           # (the tokenizer keeps catalogue names whole); README "Notes on choices"
object_mentions: null                      # object tokens carry where the prefix names them (instruction line,
                                           # first or later after it); null: the task file's (README "Notes on choices")
val_fraction: 0.1                          # episodes held out for the validation loss

model:
  size: tiny                               # tiny (object tokens, CPU) | tiny_pixels (2 cameras, CNN+FiLM) | pi0
  overrides: {}                            # any OneTwoVLAConfig field

sample:                                    # onetwovla.data.samples.SampleConfig
  action_horizon: 8                        # 0.4 s chunks at 20 Hz (authors: 16 with pi0)
  max_prefix_len: 192
  max_suffix_len: 160
  context_scene: false                     # the prefix's R without its scene description (README, "Notes on choices")
  context_plan: true                       # false: the prefix's R without its plan (history, next step, dialogue)
  reasoning_frame_weight: 1.0              # >1: frames of reasoning intervals drawn that many times as often
  failure_frame_weight: 1.0                # >1: the acting frames after a failure's reasoning (the retry) likewise
  act_after_reasoning: false               # true: a reasoning interval's still frames learn the chunk from its end

train:                                     # onetwovla.train.TrainConfig (CPU-sized; authors: TrainConfig.authors())
  steps: 3000
  batch_size: 32
  lr: 1.0e-3
  warmup_steps: 100
  grad_clip: 1.0
  ema_decay: 0.99
  log_every: 10
  val_every: 200
  val_batches: 4
  checkpoint_every: 200
  time_limit_s: null
  time_budget_s: null                      # size the run to this wall time (measured speed)
  logger: csv

eval:
  episodes: 20
  num_envs: 2
  videos: 2
  seed_base: 1000000                       # held out: collection seeds are excluded automatically
  max_steps: null
  out_dir: null                            # where the report and videos go; null: <run_dir>/eval

hydra:
  run:
    dir: .
  output_subdir: null
