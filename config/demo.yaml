# hydrarcd for `make demo` and the integration tests: the paper's sine with ARC(d), lockstep
# timing (deterministic, independent of the machine's speed), enabled without an operator frame.
# Everything not named here is the default of config/daemon.yaml (see docs/daemon.md).

bus:
  interface: socketcan
  channel: vcan0

loop:
  timing: lockstep
  sensor_timeout_s: 0.5

controller:
  law: arcd

trajectory:
  name: sine

supervisor:
  auto_enable: true
