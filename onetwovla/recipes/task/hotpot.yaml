# Hotpot (paper Sec. 4.1): dip the beef and a vegetable, wait, lift the strainer. What lies in the
# strainer is hidden from the base camera, so progress has to be remembered.
id: hotpot
name: Hotpot
dataset: ${root}/data/${task.id}
collect:                                   # onetwovla-collect options
  episodes: 100
  seed: 0
  failures: 0.0                            # misaligned strainer grasps (recovery data)
  interaction: 0.0                         # "Could you also dip another vegetable for me?"
env_kwargs: {}
eval_env_kwargs: {}
required_fields: [scene, plan, history, next_step]
