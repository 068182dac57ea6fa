# Flat VLA baseline (pi0 in the paper): same model class and data, prefix = instruction (+ human
# utterances), no decision token, no reasoning; always acts.
name: flat
prefix_mode: instruction
# pi0's layout, whatever the model default: the proprio reaches the action expert only, and no
# reference frame (pi0 has none; flat's would repeat the current frame)
model_overrides: {state_token: false, use_reference: false}
# flow_draws K: K flow-matching draws per sample beside one prefix pass (1, as pi0; in equal wall
# time on Hotpot 4 did not help: docs/results.md, "Several flow draws per sample").
loss: {decision_weight: 1.0, reasoning_weight: 1.0, flow_weight: 1.0, split_passes: true, flow_draws: 1}
policy:
  method: flat
  replan_every: 4
  ensemble_k: 0.01
  gripper_split: 0.04                      # a closed gripper opens once every overlapping chunk says open (onetwovla.yaml)
# the flow from zero noise (at 0.5 flat scored 17/20 on Hotpot against 18/20 at 0). OneTwoVLA's
# escape from a stall (+method.policy.unstick_after=20) left two flat checkpoints as they were: Hotpot
# 20/20, hotpot_recovery 8/20 with the same 2 stalls (docs/results.md).
backend: {noise_scale: 0.0}
timing: sequential
