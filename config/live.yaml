# crane_live: the running graph served to Foxglove over WebSocket (crane-sil up, run --live).
# Channels in the bag's schemas (ros2msg) and encoding (CDR); see crane_ros/live/.
crane_live:
  ros__parameters:
    host: 127.0.0.1         # listen address (not loopback: anyone on that network can watch and command the crane)
    port: 8765              # TCP port: open ws://HOST:PORT in Foxglove
    rate: 50.0              # [Hz] the 1 kHz topics at most this often each (wall time); the others whole
    client_backlog: 256     # [-] messages queued per client; a slow or stalled client's oldest are dropped
    queue: 1024             # [-] messages handed from the graph's threads to the server at most (oldest dropped)
