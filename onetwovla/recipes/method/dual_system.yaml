# Dual-system baseline (paper Sec. 4.1, after Hi Robot): System Two (the OneTwoVLA model of the same
# task, queried in reasoning mode only) every `call_every` steps, its answer arriving after the
# modelled latency; System One (trained here, prefix = instruction + next-step command) keeps acting
# on the latest, possibly stale, command.
name: dual_system
prefix_mode: next_step
reasoner_run: ${root}/${task.id}/onetwovla
# System One is pi0 with a command: the proprio reaches its action expert only, no reference frame
model_overrides: {state_token: false, use_reference: false}
loss: {decision_weight: 1.0, reasoning_weight: 1.0, flow_weight: 1.0, split_passes: true, flow_draws: 1}
policy:
  method: dual_system
  replan_every: 4
  ensemble_k: 0.01
  gripper_split: 0.04                      # a closed gripper opens once every overlapping chunk says open (onetwovla.yaml)
dual: {call_every: 20, min_latency_steps: 1}
backend: {max_reasoning_tokens: 160, noise_scale: 0.0}   # System One: the flow from zero noise (not measured at other scales; see onetwovla.yaml)
timing: parallel
