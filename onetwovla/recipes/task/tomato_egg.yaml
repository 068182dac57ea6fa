# Tomato-Egg (paper Sec. 4.1-4.2): pour oil, tomato and egg, wait, scoop onto the plate; the oil
# bottle slips in 30% of the demonstrations and must be regrasped firmly.
# The trained policies' own failures here are lateral misses at the oil bottle (the gripper closes
# 2.6-4.5 cm beside it and lifts), which the env counts as failures with their own reasoning point.
# +env.miss_prob=0.3 puts such misses into the demonstrations (the bottle slides as the gripper comes
# down; "But the gripper closed beside the oil bottle.", then a regrasp where it lies now). It did not
# help: OneTwoVLA 3/20 and 7/20 (training seeds 0, 1) against 6/20 and 3/20 without, flat 4/20 both
# ways at seed 0 (docs/results.md, "TomatoEgg: the early reasoning comes at the policy's own missed
# grasp"). Nor did +env.bottle_spread=0.04 in the collection, sample.act_after_reasoning=true, or
# '+env.oil_place=[-0.15,0.08]' (collection and evaluation): OneTwoVLA 4-5/20, flat 2-5/20 (with
# +model.overrides.object_category_norm=true 9/20 and 5/20, one training seed). The first
# move towards the oil bottle is one mean move whatever its placement (benchmarks/first_move.py;
# docs/results.md, "TomatoEgg: the first move towards the oil bottle is one mean move").
id: tomato_egg
name: TomatoEgg
dataset: ${root}/data/${task.id}
collect: {episodes: 150, seed: 0, failures: 0.3, interaction: 0.0}
env_kwargs: {}
eval_env_kwargs: {slip_prob: 0.5}
required_fields: [scene, plan, history, next_step]
