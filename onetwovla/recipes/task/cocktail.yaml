# Cocktail (paper Sec. 4.1, 4.3): three recipes of 3-4 pours among look-alike bottles; with
# interaction the robot must ask which cocktail, or handle the orange -> lemon vodka interruption.
id: cocktail
name: Cocktail
dataset: ${root}/data/${task.id}
collect: {episodes: 150, seed: 0, failures: 0.0, interaction: 0.3}
env_kwargs: {}
eval_env_kwargs: {}
required_fields: [scene, plan, history, next_step]
