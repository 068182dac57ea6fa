# Tomato-Egg (paper Sec. 4.1-4.2): pour oil, tomato and egg, wait, scoop onto the plate; the oil
# bottle slips in 30% of the demonstrations and must be regrasped firmly.
# The trained policies' own failures here are lateral misses at the oil bottle (the gripper closes
# 2.6-4.5 cm beside it and lifts), which the env counts as failures with their own reasoning point.
# +env.miss_prob=0.3 puts such misses into the demonstrations (the bottle slides as the gripper comes
# down; "But the gripper closed beside the oil bottle.", then a regrasp where it lies now). It did not
# help: OneTwoVLA 3/20 and 7/20 (training seeds 0, 1) against 6/20 and 3/20 without, flat 4/20 both
# ways at seed 0 (docs/results.md, "TomatoEgg: the early reasoning comes at the policy's own missed
# grasp"). Nor did +env.bottle_spread=0.04 in the collection, sample.act_after_reasoning=true, or
# '+env.oil_place=[-0.15,0.08]' (collection and evaluation), 600 demonstrations, or the collection's
# perturb=0.005 (DART) or noise=0.005: OneTwoVLA 4-7/20, flat 2-6/20. The first
# move towards the oil bottle is one mean move whatever its placement (benchmarks/first_move.py;
# docs/results.md, "TomatoEgg: the first move towards the oil bottle is one mean move").
id: tomato_egg
name: TomatoEgg
dataset: ${root}/data/${task.id}
collect: {episodes: 150, seed: 0, failures: 0.3, interaction: 0.0}
env_kwargs: {}
eval_env_kwargs: {slip_prob: 0.5}
required_fields: [scene, plan, history, next_step]
# Object features standardised per category as well, for every method (OneTwoVLAConfig's
# object_category_norm): OneTwoVLA 9/20 and 8/20 (training seeds 0, 1) against 6/20 and 3/20
# without, flat 5/20 and 4/20 against 4/20 and 4/20 (docs/results.md, "TomatoEgg: the object
# features standardised per category"). +model.overrides.object_category_norm=false turns it off.
# And the near-field features of the offsets from the gripper (OneTwoVLAConfig's
# object_near_columns / object_near_scales: tanh(offset / s) at 1, 3 and 10 cm, where the
# standardised columns move a tenth of their spread over the centimetres of a grasp): the first
# move follows the bottle (tracking 0.29-0.42 against 0.04) and OneTwoVLA 9/20 and 11/20 (training
# seeds 0, 1) against 9/20 and 8/20, flat 5/20 and 4/20 as before (docs/results.md, "Near-field
# features of the offsets from the gripper"). +model.overrides.object_near_columns=[] with
# +model.overrides.object_near_scales=[] turns them off.
model_overrides:
  object_category_norm: true
  object_near_columns: [grasp_dx, grasp_dy, grasp_dz]
  object_near_scales: [0.01, 0.03, 0.1]
