rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 19990353950
  files:
  - duration:
      nanoseconds: 19990353950
    message_count: 1200
    path: strange_object_02.db3
    starting_time:
      nanoseconds_since_epoch: 1700000900000000000
  message_count: 1200
  relative_file_paths:
  - strange_object_02.db3
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000900000000000
  storage_identifier: sqlite3
  topics_with_message_count:
  - message_count: 400
    topic_metadata:
      name: /vehicle/speed
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/Float32
      type_description_hash: 
        RIHS01_7170d3d8f841f7be3172ce5f4f59f3a4d7f63b0447e8b33327601ad64d83d6e2
  - message_count: 200
    topic_metadata:
      name: /camera/front/image/compressed
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/CompressedImage
      type_description_hash: 
        RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a
  - message_count: 200
    topic_metadata:
      name: /groundtruth/anomaly
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  - message_count: 200
    topic_metadata:
      name: /perception/objects
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  - message_count: 200
    topic_metadata:
      name: /perception/noisy/objects
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  version: 9
