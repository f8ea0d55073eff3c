# udssc-mainframe config for the default city (scenarios/udssc.yaml): 19 CAVs, all on this
# machine (127.0.0.1), CAV n listening on UDP port 6000 + n, status to port 6000.
#   udssc-mainframe --config examples/mainframe.yaml [--profiles DIR]
#   udssc-mainframe ctl --config examples/mainframe.yaml arm | start | stop | status
# Relative paths are relative to this file. Format: README section "Mainframe",
# wire protocol: docs/udp-protocol.md.

scenario: ../scenarios/udssc.yaml
# One vehicle-<id>.csv per CAV (docs/profiles.md), testbed scale, t = 0 at `ctl start`.
# Made by `udssc plan scenarios/udssc.yaml -o runs/plan` (runs/plan/baseline, runs/plan/optimal).
profiles: ../runs/plan/optimal
# After a profile's last sample: hold_speed (keep the final speed) or stop (brake at stop_decel).
end_of_profile: hold_speed
stop_decel: 0.12          # m/s², testbed (3 m/s² / 25)
rate_hz: 50               # trajectory packets per CAV per second
horizon_s: 2.0            # horizon span
sample_period_ms: 50      # horizon sample spacing: 41 samples
pose_max_age_ms: 100      # older poses go out with valid = 0
link_timeout_ms: 500      # no status for this long: link down
stop_burst: 5             # ticks of STOP sent to every CAV on SIGTERM
spin_ms: 3.0              # spin (not sleep) before each tick: ≤ 15 % of a core, lateness ≪ 1 ms
# One HMAC key per car, <key_dir>/cav-<id>.key (make them with
#   for i in $(seq 1 19); do udssc-mainframe keygen runs/keys/cav-$i.key; done
# each car holds only its own). cavs[].key_file overrides one car's key.
# Without keys, `insecure: true` runs unauthenticated (logged as a warning at start).
key_dir: ../runs/keys

status_bind: 127.0.0.1:6000              # trajectories leave from, and status arrives at, here
# `ctl` talks to the daemon here. The directory must belong to the daemon's user and be writable
# by nobody else (the daemon refuses /tmp): /run/udssc is made so by the systemd unit. Run by hand as
# an ordinary user, use a private directory, e.g. /run/user/1000/udssc/mainframe.sock.
control_socket: /run/udssc/mainframe.sock
log_dir: ../runs/mainframe               # poses.csv, status.csv, mainframe.jsonl

pose_source:
  type: vicon_udp          # vicon_udp | natnet | simulated | datastream (needs pyvicon-datastream)
  bind: 127.0.0.1:51001    # Tracker's UDP object stream; on the lab network the address of
                           # the interface that faces the Vicon PC
  # interface: eth1        # receive only on this interface (SO_BINDTODEVICE)
  name_pattern: "cav{id:02d}"  # Vicon object cav02 is vehicle 2
  # objects: {red_car: 2}  # explicit names override the pattern
  # server: 192.168.10.1:801   # datastream only
  # sources: [192.168.10.1]    # accept motion capture only from these hosts (docs/motion-capture.md)
  # frame_rate_hz: 100         # the capture system's frame rate: poses are stamped from frame numbers
  # latency_ms: 0              # capture to send inside the capture system
  # ports: 1                   # Tracker "Object Per Port": this many ports from bind's port
  # frame: {origin: [0.0, 0.0], rotation_deg: 0, flip: none, units: native}
  # offsets: {cav02: {forward: 0.0, left: 0.0, yaw_deg: 0}}
# pose_checks: {max_speed_mps: 1.5, max_accel_mps2: 6, noise_mm: 5}   # plausibility of each pose

# The route of each CAV defaults to its route in the scenario; key_file per CAV overrides key_dir.
# A human-driven car (driver: human in the scenario) is listed by its id alone, with no address
# and no key: tracked by motion capture, never sent a packet (docs/human-cars.md), e.g. {id: 20}.
cavs:
  - {id: 1, address: 127.0.0.1:6001}
  - {id: 2, address: 127.0.0.1:6002}
  - {id: 3, address: 127.0.0.1:6003}
  - {id: 4, address: 127.0.0.1:6004}
  - {id: 5, address: 127.0.0.1:6005}
  - {id: 6, address: 127.0.0.1:6006}
  - {id: 7, address: 127.0.0.1:6007}
  - {id: 8, address: 127.0.0.1:6008}
  - {id: 9, address: 127.0.0.1:6009}
  - {id: 10, address: 127.0.0.1:6010}
  - {id: 11, address: 127.0.0.1:6011}
  - {id: 12, address: 127.0.0.1:6012}
  - {id: 13, address: 127.0.0.1:6013}
  - {id: 14, address: 127.0.0.1:6014}
  - {id: 15, address: 127.0.0.1:6015}
  - {id: 16, address: 127.0.0.1:6016}
  - {id: 17, address: 127.0.0.1:6017}
  - {id: 18, address: 127.0.0.1:6018}
  - {id: 19, address: 127.0.0.1:6019}
