# hydrarc-sim --config config/sim-rig-residual-start.yaml: parameter_set rig-residual with the
# opt-in start-up window (controller.params.start_identification_s, docs/robustness.md "Issue 17,
# session 4"): for the first 30 ms after the start from theta_hat0, theta1 and theta2 are the motion
# residual filter's; on-sync (add --actuation on-receipt --delay 0 for the ideal loop).
controller:
  parameter_set: rig-residual
  start_identification_s: 0.03
