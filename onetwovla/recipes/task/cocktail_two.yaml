# Cocktail cut to two pours per recipe (six bottles on the shelf), with the gripper carried back to
# its rest pose between pours: the observation after the first pour is the one before it, so which
# bottle comes next can only be remembered (the paper's case for reasoning, Sec. 4.1). ~200 frames
# per demonstration where Cocktail takes 250-350.
id: cocktail_two
name: Cocktail
dataset: ${root}/data/${task.id}
collect: {episodes: 150, seed: 0, failures: 0.0, interaction: 0.0, env: {pours: 2, rest_between_pours: true}}
env_kwargs: {pours: 2, rest_between_pours: true}
eval_env_kwargs: {pours: 2, rest_between_pours: true}
required_fields: [scene, plan, history, next_step]
