# Open-World visual grounding (paper Sec. 4.4): catalogue objects split into seen in robot data,
# seen only in vision-language data, and unseen.
id: grounding_open_world
name: GroundingOpenWorld
dataset: ${root}/data/${task.id}
collect: {episodes: 200, seed: 0, failures: 0.0, interaction: 0.0}
env_kwargs: {}
eval_env_kwargs: {}
required_fields: []
supervision:                               # onetwovla.data.supervision.SupervisionConfig overrides
  grounding_pred_reasoning: 0.5            # learn [BOR] + the naming sentence from robot data too
                                           # (the authors' code: 0, reasoning from VL data only)
