# OneTwoVLA (paper Sec. 3, Algorithm 1): one model decides at each query to reason ([BOR]) or act ([BOA]).
name: onetwovla
prefix_mode: reasoning                     # prefix = instruction + interaction + reasoning R in force
# +model.overrides.state_token=true puts s_t in the prefix too: the decision then sees a grasp that
# closed on nothing (where the demonstrations hold such failures), but on plain Hotpot it did not
# help and it reads a missed strainer grasp as the end of the task (docs/results.md).
# The reference rows (the object rows of the latest reasoning step) keep which objects were
# visible and what they look like, without their pose or the columns measured from the gripper:
# with the exact positions in the snapshot as well as in the current rows, OneTwoVLA's retries
# after a missed grasp recovered 1 of 20 misses on hotpot_regrasp, without them 9/24 and 12/26 (two
# training seeds; Hotpot 34/40 against 30/40; docs/results.md, "The reference rows without their
# pose"). +model.overrides.reference_blank_columns=[] keeps whole reference rows (the paper's
# reference images carry everything); a dataset whose object rows are not the simulator's names
# its columns by index. +sample.supervision.history_floor_at_reference=false trains on the full
# proprio history (the authors' rule; it did not help beyond the spread of training seeds).
model_overrides:
  reference_blank_columns: [x, y, z, yaw_sin, yaw_cos, tilt, held, grasp_dx, grasp_dy, grasp_dz]
# flow_draws K: K flow-matching draws per sample beside one prefix pass (1, as pi0; in equal wall
# time on Hotpot 4 did not help: docs/results.md, "Several flow draws per sample").
loss: {decision_weight: 1.0, reasoning_weight: 1.0, flow_weight: 1.0, split_passes: true, flow_draws: 1}
# No [BOR] from the outdated R in acting intervals (the appendix's optional rule (e); the authors
# apply it where their cot.json has an outdated_content, our annotation gives every acting interval
# one). Where a later state looks like an earlier one it labels the same (observation, R) [BOR]
# and [BOA]: on cocktail_two OneTwoVLA scored 0/20 with it, 7/40 without (two training seeds); on
# Hotpot 81/120 without it against 61/120 with it over two training seeds (docs/results.md).
# +sample.supervision.use_outdated=true restores it.
supervision: {use_outdated: false}
policy:                                    # onetwovla.policy.PolicyConfig
  replan_every: 4                          # a new chunk every 0.2 s (appendix "Deployment")
  ensemble_k: 0.01                         # ACT's exponential weights
  max_consecutive_reasoning: 3
  act_after_unparseable: true              # the query after an unparseable reasoning acts on the R in force
  stop_at_repeated_field: true             # read generated R up to a repeated field label (a missed end token)
  hold_for_latency: false                  # true: stand still for the modelled reasoning latency
# noise_scale 0: each chunk is the flow integrated from zero noise (as ACT decodes with a zero
# latent); 1.0 samples the learned distribution, as pi0 does. On Hotpot 0 left fewer missed grasps
# for both methods (docs/results.md).
backend: {max_reasoning_tokens: 160, temperature: 0.0, noise_scale: 0.0}
timing: sequential                         # the robot stands still while it reasons
