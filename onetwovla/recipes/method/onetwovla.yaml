# OneTwoVLA (paper Sec. 3, Algorithm 1): one model decides at each query to reason ([BOR]) or act ([BOA]).
name: onetwovla
prefix_mode: reasoning                     # prefix = instruction + interaction + reasoning R in force
# +model.overrides.state_token=true puts s_t in the prefix too: the decision then sees a grasp that
# closed on nothing (where the demonstrations hold such failures), but on plain Hotpot it did not
# help and it reads a missed strainer grasp as the end of the task (docs/results.md).
# decision_state gives s_t to the decision alone (a small head at [EOP]; the prefix and the reasoning
# never see it), so a grasp that closed on nothing can start a reasoning without the reasoning
# learning to read a closed gripper as a finished task. Object rows hold no gripper, so without it
# the decision did not reason at a missed grasp (P([BOR]) 0.10 inside failure intervals, 0.11
# before them). With the recovery tasks' retry that names its plan step it recovered 63 of 103
# misses on hotpot_recovery and hotpot_regrasp (two training seeds each; 5 of 41 with neither option
# in the capability rerun) and was level on Hotpot and hotpot_hri (docs/results.md, "The proprio
# for the decision alone").
# decision_history gives that head the proprio history (t-5, t-1, t) instead of s_t alone, so it
# sees whether the robot stands or moves: on cocktail_two, where the gripper over a bottle it has just
# put back and the gripper on its way down to take it differ only in that, the second reasoning came
# at the bottle's return in 40 of 40 episodes against 11 of 40 and OneTwoVLA scored 18/40 against
# 7/40 (two training seeds each; flat 0/20); on Hotpot at 7,000 steps 32/40 against 24/40 and on
# hotpot_recovery 28/40 against 21/40, within the spread of training seeds (docs/results.md, "The
# proprio history for the decision"). On hotpot_hri from demonstrations without a missed grasp it
# reasoned where a place motion ends after a miss too: 14 false finishes over two seeds against 3,
# 26/40 against 29/40 with s_t alone (docs/results.md, "The four Hotpot tasks with the history");
# from the task file's demonstrations with missed grasps (hotpot_hri.yaml), 50/60 over three seeds.
# +model.overrides.decision_state=false restores the pi0 layout's decision (OneTwoVLAConfig's default);
# +model.overrides.decision_history=false the decision on s_t alone.
model_overrides: {decision_state: true, decision_history: true}
# "+model.overrides.reference_blank_columns=[x,y,z,yaw_sin,yaw_cos,tilt,held,grasp_dx,grasp_dy,grasp_dz]"
# leaves the pose and the columns measured from the gripper out of the reference rows (they keep
# which objects were visible and what they look like). On hotpot_regrasp it took OneTwoVLA from
# 1/20 to 5/20 and 6/20 (two training seeds; 9/24 and 12/26 misses recovered against 1/20), on
# Hotpot 34/40 against 30/40, but on hotpot_hri to 2/20 and 5/20 (the request carried out in 4 and
# 8 of 20) against 16/20 (19 of 19) with whole rows, so whole rows stay (docs/results.md, "The
# reference rows without their pose"). +sample.supervision.history_floor_at_reference=false trains
# on the full proprio history (the authors' rule; it did not help beyond the spread of training seeds).
# flow_draws K: K flow-matching draws per sample beside one prefix pass (1, as pi0; in equal wall
# time on Hotpot 4 did not help: docs/results.md, "Several flow draws per sample").
loss: {decision_weight: 1.0, reasoning_weight: 1.0, flow_weight: 1.0, split_passes: true, flow_draws: 1}
# No [BOR] from the outdated R in acting intervals (the appendix's optional rule (e); the authors
# apply it where their cot.json has an outdated_content, our annotation gives every acting interval
# one). Where a later state looks like an earlier one it labels the same (observation, R) [BOR]
# and [BOA]: on cocktail_two OneTwoVLA scored 0/20 with it, 7/40 without (two training seeds); on
# Hotpot 81/120 without it against 61/120 with it over two training seeds (docs/results.md).
# +sample.supervision.use_outdated=true restores it.
# +sample.supervision.confirm_reasoning=0.05 trains 5% of the acting frames to restate the R in force
# (decision and actions unsupervised; not in the paper). On Hotpot at 7,000 steps it took the false
# finish after a missed strainer grasp away (0 of 60 episodes against 7 of 40) but not the miss:
# 16/20 and 11/20 over two training seeds against 10/20 and 12/20 (docs/results.md, "Runs of the
# main job"); on hotpot_recovery 5/20 and 18/20 against 8/20 and 13/20, the first going back from
# the failure's R to the R before the miss and restating it (docs/results.md), so it stays off.
supervision: {use_outdated: false}
policy:                                    # onetwovla.policy.PolicyConfig
  replan_every: 4                          # a new chunk every 0.2 s (appendix "Deployment")
  ensemble_k: 0.01                         # ACT's exponential weights
  max_consecutive_reasoning: 3
  act_after_unparseable: true              # the query after an unparseable reasoning acts on the R in force
  stop_at_repeated_field: true             # read generated R up to a repeated field label (a missed end token)
  hold_for_latency: false                  # true: stand still for the modelled reasoning latency
  unstick_after: 20                        # steps within 1 cm after which chunks are sampled at unstick_noise
  unstick_noise: 1.0
  gripper_split: 0.04                      # half the tasks' 8 cm opening: see below
# noise_scale 0: each chunk is the flow integrated from zero noise (as ACT decodes with a zero
# latent); 1.0 samples the learned distribution, as pi0 does. On Hotpot 0 left fewer missed grasps
# (docs/results.md). But a deterministic policy that proposes a hold at a still state sees that
# state again: on hotpot_hri it held over the pot after the human's answer to the end of the
# episode (four checkpoints 27/80; one 0/20 with 19 stalls). policy.unstick_after (above) samples
# the chunks at noise 1.0 once the robot has stayed in place 20 steps (the demonstrations: 7 at
# most): 64/80 on those checkpoints and 60/80 on four Hotpot ones, where 0 alone gave 60/80 and
# 0.5 everywhere 53/80 and 50/80 (docs/results.md, "Zero flow noise stalls OneTwoVLA where it held
# still"). method.policy.unstick_after=0 turns it off.
# gripper_split: a closed gripper stays closed while the two overlapping chunks disagree about it
# (one proposes it open, one closed), and opens once both say open; closing is the ensemble's mean
# as before. The mean of an open and a closed proposal is 4 cm, wider than every Hotpot ingredient
# plus the 6 mm slack that releases it: on hotpot_hri one new chunk proposing "open" a few steps
# after a grasp dropped the vegetable back on its plate, and the policy went on as if it had been
# put in. Evaluated on the same checkpoints and seeds: hotpot_hri 159/160 against 151/160
# (two training seeds, 80 episodes each; 0 false finishes against 6), hotpot_regrasp 22/40
# against 20/40 (docs/results.md, "A closed gripper opens only when the chunks agree").
# method.policy.gripper_split=null is the plain mean.
backend: {max_reasoning_tokens: 160, temperature: 0.0, noise_scale: 0.0}
timing: sequential                         # the robot stands still while it reasons
