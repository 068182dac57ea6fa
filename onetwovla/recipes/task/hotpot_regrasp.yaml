# Hotpot with missed ingredient grasps: in the demonstrations each ingredient's first grasp misses
# with p = 0.3 (it slides 3.5 cm as the gripper comes down; a "failure" reasoning, then a regrasp);
# in evaluation every first grasp misses, so each episode tests recovery from a missed grasp.
id: hotpot_regrasp
name: Hotpot
dataset: ${root}/data/${task.id}
collect: {episodes: 100, seed: 0, failures: 0.0, interaction: 0.0, env: {food_miss_prob: 0.3}}
env_kwargs: {}
eval_env_kwargs: {food_miss_prob: 1.0}
required_fields: [scene, plan, history, next_step]
