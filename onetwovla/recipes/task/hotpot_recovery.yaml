# Hotpot with injected strainer-grasp failures (paper Sec. 4.2): 30% of the demonstrations recover
# from a misaligned grasp; every evaluation episode has the failure.
id: hotpot_recovery
name: Hotpot
dataset: ${root}/data/${task.id}
collect: {episodes: 150, seed: 0, failures: 0.3, interaction: 0.0}
env_kwargs: {}
eval_env_kwargs: {misalign_prob: 1.0}
required_fields: [scene, plan, history, next_step]
