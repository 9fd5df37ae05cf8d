rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 385134608329
  files:
  - duration:
      nanoseconds: 385134608329
    message_count: 9181
    path: sample-campaign.mcap
    starting_time:
      nanoseconds_since_epoch: 1798073529157208965
  message_count: 9181
  relative_file_paths:
  - sample-campaign.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1798073529157208965
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 8333
    topic_metadata:
      name: /tracker/measurements
      offered_qos_profiles: []
      serialization_format: cdr
      type: hexapod_interfaces/msg/TrackerMeasurement
      type_description_hash: 
        RIHS01_a2dd74d7875ae6fbe319d0c4960359fdb9bd3cd0354111be35ca08dede80d39c
  - message_count: 227
    topic_metadata:
      name: /hexapod/calibration/events
      offered_qos_profiles: []
      serialization_format: cdr
      type: hexapod_interfaces/msg/CalibrationEvent
      type_description_hash: 
        RIHS01_7a6feae5c93b7f56285f6889312a18e9520e5088ac32222dfb4c77b4678c563f
  - message_count: 235
    topic_metadata:
      name: /hexapod/guard/safety_state
      offered_qos_profiles: []
      serialization_format: cdr
      type: hexapod_interfaces/msg/SafetyState
      type_description_hash: 
        RIHS01_a10be1a7d6c92bdc17f69d813ef105b053bc5a207acf8033cd8169e1a8cdb214
  - message_count: 386
    topic_metadata:
      name: /hexapod/cell_temperature
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Temperature
      type_description_hash: 
        RIHS01_72514a14126ab9f8a9abec974c78e5610a367b59db5da355ff1fb982d5bad4b8
  version: 9
