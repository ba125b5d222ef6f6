# hydrarc-sweep config/sweep-condition.yaml [--samples N] [--workers N]
#
# Issue 23's false-alarm study: "0 alarms over 1 000 sweep plants across the uncertainty box
# after commissioning on each". Each sample: the rig's default law (ARC(d), the rig's set) on a
# plant drawn from study 1's box (config/sweep.yaml without the disturbance) -- the two-chamber
# plant, realistic sensors, on-sync --, the physical-parameter estimator beside it as the daemon
# runs it (estimation.monitor: true), the baseline learnt on that plant in the first seconds of
# the `mixed` motion (20 s of the fast sine: complete after ~16.5 s), then the condition monitor
# for the rest (the slow sine, moves across the stroke, 4 and 8 rad/s sines, rests; 61.8 s in
# all). The plant never changes: every alarm is a false one (column `alarms`); the estimator's
# errors against the plant's truth per monitored quantity in the condition columns
# (docs/condition-monitoring.md). About 7-9 s of CPU per sample.
seed: 20261215
samples: 1000
scenarios: [mixed]
controllers: [arcd]
plant_model: two-chamber
sensors: realistic
duration_s: null                   # one cycle of the mixed motion (61.8 s)
base: {}
parameters:
  mass_kg: {uniform: [50, 200]}
  bulk_modulus_factor: {uniform: [0.5, 1.5]}
  supply_factor: {uniform: [0.8, 1.2]}
  leakage_factor: {uniform: [0, 10]}
  coulomb_n: {uniform: [0, 100]}
condition:
  commission_s: 30.0               # the monitor starts when the baseline is complete, at 30 s at the latest
  monitor: {}                      # the daemon's defaults (estimation.condition)
  baseline: {}                     # 15 s of valid estimates per quantity
