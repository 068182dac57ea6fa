# Cocktail (paper Sec. 4.1, 4.3): three recipes of 3-4 pours among look-alike bottles; with
# interaction the robot must ask which cocktail, or handle the orange -> lemon vodka interruption.
id: cocktail
name: Cocktail
dataset: ${root}/data/${task.id}
collect: {episodes: 150, seed: 0, failures: 0.0, interaction: 0.3}
env_kwargs: {}
eval_env_kwargs: {}
required_fields: [scene, plan, history, next_step]
# Object features standardised per category and the near-field features of the offsets from the
# gripper, as the other long tasks have them (docs/results.md, "Cocktail: the missed grasp, and the
# near-field features"): OneTwoVLA 5/20 and 0/20 (training seeds 0, 1) against 3/20 and 0/20
# without, and no false finish where there were 17 and 1; the grasps land a median 1.4 cm from the
# grasp point instead of 2.1 cm, but a missed bottle still ends the episode. Flat 0/20 either way.
# +env.miss_prob=0.3 in the collection puts missed bottle grasps and their retries into the
# demonstrations; it did not help (OneTwoVLA 2/20 and 0/20, 17 and 19 false finishes).
model_overrides:
  object_category_norm: true
  object_near_columns: [grasp_dx, grasp_dy, grasp_dz]
  object_near_scales: [0.01, 0.03, 0.1]
