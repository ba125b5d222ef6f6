# hydrarcd for `make demo` and the integration tests: the paper's sine with ARC(d), lockstep
# timing (deterministic, independent of the machine's speed), enabled without an operator frame.
# Everything not named here is the code default (= config/daemon.yaml, but for the rig's
# delay_compensation_s; see docs/daemon.md).

bus:
  interface: socketcan
  channel: vcan0

loop:
  timing: lockstep
  sensor_timeout_s: 0.5

controller:
  law: arcd
  params:
    # lockstep: the emulator applies VALVE_CMD at the sample instant (its timing.command_delay_s
    # is 0), so no transport delay to predict; keep this equal to command_delay_s if you set one
    delay_compensation_s: 0.0

trajectory:
  name: sine

supervisor:
  auto_enable: true
