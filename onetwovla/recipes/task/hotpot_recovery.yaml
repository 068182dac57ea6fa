# Hotpot with injected strainer-grasp failures (paper Sec. 4.2): 30% of the demonstrations recover
# from a misaligned grasp; every evaluation episode has the failure. The failure's next step names
# the plan step being retried (retry_step: plan, as in hotpot_regrasp.yaml);
# onetwovla-collect recipe=hotpot_recovery +env.retry_step=retract keeps the paper's wording.
# In half the failure demonstrations the regrasp misses too (misalign_repeat_prob), so the data
# shows what follows a second miss: another failure's reasoning and retry, not the lift.
id: hotpot_recovery
name: Hotpot
dataset: ${root}/data/${task.id}
collect: {episodes: 150, seed: 0, failures: 0.3, interaction: 0.0, env: {retry_step: plan, misalign_repeat_prob: 0.5}}
env_kwargs: {}
eval_env_kwargs: {misalign_prob: 1.0, retry_step: plan}
required_fields: [scene, plan, history, next_step]
