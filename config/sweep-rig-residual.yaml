# hydrarc-sweep config/sweep-rig-residual.yaml [--samples N] [--workers N]
#
# Study 1 (config/sweep.yaml: the same seed, box and criterion, so sample k is the same plant) with
# ARC(d) of parameter_set rig-residual only: its rows pair with the rig's and the baseline's of
# config/sweep.yaml's table (docs/robustness.md, "Issue 17, session 3").
seed: 20261215
samples: 1000                      # per scenario and controller
scenarios: [fast-sine, point-to-point]
controllers: [arcd]
plant_model: paper                 # the paper's eqs. (1)-(4) (two-chamber: the emulator's full model)
sensors: ideal                     # realistic: the emulator's sensor models (then sensor_noise_factor applies)
duration_s: null                   # the scenario's default length (4.5 s sine, 2 s point-to-point)
base:
  controller: {parameter_set: rig-residual}
parameters:                        # uniform | loguniform: [lo, hi]; choice | grid: [values]; value: v
  mass_kg: {uniform: [50, 200]}
  bulk_modulus_factor: {uniform: [0.5, 1.5]}
  supply_factor: {uniform: [0.8, 1.2]}
  leakage_factor: {uniform: [0, 10]}
  coulomb_n: {uniform: [0, 100]}
  disturbance_n: {choice: [0, 196]}  # the paper's 196 N, during 0 <= t < 1 s (base disturbance window)
stability:                         # a sample is stable when all hold (docs/robustness.md)
  max_error_m: 1.0e-2              # max |e1| over the run (control never lost)
  final_max_error_m: 1.0e-3        # max |e1| over the last second (not diverging at the end)
  final_saturation_fraction: 0.1   # share of the last second with the current at its limit
