# Hotpot with human-robot interaction (paper Sec. 4.3): "Dip the beef for me.", then the human asks
# for another vegetable; the robot must ask which one and follow the answer.
# The demonstrations also miss an ingredient's first grasp with p = 0.3 (food_miss_prob, as in
# hotpot_regrasp: a "failure" reasoning, then a regrasp that names its plan step). Without misses
# the place motion alone marks a vegetable done there, and OneTwoVLA, whose decision reads the
# proprio history, reasoned at its end after a grasp that had closed on nothing and then claimed the
# task complete: 16/20 and 10/20 (training seeds 0, 1), 14 false finishes; with them 18/20 and
# 14/20, 5, and 18/20 at seed 2 (docs/results.md, "hotpot_hri with missed grasps in its
# demonstrations").
# onetwovla-collect recipe=hotpot_hri +env.food_miss_prob=0.0 collects without them.
# 30% of them also misalign the strainer grasp and retry it (failures: 0.3, as hotpot_recovery
# collects): OneTwoVLA 72/80 and 79/80 (training seeds 0, 1; 80 held-out episodes each), 6 false
# finishes, 26/29 error streaks recovered, against 71/80 and 77/80, 12, 7/17 without them
# (docs/results.md, "hotpot_hri with strainer failures in its demonstrations").
# onetwovla-collect recipe=hotpot_hri failures=0.0 collects without them.
id: hotpot_hri
name: Hotpot
dataset: ${root}/data/${task.id}
collect: {episodes: 150, seed: 0, failures: 0.3, interaction: 0.5, env: {food_miss_prob: 0.3, retry_step: plan}}
env_kwargs: {}
eval_env_kwargs: {interaction: true}
required_fields: [scene, plan, history, next_step]
# Near-field features of the offsets from the gripper for every method (OneTwoVLAConfig's
# object_near_columns / object_near_scales, as TomatoEgg's and GroundingSingle's): OneTwoVLA 18/20
# and 18/20 (training seeds 0, 1; 18/20 interactions handled each, 5 missed grasps in all) against
# 18/20 and 14/20 (18/20 and 14/19 handled, 27 misses at seed 1) from the same demonstrations
# (docs/results.md, "Near-field features of the offsets from the gripper").
# +model.overrides.object_near_columns=[] with +model.overrides.object_near_scales=[] turns them off.
model_overrides:
  object_near_columns: [grasp_dx, grasp_dy, grasp_dz]
  object_near_scales: [0.01, 0.03, 0.1]
