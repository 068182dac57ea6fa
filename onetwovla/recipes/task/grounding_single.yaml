# Single-Env visual grounding (paper Sec. 4.4): four objects; instructions refer by name, spatial
# relation, attribute or semantic feature; the reasoning is one sentence naming the object.
id: grounding_single
name: GroundingSingle
dataset: ${root}/data/${task.id}
collect: {episodes: 200, seed: 0, failures: 0.0, interaction: 0.0, num_objects: 4}  # 4 rows: the 4 objects
env_kwargs: {}
eval_env_kwargs: {num_objects: 4}
required_fields: []
supervision:                               # onetwovla.data.supervision.SupervisionConfig overrides
  grounding_pred_reasoning: 0.5            # learn [BOR] + the naming sentence from robot data too
                                           # (the authors' code: 0, reasoning from VL data only)
