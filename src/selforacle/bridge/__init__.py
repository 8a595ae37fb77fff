"""The bridge to the Udacity simulator over its socket.io protocol (Engine.IO 3, python-socketio 4.x).

- `selforacle.bridge.protocol`: validate/decode `telemetry`, encode `steer` (pure functions, no sockets).
- `selforacle.bridge.server`: `Bridge` (an adapter: decode a packet, `selforacle.control.Controller.step`,
  encode the reply, record), `make_app`, `serve`, `build_bridge` (what `selforacle drive` runs; eventlet without
  monkey patching).
- `selforacle.bridge.client`: `UdacityClient` (a 4.x client speaking like the simulator), `RemoteAgent` (an
  agent served by a drive server) and `drive_simulator` (the simulator's runner driving a RemoteAgent:
  `selforacle sim connect`).
- `selforacle.bridge.recorder`: `BridgeRecorder`, `MisbehaviourTracker` (crash / OBE counters -> labels).
- `selforacle.bridge.process`: `ServerProcess`, a drive server in a child process (tests, benchmarks).

Nothing here imports socketio or eventlet at import time of this package.
"""
