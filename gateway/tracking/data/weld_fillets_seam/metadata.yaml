rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    hil.description: "seed: 7\njoint: fillet\ngap: 0.0\nlateral:\n- kind: sine\n \
      \ amplitude: 0.004\n  wavelength: 0.16\n  phase: 0.0\n- kind: ramp\n  start:
      0.05\n  end: 0.2\n  delta: 0.001\n- kind: step\n  at: 0.12\n  delta: 0.0003\n\
      height:\n- kind: sine\n  amplitude: 0.0015\n  wavelength: 0.12\n  phase: 0.0\n\
      - kind: step\n  at: 0.3\n  delta: -0.0002\nsensor:\n  frame_id: seam_sensor\n\
      \  noise:\n    lateral: 5.0e-05\n    height: 5.0e-05\n  outliers:\n    rate:
      0.02\n    amplitude: 0.003\n  dropouts:\n    rate: 0.005\n    intervals: []\n\
      \  latency:\n    mean: 0.01\n    jitter: 0.0\n  quality:\n    mean: 0.9\n  \
      \  spread: 0.03\n"
    hil.seed: '7'
  duration:
    nanoseconds: 37165000000
  files:
  - duration:
      nanoseconds: 37165000000
    message_count: 27888
    path: weld_fillets_seam.mcap
    starting_time:
      nanoseconds_since_epoch: 1440000000
  message_count: 27888
  relative_file_paths:
  - weld_fillets_seam.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1440000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 6972
    topic_metadata:
      name: /seam/frames
      offered_qos_profiles: ''
      serialization_format: cdr
      type: hil_msgs/msg/SeamFrame
      type_description_hash: 
        RIHS01_3e89e6fe33cc1ce23f650b511f54a38e060a4efd347bf1d4eb73691297d0e297
  - message_count: 6972
    topic_metadata:
      name: /seam/sensor_pose
      offered_qos_profiles: ''
      serialization_format: cdr
      type: geometry_msgs/msg/PoseStamped
      type_description_hash: 
        RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8
  - message_count: 6972
    topic_metadata:
      name: /seam/truth
      offered_qos_profiles: ''
      serialization_format: cdr
      type: geometry_msgs/msg/PointStamped
      type_description_hash: 
        RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
  - message_count: 6972
    topic_metadata:
      name: /seam/truth_world
      offered_qos_profiles: ''
      serialization_format: cdr
      type: geometry_msgs/msg/PointStamped
      type_description_hash: 
        RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
  version: 8
