rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 93264611416
  files:
  - duration:
      nanoseconds: 93264611416
    message_count: 2193
    path: sample-campaign.mcap
    starting_time:
      nanoseconds_since_epoch: 1797295856719967802
  message_count: 2193
  relative_file_paths:
  - sample-campaign.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1797295856719967802
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 252
    topic_metadata:
      name: /tracker/measurements
      offered_qos_profiles: []
      serialization_format: cdr
      type: hexapod_interfaces/msg/TrackerMeasurement
      type_description_hash: 
        RIHS01_a2dd74d7875ae6fbe319d0c4960359fdb9bd3cd0354111be35ca08dede80d39c
  - message_count: 72
    topic_metadata:
      name: /hexapod/calibration/events
      offered_qos_profiles: []
      serialization_format: cdr
      type: hexapod_interfaces/msg/CalibrationEvent
      type_description_hash: 
        RIHS01_7a6feae5c93b7f56285f6889312a18e9520e5088ac32222dfb4c77b4678c563f
  - message_count: 1
    topic_metadata:
      name: /hexapod/guard/safety_state
      offered_qos_profiles: []
      serialization_format: cdr
      type: hexapod_interfaces/msg/SafetyState
      type_description_hash: 
        RIHS01_326bef47c5f67a98959fcfdd07f171e26fe0afd3540489a6aa802f5ff5c1e4ae
  - message_count: 1868
    topic_metadata:
      name: /hexapod/driver/state
      offered_qos_profiles: []
      serialization_format: cdr
      type: hexapod_interfaces/msg/DriverState
      type_description_hash: 
        RIHS01_d3158398408f388d7cc667bb14de08d296bc4a3fbd94bece92a92281ed630f64
  version: 9
