# @package _global_
# OneTwoVLA-VL (paper Sec. 3.3 and 4.4): OneTwoVLA co-trained with synthetic embodied-reasoning
# vision-language data. The robot episodes and the synthetic images share one dataset folder
# (onetwovla.vl.export.merge_into_dataset), and `sample.vl_ratio` of every batch is drawn from the
# vision-language episodes ([BOR] + reasoning, no actions). Make the data first:
#   onetwovla-synth-vl root=runs/data/vl merge_with=runs/data/<task id> merged=runs/data/<task id>_vl
defaults:
  - /method/onetwovla@method               # everything else as OneTwoVLA
  - _self_

method:
  name: onetwovla_vl
  vl:
    data: ${root}/data/vl                  # onetwovla-synth-vl output (shard set)
    ratio: ${sample.vl_ratio}

task:
  dataset: ${root}/data/${task.id}_vl      # robot + vision-language episodes (merged folder)

sample:
  vl_ratio: 0.25                           # share of vision-language samples per batch
