# crane_recorder: records the contract topics into a rosbag2-compatible MCAP bag.
crane_recorder:
  ros__parameters:
    bag_path: ''            # bag directory to create ('' = ./rosbag2_<UTC time>); never overwritten
    compression: zstd       # MCAP chunk compression: none, lz4 or zstd
    chunk_size: 1048576     # [B] close a chunk above this size
    flush_interval: 0.5     # [s] close the chunk + flush at least this often (loss bound on SIGKILL)
    poll_interval: 0.005    # [s wall] take the arrived messages this often (<= 0.1)
    topics:                 # contract topics (crane_ros.contract.names.TOPIC_TYPES)
      - /crane/joint_states
      - /crane/swing_states
      - /crane/payload
      - /crane/effort_command
      - /crane/setpoint
      - /crane/reference
      - /crane/lambda1
      - /crane/disturbance
      - /crane/controller/surfaces
      - /crane/fault
      - /clock
      - /crane/target
      - /crane/scene
      - /diagnostics
    run_info_file: ''       # YAML with scenario, parameters, version to embed ('' = version only)
    expected_publishers: [] # 'topic=N': take no state (no plant starts) before topic matched N publishers (crane-sil sets it)
    match_timeout: 10.0     # [s wall] expected_publishers: then record anyway, naming what did not match
