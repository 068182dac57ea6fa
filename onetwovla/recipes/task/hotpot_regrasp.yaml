# Hotpot with missed ingredient grasps: in the demonstrations each ingredient's first grasp misses
# with p = 0.3 (it slides 3.5 cm as the gripper comes down; a "failure" reasoning, then a regrasp);
# in evaluation every first grasp misses, so each episode tests recovery from a missed grasp.
# retry_step: plan -- the failure's next step names the plan step being retried (the appendix's
# retry(p_k)), so the regrasp is commanded as the first grasp was; the scene still says the grasp
# missed. With the paper's "Retract ... and try grasping again" (onetwovla-collect
# recipe=hotpot_regrasp +env.retry_step=retract) OneTwoVLA's retries followed the plate, not the
# food (docs/results.md, "A retry that names its plan step").
id: hotpot_regrasp
name: Hotpot
dataset: ${root}/data/${task.id}
collect: {episodes: 100, seed: 0, failures: 0.0, interaction: 0.0, env: {food_miss_prob: 0.3, retry_step: plan}}
env_kwargs: {}
eval_env_kwargs: {food_miss_prob: 1.0, retry_step: plan}
required_fields: [scene, plan, history, next_step]
# Near-field features of the offsets from the gripper for every method (as hotpot_hri's):
# OneTwoVLA 17/20 and 18/20 (training seeds 0, 1; 37/39 and 39/41 error streaks recovered) against
# 17/20 and 3/20 (33/36 and 12/27) from the same 100 demonstrations without them (docs/results.md,
# "Near-field features of the offsets from the gripper").
# +model.overrides.object_near_columns=[] with +model.overrides.object_near_scales=[] turns them off.
model_overrides:
  object_near_columns: [grasp_dx, grasp_dy, grasp_dz]
  object_near_scales: [0.01, 0.03, 0.1]
