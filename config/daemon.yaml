# hydrarcd: the ARC(d) controller daemon of the servo axis.
# This is the rig's file (realtime timing, 1 Mbit/s bus). Every key is optional; the values
# below are the code defaults. Units are SI. Unknown keys are rejected with their path (one line,
# exit 2). Reference: docs/daemon.md ("The loop").
# PyYAML: write exponents with a sign and a decimal point (1.0e+11; "1e11" would be a string).

bus:
  interface: socketcan          # any python-can interface (tests: virtual); --interface overrides
  channel: vcan0                # --channel overrides (a rig: can0, see docs/systemd.md)
  bitrate: 1000000              # ignored by socketcan (set with ip link)

dbc: null                       # null: the profile's packaged DBC (profiles/native/hydrarc.dbc); relative: to this file

loop:
  period_s: 0.001               # control period (the paper's 1 ms)
  timing: realtime              # realtime | lockstep (tests, VM stage); --timing overrides
  actuation: on-sync            # the valve driver applies VALVE_CMD at the next SYNC (CANopen sync RPDO;
                                # the emulator's valve_driver.apply_mode) | on-receipt (asynchronous driver)
  sensor_timeout_s: 0.5         # lockstep: wall-clock wait for a cycle's samples before it runs without them
  sample_window_s: 0.0008       # realtime: wait at most this long after SYNC for the cycle's samples
  command_guard_s: 5.0e-5       # realtime, on-sync: a driving VALVE_CMD not out this long before the next
                                # SYNC is withheld (the valve keeps the previous one; the law knows)
  spin_s: 0.0002                # realtime: busy-wait before each deadline (sleep in bus.recv before that); the
                                # loop's largest CPU cost (RT throttling at 95 % of a CPU): the idle wait's
                                # wake-up (timing wake_late_us) tells how much of it is needed
  max_start_late_s: 0.0004      # realtime: a SYNC later than this after its deadline is dropped (wait for the next)
  watchdog_s: 0.01              # realtime: a cycle starting this late -> SAFE (FaultCode WATCHDOG)
  duration_s: null              # null: run until SIGTERM/SIGINT; --duration overrides

controller:
  law: arcd                     # arcd | arcs | drc | baseline | iarc; --controller overrides
  iarc:                         # law iarc: ARC with theta from the physical-parameter estimator
    mode: integrated            # integrated: theta1, theta3 from the estimator, theta2 the law's; indirect: all three
    rate_limit_per_s: [2.0, 20.0, 1.0]   # largest change of each theta per second
    use_invalid: false          # feed estimates whose excitation is too low (false: the last valid one)
  keep_theta_hat: false         # keep theta_hat across re-enables (only if the load did not change)
  params:                       # hydrarc.daemon.control.ControllerParams (docs: daemon/control/params.py)
    # rig: the rig's design (docs/robustness.md) -- the paper's law for the sampled, delayed loop:
    # the delay predictor on the nominal plant, caps on the loop gains theta_hat1 K2, theta_hat3 K3,
    # K4 (300, 220, 200 1/s, with kp 300: a spool-loop gain Sigma <= 1020 1/s that keeps a margin
    # for a valve 30 % faster and a delay 0.5-1.5 periods), the disturbance box theta2 in [-3, 3]
    # m/s^2, a rate-limited estimate, a physical g3 guard. r1k: the paper's ARC(d) with the spec's
    # 1 kHz gains (§10.3); paper: as printed (needs ~0.1 ms); rig-residual: rig with theta2 from the
    # motion equation's one-step residual (2.2x the baseline under the 196 N force, less robust on
    # the two-chamber plant: docs/robustness.md). Any field below overrides the set.
    parameter_set: rig
    k2_per_s: 220.0
    k3_per_s: 220.0
    k4_per_s: 220.0
    eps2: 0.1
    eps3: 1.0e+6
    eps4: 1.0e+11
    theta_hat0: [1.5, 0.5, 0.7]
    delta_d_mps2: 2.0
    current_limit_a: 0.1        # the valve's rated current; every command is clamped to it
    # With loop.actuation on-sync (the default) the law computes each command for the state
    # predicted at the next SYNC, where the valve applies it: this must stay 0. With on-receipt
    # (a valve driver that applies commands when they arrive) set it to the measured delay from
    # the SYNC to the command taking effect (--timing-json cycle_us p50 + the VALVE_CMD frame
    # time, 80-95 us at 1 Mbit/s, + the driver's input latency; ~0.5 ms on a 1 Mbit/s bus), and
    # know that a delay that varies from cycle to cycle cannot be compensated (docs/daemon.md).
    delay_compensation_s: 0.0
    # ARC(d), opt-in (0: off): for this long after each start from theta_hat0, theta1 and theta2
    # come from the motion equation's one-step residual filter instead of theta_hat0's guess (with
    # rig-residual, 0.03: the fast sine's start 0.61x, under the 196 N force 1.17x; not the default:
    # docs/robustness.md "Issue 17, session 4"). Not with law iarc.
    start_identification_s: 0.0

trajectory:
  name: sine                    # sine | fast-sine | point-to-point | hold; --trajectory overrides
  params:
    sine: {amplitude_m: 0.05, omega_rad_s: 1.5707963267948966, offset_m: 0.0}      # paper fig. 2
    fast_sine: {amplitude_m: 0.05, omega_rad_s: 6.283185307179586, offset_m: 0.0}  # paper fig. 5
    point_to_point: {distance_m: 0.3, vmax_mps: 0.432, amax_mps2: 6.0}            # paper fig. 6
    filter_poles: [400.0, 60000.0, 4.0e+6, 1.0e+8]                                # (s + 100)^4, eq. (48)

sensors:
  velocity_source: encoder      # encoder: ENCODER_Velocity when VelocityValid; estimator: from position
  max_counter_jump: 2           # alive-counter step accepted (one lost frame in a row)
  velocity:                     # VelocityObserver: Kalman filter on position + load pressure
    encoder_resolution_m: 1.0e-7
    acceleration_noise_mps2: 0.03
    bias_rate_mps3: 1.0
    use_pressure_model: true
  spool:                        # SpoolEstimator: valve model on the applied current, VALVE_STATUS every 5th cycle
    valve_gain_m_per_a: 0.0324
    valve_tau_s: 0.00636
  frozen_encoder:               # a stuck encoder (good frames, frozen position) -> SAFE, ENCODER_FROZEN:
    cycles: 6                   # this many fresh samples in a row with the same position ... (0: off)
    current_fraction: 0.1       # ... while the command in effect was >= this fraction of current_limit_a

supervisor:
  sensor_timeout_cycles: 12     # ENCODER/PRESSURE missing longer -> SAFE: the loop watchdog (watchdog_s, 10
                                # cycles) plus the node's first answer after its silence and its catch-up (a
                                # stalled node answers the newest SYNC only after integrating the periods it
                                # missed, up to a period late), so a node silent through a stall below the
                                # watchdog is ridden through (issue 19)
  valve_status_timeout_cycles: 20
  e2e_window_cycles: 1000       # E2E error budget: at most e2e_budget errors in this sliding window
  e2e_budget: 10
  position_min_m: -0.17         # soft limits
  position_max_m: 0.17
  pressure_max_pa: 13.5e+6
  supply_min_pa: 6.0e+6
  enable_low_cycles: 3          # Enable 0 commands before the rising edge
  valve_enable_grace_cycles: 25
  auto_enable: false            # true: READY -> TRACKING without an operator ENABLE (demo, tests)

telemetry:                      # null: the DBC's GenMsgCycleTime; 0: not sent
  tracking_period_s: null       # TELEM_TRACKING, 10 ms
  theta_period_s: null          # TELEM_THETA, 50 ms
  status_period_s: null         # TELEM_STATUS, 50 ms
  heartbeat_period_s: null      # HB_HYDRARCD, 100 ms (CANopen: > 0 and < the valve's heartbeat consumer time)
  estimates_period_s: null      # TELEM_ESTIMATES_A and _B, 100 ms, while the estimator runs

estimation:                     # physical-parameter estimator + condition warnings (docs/condition-monitoring.md)
  monitor: true                 # run beside any law (iarc runs it regardless); warnings only, never a SAFE
  baseline_file: auto           # auto: $STATE_DIRECTORY/baseline.json (StateDirectory=hydrarc); null: not stored
  baseline:
    valid_time_s: 15.0          # commissioning: valid time averaged into each baseline value [s]
  condition:                    # hydrarc.daemon.identification.MonitorParams
    method: dwell               # dwell (outside the band for dwell_s) | cusum
    air_in_oil: {band_rel: 0.2, dwell_s: 3.0, clear_s: 10.0}     # effective bulk modulus down
    leakage: {band_rel: 1.0, band_abs: 3.0e-14, dwell_s: 3.0}    # internal leakage up [m^5/(N s)]
    load_changed: {band_rel: 0.15, dwell_s: 3.0}                 # mass, either way
    friction: {band_rel: 0.3, band_abs: 40.0, dwell_s: 3.0}      # b v + Fc tanh(v/vc) at the reference speed, up [N]
    friction_reference_mps: 0.05
  estimator:                    # hydrarc.daemon.identification.EstimatorParams (what the estimator takes as known)
    plant:                      # the rig's geometry and valve (the emulator's values by default); ram_area_m2,
                                # cd_w_over_sqrt_rho, coulomb_vc_mps and the volumes (total_volume_m3 / 2 each)
                                # follow controller.params.plant where it sets them; a value here wins
      null_underlap_m: 1.0e-5   # the valve's null leakage as an equivalent underlap
      volumes: position         # V0i +- A x (a real cylinder) | constant (the paper's reduced model)
    pressure_source: chambers   # chambers: P1 and P2 | load: PL and the supply only

realtime:                       # optional; each refused setting is one warning, the daemon carries on
  sched_fifo_priority: null     # e.g. 80 (CAP_SYS_NICE or LimitRTPRIO)
  cpu_affinity: []              # e.g. [1]
  mlockall: false
  gc_freeze: false
  gc_disable: false
  cpu_latency_us: null          # e.g. 0: PM QoS, idle CPUs poll (/dev/cpu_dma_latency; docs/systemd.md §4)

control:                        # the local control socket of hydrarcctl (docs/security.md)
  socket_path: auto             # auto: $RUNTIME_DIRECTORY/control.sock when systemd gives a RuntimeDirectory=
                                # (hydrarcd.service: /run/hydrarc/control.sock), none otherwise; a path; null: none.
                                # --control-socket overrides
  socket_mode: "0660"           # octal, quoted; owner (the daemon) and the group may connect
  group: hydrarc                # members may command the axis (and root, and the daemon's user); null: only those
  max_clients: 8                # connections served at once; more are refused
  idle_timeout_s: 10.0          # a connection that sends nothing this long is closed

operator_can:                   # OPERATOR_CMD frames on the CAN bus (docs/security.md)
  mode: ignore                  # ignore: counted, never acted upon -- any local process can send CAN frames,
                                # so the rig takes commands from the control socket only.
                                # plain: acted upon as received (demo, tests). authenticated: only with a valid
                                # OPERATOR_AUTH (truncated AES-128-CMAC + freshness, AUTOSAR SecOC style); then set
                                # key_file or key_credential (LoadCredential=), and freshness_file
  key_file: null                # 16 raw bytes or 32 hex digits, not readable by others
  key_credential: null          # e.g. operator-cmac.key: read from $CREDENTIALS_DIRECTORY
  freshness_file: null          # e.g. /var/lib/hydrarc/operator-freshness (StateDirectory=hydrarc)
  auth_timeout_s: 0.05          # OPERATOR_AUTH must follow its OPERATOR_CMD within this time
  alarm_failures: 5             # this many authentication failures (bad MAC, replay) ...
  alarm_window_s: 1.0           # ... within this time raise the alarm (log, TELEM_STATUS_AuthAlarm)
  alarm_clear_s: 60.0           # it clears after this long without a failure

devices:                        # docs/canopen.md
  profile: native               # a device profile (profiles/): native, the E2E contract | canopen: CiA 408/406/404
                                # (config/daemon-canopen.yaml); the old name hydrarc is read as native
  canopen:                      # used with profile canopen; the DBC default is then profiles/canopen/canopen-rig.dbc
    daemon_node_id: 1           # the daemon's heartbeat 0x700 + id, watched by the valve (0x1016:01)
    valve_node_id: 16           # CiA 408 servovalve; COB-IDs must match the DBC (checked, exit 2)
    encoder_node_id: 32         # CiA 406 linear encoder
    pressure_node_id: 48        # CiA 404 pressure transducer
    heartbeat_producer_ms: 100  # 0x1017 written to every device
    valve_heartbeat_consumer_ms: 250   # the valve's fault reaction when the daemon's heartbeat stops
    valve_status_every_n_sync: 5       # valve TPDO1 transmission type
    valve_device_mode: 1        # 0x6042: setpoint via bus
    valve_control_mode: 2       # 0x6043: spool position, closed loop
    sync_counter_overflow: 240  # SYNC counter 1..240
    sdo_timeout_s: 0.5          # SDO answer timeout at start-up
    operational_timeout_s: 1.0  # after NMT start: heartbeats OPERATIONAL within this (>= 3 heartbeat periods)
    valve_rated_stroke_m: 0.00324      # spool at 100 % setpoint (0x6311 = 16384)
    valve_eds: null             # the vendor's EDS file of each device (relative: to this file); null: the
    encoder_eds: null           # packaged profiles/canopen/eds/ (the emulated devices'). Checked at start-up:
    pressure_eds: null          # every object the start-up writes or the PDOs map must be in it (exit 2)

log_level: info                 # debug | info | warning | error
