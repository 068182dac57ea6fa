# @package _global_
# OneTwoVLA-VL (paper Sec. 3.3 and 4.4): OneTwoVLA co-trained with synthetic embodied-reasoning
# vision-language data. The trainer reads the synthetic shard set directly as a second source next
# to the task's robot dataset, and `sample.vl_ratio` of every batch is drawn from it ([BOR] +
# reasoning, no actions). Make the data first (num_objects and image_size as in the robot data):
#   onetwovla-synth-vl root=runs/data/vl num_samples=16000
# (a robot dataset that already holds vision-language episodes, written by
# `onetwovla-synth-vl merge_with=... merged=...`, trains with method.vl.data=null).
defaults:
  - /method/onetwovla@method               # everything else as OneTwoVLA
  - _self_

method:
  name: onetwovla_vl
  vl:
    data: ${root}/data/vl                  # onetwovla-synth-vl output (shard set), read directly
    limit: null                            # keep only the first N synthetic samples
    ratio: ${sample.vl_ratio}

sample:
  vl_ratio: 0.25                           # share of vision-language samples per batch
