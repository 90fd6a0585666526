# Every parameter of the three crog_ros nodes with its default, usable as
#   ros2 run crog_ros <node> --ros-args --params-file config/crog.yaml
# (or a launch file's parameters). Meanings: README.md and `ros2 param describe`.
# The grasp_executor cell geometry (camera_extrinsics, place_camera_extrinsics, *_base_pose,
# *_container) is
# sim/world.yaml's; change both together. tests/test_parameters.py keeps this file,
# the nodes' declarations and the README tables in step.

arm:
  ros__parameters:
    real_time_factor: 1.0
    max_catch_up: 0.02
    camera_rate: 5.0
    joint_state_rate: 240.0
    publish_clock: true
    control_rate: 125.0
    stream_buffer: 3.0
    world_config: ''
    initial_scene_seed: 0
    initial_scene_objects: 8
    catalog: ''
    clean: false
    lockstep: false
    camera_pose_seed: -1

perception:
  ros__parameters:
    checkpoint: ''
    backend: openvino
    exported_model: ''
    device: cpu
    num_threads: 2
    interop_threads: 0
    top_k: 5
    min_grounding_score: 0.3
    min_category_support: 0.2
    category_check_below: 0.7
    outline_grasps: true
    single_object: true
    object_selector: true
    name_prior: auto
    name_threshold: 0.55
    max_frame_age: 2.0
    sync_tolerance: 0.02
    publish_overlay: true
    queue_size: 4
    inference_thread: auto

grasp_executor:
  ros__parameters:
    camera_extrinsics: [0.0, -0.24, 0.6, -0.979172003611, 0.0, -0.0, 0.203032478547]
    arm: auto
    arms: [left, right]
    gripper_stroke: 0.085
    finger_depth: 0.03
    table_clearance: 0.004
    width_tolerance: 0.015
    tcp_offset: 0.16
    min_pregrasp_opening: 0.085
    approach_height: 0.1
    lift_height: 0.2
    speed_scaling: 1.0
    max_velocity: 3.141592653589793
    max_acceleration: 5.0
    max_jerk: 80.0
    control_rate: 125.0
    busy_policy: queue
    queue_size: 4
    joint_state_timeout: 0.5
    sync_tolerance: 0.05
    max_grasps: 5
    grasp_attempts: 2
    frame_buffer: 30
    input_wait: 2.0
    goal_tolerance: 0.01
    settle_timeout: 3.0
    ground_service: /crog/ground
    ground_timeout: 10.0
    feedback_rate: 4.0
    grasp_check: true
    min_candidates: 3
    quality_weight: 0.5
    grasp_depth_share: 0.75
    max_top_slope: 20.0
    occlusion_margin: 0.01
    palm_margin: 0.005
    complete_mask: true
    place_check: true
    lockstep: false
    place_camera_extrinsics: [0.0, 0.34, 1.25, 1.0, 0.0, 0.0, 0.0]
    place_timeout: 2.0
    left_base_pose: [-0.62, 0.0, 0.0, 0.0]
    left_container: [-0.5, 0.34, 0.0]
    right_base_pose: [0.62, 0.0, 0.0, 3.14159265359]
    right_container: [0.5, 0.34, 0.0]
