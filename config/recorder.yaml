# Parameters of the recorder node (microdubins_ros.nodes.recorder); see docs/recording.md.
recorder:
  ros__parameters:
    output: ""                    # bag folder to create; "" = rosbag2_YYYY_MM_DD-HH_MM_SS
    topics: ["/clock", "/robots/poses", "/robots/poses_at_events", "/field", "/field/applied",
             "/goal_pose", "/clicked_point", "/plan", "/diagnostics"]
    regex: "^/[^/]+/(goal|plan)$" # also per-robot goals and plans
    exclude_regex: ""
    exclude_topics: [""]
    all: false
    include_hidden_topics: false
    max_bag_size: 0               # bytes per file, 0 = no split
    max_bag_duration: 0.0         # seconds per file, 0 = no split
    compression: none             # MCAP chunk compression: none | zstd | lz4
    topic_polling_interval: 0.1   # s between graph checks for new topics
    chunk_max_age: 0.5            # s; a chunk is closed at least this often (crash safety)
    status_period: 1.0            # s between /recorder/status messages
    qos_depth: 1000               # subscription keep_last depth
    custom_data: [""]             # "key=value" strings stored in metadata
    use_sim_time: false           # true: stamp with /clock; messages before it are dropped
