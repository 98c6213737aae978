rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    fieldkit.meta: '{"controller": "mpc", "dt_control": 0.1, "dt_plant": 0.01, "layout":
      "fieldkit DESIGN \u00a78", "params": {"a_d": 0.45, "b_d": 0.9, "d11": 6.0, "d22":
      8.0, "d33": 1.35, "f_max": 6.0, "m11": 12.0, "m22": 24.0, "m33": 1.5}, "reference":
      "sine", "scale": 1.0, "scenario": "paper", "seed": 2024, "source": "simulation",
      "t0_ns": 1781510400000000000}'
  duration:
    nanoseconds: 99900000000
  files:
  - duration:
      nanoseconds: 99900000000
    message_count: 7000
    path: paper_run.mcap
    starting_time:
      nanoseconds_since_epoch: 1781510400000000000
  message_count: 7000
  relative_file_paths:
  - paper_run.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1781510400000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 1000
    topic_metadata:
      name: /vessel/odom
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 1000
    topic_metadata:
      name: /vessel/thrusters
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/Float32MultiArray
      type_description_hash: 
        RIHS01_0599f6f85b4bfca379873a0b4375a0aca022156bd2d7021275d116ed1fa8bfe0
  - message_count: 1000
    topic_metadata:
      name: /vessel/reference
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 1000
    topic_metadata:
      name: /imu/data
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: 
        RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  - message_count: 1000
    topic_metadata:
      name: /sim/disturbance
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: 
        RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  - message_count: 1000
    topic_metadata:
      name: /sim/current
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/TwistStamped
      type_description_hash: 
        RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64
  - message_count: 1000
    topic_metadata:
      name: /controller/info
      offered_qos_profiles: []
      serialization_format: cdr
      type: diagnostic_msgs/msg/DiagnosticArray
      type_description_hash: 
        RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
  version: 9
