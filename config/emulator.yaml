# hydrarc-emulator: the emulated servo axis (encoder, pressure node, valve driver).
# Every key is optional; the values below are the defaults unless marked. Units are SI.
# Reference: docs/emulator.md. Unknown keys are rejected with their path.

bus:
  interface: socketcan          # any python-can interface (tests: virtual); --interface overrides
  channel: vcan0                # --channel overrides
  bitrate: 1000000

dbc: null                       # null: the profile's packaged DBC (profiles/native/hydrarc.dbc); relative: to this file

plant_model: two-chamber        # two-chamber | paper (the paper's reduced eqs. 1-4)
initial_position_m: 0.0         # piston position at start; x = 0 is mid-stroke

plant:                          # paper section-4 values; beta_e and volumes: docs/emulator.md
  mass_kg: 100.0
  ram_area_m2: 3.35e-4
  viscous_n_s_per_m: 20.0
  coulomb_n: 0.0
  stribeck_n: 0.0
  bulk_modulus_pa: 1.5e+9   # PyYAML: write exponents with a sign (1.5e9 is a string)
  volume_1_mid_m3: 6.6371681e-5   # V01 = V02 = 2 beta_e / 4.52e13 -> 4 beta_e / Vt = 4.52e13
  volume_2_mid_m3: 6.6371681e-5
  leakage_m5_per_n_s: 2.21e-14
  cd_w_over_sqrt_rho: 3.42e-5        # Cd w / sqrt(rho)
  supply_pa: 10342500.0
  tank_pa: 0.0
  valve_gain_m_per_a: 0.0324
  valve_tau_s: 0.00636
  current_max_a: 0.1
  position_min_m: -0.175
  position_max_m: 0.175
  vapour_pa: -9.8e+4            # gauge floor of the chamber pressures
  cavitation_pa: -5.0e+4        # below it the oil releases air/vapour; oil mass is conserved
  relief_pa: 12411000.0         # port relief valves to tank, cracking at 1.2 Ps
  null_underlap_m: 1.0e-5       # servovalve null leakage (equivalent underlap); 0: leak-free

sensors:
  seed: 0
  encoder: {resolution_m: 1.0e-7, velocity_output: true, velocity_resolution_mps: 2.0e-5, velocity_noise_mps: 0.0}
  pressure: {noise_pa: 2000.0, resolution_pa: 250.0, offset_p1_pa: 0.0, offset_p2_pa: 0.0, offset_supply_pa: 0.0}
  spool: {noise_m: 2.0e-7, resolution_m: 2.0e-7, offset_m: 0.0}

valve_driver:
  command_timeout_s: 0.012      # FAILSAFE when no valid VALVE_CMD for 12 periods: the daemon's watchdog_s (10 ms)
                                # + the longest interval between two commands (2 periods), so a stall below
                                # the watchdog never fails the valve safe (issue 19)
  max_counter_jump: 2           # one lost command frame tolerated
  failsafe_spool_offset_m: 0.0  # spool position held in FAILSAFE (0: null)
  apply_mode: on-sync           # on-sync: a command takes effect at the next SYNC (CANopen sync RPDO);
                                # on-receipt: when it arrives (then the daemon's loop.actuation on-receipt)

timing:
  mode: realtime                # realtime | lockstep; --timing overrides
  period_s: 0.001               # lockstep: plant advance per SYNC
  lockstep_wall_timeout_s: 0.25 # lockstep: fail-safe when the bus is silent this long (wall clock)
  command_delay_s: 0.0          # lockstep + apply_mode on-receipt: VALVE_CMD acts this long after its SYNC, < period_s

heartbeat_period_s: 0.1

scenario:                       # see docs/emulator.md; times are emulator seconds (lockstep: from the first SYNC)
  forces: []                    # e.g. - {kind: constant, force_n: 196.0, start_s: 0.0, end_s: 1.0}
  parameter_changes: []         # e.g. - {at_s: 5.0, mass_kg: 150.0}
  sensor_faults: []             # e.g. - {sensor: encoder, kind: dropout, start_s: 3.0, end_s: 3.02}
  valve_faults: []              # e.g. - {at_s: 9.0, cause: driver_internal}
  device_faults: []             # CANopen profile: e.g. - {at_s: 2.0, device: encoder, kind: heartbeat_stop}
  sdo_aborts: []                # CANopen profile: e.g. - {device: valve, index: 0x6043, subindex: 0, abort_code: 0x06090030}
