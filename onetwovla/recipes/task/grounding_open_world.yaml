# Open-World visual grounding (paper Sec. 4.4): catalogue objects split into seen in robot data,
# seen only in vision-language data, and unseen.
id: grounding_open_world
name: GroundingOpenWorld
dataset: ${root}/data/${task.id}
collect: {episodes: 200, seed: 0, failures: 0.0, interaction: 0.0}
env_kwargs: {}
eval_env_kwargs: {}
required_fields: []
# The object tokens carry where the prefix names them (OneTwoVLAConfig.mention_tokens; the reasoning
# names its target first), and the near-field features of the offsets from the gripper, as in
# grounding_single.yaml. With both, benchmarks/open_world_grounding.py --train-minutes 22 lifted the
# target 13/20 and 14/20 (OneTwoVLA, training seeds 0 and 1) and 17/20 and 17/20 (OneTwoVLA-VL) among
# objects seen in robot data, 0/40 and 11/40 among those seen only in vision-language data; with the
# near-field features alone, 0/20 in every cell (docs/results.md, "Open-World grounding, every
# run"). object_mentions=false turns the first off.
object_mentions: true
model_overrides:
  object_near_columns: [grasp_dx, grasp_dy, grasp_dz]
  object_near_scales: [0.01, 0.03, 0.1]
supervision:                               # onetwovla.data.supervision.SupervisionConfig overrides
  grounding_pred_reasoning: 0.5            # learn [BOR] + the naming sentence from robot data too
                                           # (the authors' code: 0, reasoning from VL data only)
