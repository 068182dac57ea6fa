# Tomato-Egg (paper Sec. 4.1-4.2): pour oil, tomato and egg, wait, scoop onto the plate; the oil
# bottle slips in 30% of the demonstrations and must be regrasped firmly.
id: tomato_egg
name: TomatoEgg
dataset: ${root}/data/${task.id}
collect: {episodes: 150, seed: 0, failures: 0.3, interaction: 0.0}
env_kwargs: {}
eval_env_kwargs: {slip_prob: 0.5}
required_fields: [scene, plan, history, next_step]
