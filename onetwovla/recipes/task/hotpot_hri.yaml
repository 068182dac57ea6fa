# Hotpot with human-robot interaction (paper Sec. 4.3): "Dip the beef for me.", then the human asks
# for another vegetable; the robot must ask which one and follow the answer.
id: hotpot_hri
name: Hotpot
dataset: ${root}/data/${task.id}
collect: {episodes: 150, seed: 0, failures: 0.0, interaction: 0.5}
env_kwargs: {}
eval_env_kwargs: {interaction: true}
required_fields: [scene, plan, history, next_step]
