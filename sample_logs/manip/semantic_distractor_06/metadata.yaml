rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 11801573472
  files:
  - duration:
      nanoseconds: 11801573472
    message_count: 193
    path: semantic_distractor_06.db3
    starting_time:
      nanoseconds_since_epoch: 1700004400000000000
  message_count: 193
  relative_file_paths:
  - semantic_distractor_06.db3
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700004400000000000
  storage_identifier: sqlite3
  topics_with_message_count:
  - message_count: 12
    topic_metadata:
      name: /task
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  - message_count: 60
    topic_metadata:
      name: /camera/top/image/compressed
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/CompressedImage
      type_description_hash: 
        RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a
  - message_count: 60
    topic_metadata:
      name: /scene/objects
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  - message_count: 60
    topic_metadata:
      name: /groundtruth/anomaly
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  - message_count: 1
    topic_metadata:
      name: /episode/outcome
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  version: 9
