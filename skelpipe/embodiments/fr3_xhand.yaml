# skelpipe embodiment config (format: docs/embodiment.md).
# Relative paths resolve against this folder, then each folder of $SKELPIPE_URDF_PATH.
# The paper's platform: two Franka FR3 arms with RobotEra XHand1 hands (12 DoF each).
# The XHand1 URDF cannot be redistributed: urdf/xhand_standin_*.urdf has its names and topology
# but our own dimensions. For real data point hands.<side>.urdf at the vendor files, e.g.
#   skelpipe ingest-robot ... --set hands.right.urdf=/opt/xhand/xhand_right.urdf
# and set the mount to your adapter's calibrated transform.
name: fr3_xhand
robot_type: fr3_xhand
base_frame: base
arms:
  left:
    urdf: urdf/fr3.urdf
    base_pose: {xyz: [0.0, 0.35, 0.0], rpy: [0.0, 0.0, 0.0]}   # T_base_armroot, metres / radians
    flange_link: fr3_link8
    joint_names: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
    recorded_prefix: left_
  right:
    urdf: urdf/fr3.urdf
    base_pose: {xyz: [0.0, -0.35, 0.0], rpy: [0.0, 0.0, 0.0]}
    flange_link: fr3_link8
    joint_names: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
    recorded_prefix: right_
hands:
  left:
    urdf: urdf/xhand_standin_left.urdf
    root_link: left_hand_link
    mount: {xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, -0.785398]}   # T_flange_handroot
    joint_names: [left_hand_thumb_bend_joint, left_hand_thumb_rota_joint1, left_hand_thumb_rota_joint2, left_hand_index_bend_joint, left_hand_index_joint1, left_hand_index_joint2, left_hand_mid_joint1, left_hand_mid_joint2, left_hand_ring_joint1, left_hand_ring_joint2, left_hand_pinky_joint1, left_hand_pinky_joint2]
    recorded_prefix: ""
    keypoints:
      wrist: left_hand_link
      thumb_cmc: left_hand_thumb_rota_link1
      thumb_mcp: left_hand_thumb_rota_link2
      thumb_ip: {lerp: [left_hand_thumb_rota_link2, left_hand_thumb_rota_tip], fraction: 0.55}
      thumb_tip: left_hand_thumb_rota_tip
      index_mcp: left_hand_index_rota_link1
      index_pip: left_hand_index_rota_link2
      index_dip: {lerp: [left_hand_index_rota_link2, left_hand_index_rota_tip], fraction: 0.55}
      index_tip: left_hand_index_rota_tip
      middle_mcp: left_hand_mid_link1
      middle_pip: left_hand_mid_link2
      middle_dip: {lerp: [left_hand_mid_link2, left_hand_mid_tip], fraction: 0.55}
      middle_tip: left_hand_mid_tip
      ring_mcp: left_hand_ring_link1
      ring_pip: left_hand_ring_link2
      ring_dip: {lerp: [left_hand_ring_link2, left_hand_ring_tip], fraction: 0.55}
      ring_tip: left_hand_ring_tip
      little_mcp: left_hand_pinky_link1
      little_pip: left_hand_pinky_link2
      little_dip: {lerp: [left_hand_pinky_link2, left_hand_pinky_tip], fraction: 0.55}
      little_tip: left_hand_pinky_tip
  right:
    urdf: urdf/xhand_standin_right.urdf
    root_link: right_hand_link
    mount: {xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, -0.785398]}   # T_flange_handroot
    joint_names: [right_hand_thumb_bend_joint, right_hand_thumb_rota_joint1, right_hand_thumb_rota_joint2, right_hand_index_bend_joint, right_hand_index_joint1, right_hand_index_joint2, right_hand_mid_joint1, right_hand_mid_joint2, right_hand_ring_joint1, right_hand_ring_joint2, right_hand_pinky_joint1, right_hand_pinky_joint2]
    recorded_prefix: ""
    keypoints:
      wrist: right_hand_link
      thumb_cmc: right_hand_thumb_rota_link1
      thumb_mcp: right_hand_thumb_rota_link2
      thumb_ip: {lerp: [right_hand_thumb_rota_link2, right_hand_thumb_rota_tip], fraction: 0.55}
      thumb_tip: right_hand_thumb_rota_tip
      index_mcp: right_hand_index_rota_link1
      index_pip: right_hand_index_rota_link2
      index_dip: {lerp: [right_hand_index_rota_link2, right_hand_index_rota_tip], fraction: 0.55}
      index_tip: right_hand_index_rota_tip
      middle_mcp: right_hand_mid_link1
      middle_pip: right_hand_mid_link2
      middle_dip: {lerp: [right_hand_mid_link2, right_hand_mid_tip], fraction: 0.55}
      middle_tip: right_hand_mid_tip
      ring_mcp: right_hand_ring_link1
      ring_pip: right_hand_ring_link2
      ring_dip: {lerp: [right_hand_ring_link2, right_hand_ring_tip], fraction: 0.55}
      ring_tip: right_hand_ring_tip
      little_mcp: right_hand_pinky_link1
      little_pip: right_hand_pinky_link2
      little_dip: {lerp: [right_hand_pinky_link2, right_hand_pinky_tip], fraction: 0.55}
      little_tip: right_hand_pinky_tip
joint_state_topics: [/arm/joint_states, /hand/joint_states]
tf_topics: [/tf]
tf_static_topics: [/tf_static]
camera:
  image_topic: /camera/color/image_raw/compressed
  info_topic: /camera/color/camera_info
  extrinsics: {tf: {parent: base, child: camera_color_optical_frame}}
actions:
  layout: ee_pose          # per side: ee xyz (3) + 6-D rotation (6) + 12 hand joints = 42-D in all
  source: observed         # the synchronised state `horizon` frames later
  horizon: 1
  ee_frame: hand_root
sync:
  max_gap_periods: 3
  clock: auto
