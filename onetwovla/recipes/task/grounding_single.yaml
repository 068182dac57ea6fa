# Single-Env visual grounding (paper Sec. 4.4): four objects; instructions refer by name, spatial
# relation, attribute or semantic feature; the reasoning is one sentence naming the object.
id: grounding_single
name: GroundingSingle
dataset: ${root}/data/${task.id}
collect: {episodes: 200, seed: 0, failures: 0.0, interaction: 0.0, num_objects: 4}  # 4 rows: the 4 objects
env_kwargs: {}
eval_env_kwargs: {num_objects: 4}
required_fields: []
# Near-field features of the offsets from the gripper for every method (OneTwoVLAConfig's
# object_near_columns / object_near_scales: tanh(offset / s) at 1, 3 and 10 cm): OneTwoVLA 13/20
# at training seeds 0 and 1 against 8/20, its first closes a median 1.6 cm from the grasp point
# against 2.5; flat 12/20 at seed 0 against 11/20 (docs/results.md, "Near-field features of the
# offsets from the gripper"). +model.overrides.object_near_columns=[] with
# +model.overrides.object_near_scales=[] turns them off.
model_overrides:
  object_near_columns: [grasp_dx, grasp_dy, grasp_dz]
  object_near_scales: [0.01, 0.03, 0.1]
supervision:                               # onetwovla.data.supervision.SupervisionConfig overrides
  grounding_pred_reasoning: 0.5            # learn [BOR] + the naming sentence from robot data too
                                           # (the authors' code: 0, reasoning from VL data only)
