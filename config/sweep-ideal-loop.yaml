# hydrarc-sweep config/sweep-ideal-loop.yaml: the study of config/sweep.yaml in the paper's ideal
# loop (docs/robustness.md, third study): each command acts at its own sample instant, no
# actuation delay, the baseline with the gains tuned for that loop (config/sim-ideal-loop.yaml).
# The same seed and box as config/sweep.yaml: sample k has the same plant in both studies, so
# the two tables compare the rig's one-period (on-sync) loop with the ideal one sample by sample.
seed: 20261215
samples: 150
scenarios: [fast-sine, point-to-point]
controllers: [arcd, arcs, drc, baseline]
plant_model: paper
sensors: ideal
base_config: sim-ideal-loop.yaml
parameters:
  mass_kg: {uniform: [50, 200]}
  bulk_modulus_factor: {uniform: [0.5, 1.5]}
  supply_factor: {uniform: [0.8, 1.2]}
  leakage_factor: {uniform: [0, 10]}
  coulomb_n: {uniform: [0, 100]}
  disturbance_n: {choice: [0, 196]}
stability:
  max_error_m: 1.0e-2
  final_max_error_m: 1.0e-3
  final_saturation_fraction: 0.1
