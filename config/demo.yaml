# hydrarcd for `make demo` and the integration tests: the paper's sine with ARC(d), lockstep
# timing (deterministic, independent of the machine's speed), enabled without an operator frame.
# Everything not named here is the code default (= config/daemon.yaml): on-sync actuation, each
# command applied at the next SYNC, which lockstep makes exactly one period after its samples.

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

# The demo (and the tests) take plain OPERATOR_CMD frames on the bus: unauthenticated, anyone on
# the bus may send them. Never on a rig: config/daemon.yaml ignores them (docs/security.md).
operator_can:
  mode: plain

# A control socket only where one is named (--control-socket PATH; under systemd: the runtime
# directory); then only root and the user running the demo may command it (no group needed).
control:
  group: null
